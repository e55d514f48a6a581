"""Fixtures of the compiler tests: small scenes and an in-process device behind the real Link."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from scenes import make_scene  # noqa: E402

from station.controller import Station  # noqa: E402

from ..device_link import DeviceLink  # noqa: E402

# The stage-by-stage reference engine: these tests check the station against SPEC semantics.
ENGINE = "staged"


@pytest.fixture
def station_for() -> Iterator[Callable[..., Station]]:
    """A Station on a fresh in-process device sized for the scene (64 x 64 frame), behind
    the real ``Link`` (``st.link.stats`` counts the bytes on the wire, ``st.link.commands``
    the commands that reached the device)."""
    links: list[DeviceLink] = []

    def make(
        scene: object,
        profile: str = "gmr270",
        size: tuple[int, int] = (64, 64),
        engine: str = ENGINE,
    ) -> Station:
        link = DeviceLink(profile, engine=engine, size=size)
        links.append(link)
        return Station(link, scene)

    yield make
    for link in links:
        link.close()


_SCENES: dict[tuple[str, bool, bool], object] = {}


@pytest.fixture
def scene_for() -> Callable[..., object]:
    def make(coding: str = "paper44", photo: bool = False, sky: bool = False) -> object:
        key = (coding, photo, sky)
        if key not in _SCENES:
            _SCENES[key] = make_scene(coding, photo=photo, sky=sky)
        return _SCENES[key]

    return make
