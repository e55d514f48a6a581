"""Fixtures of the compiler tests: small scenes and an in-process device behind a fake link."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from fakelink import FakeLink  # noqa: E402
from scenes import make_scene  # noqa: E402

from protocol.profile import get_profile  # noqa: E402
from station.controller import Station  # noqa: E402

# The stage-by-stage reference engine: these tests check the station against SPEC semantics.
ENGINE = "staged"


@pytest.fixture
def station_for() -> Callable[..., Station]:
    """A Station on a fresh in-process device sized for the scene (64 x 64 frame)."""

    def make(scene: object, profile: str = "gmr270", size: tuple[int, int] = (64, 64),
             engine: str = ENGINE) -> Station:
        link = FakeLink(get_profile(profile).with_size(*size), engine=engine)
        return Station(link, scene)

    return make


_SCENES: dict[tuple[str, bool, bool], object] = {}


@pytest.fixture
def scene_for() -> Callable[..., object]:
    def make(coding: str = "paper44", photo: bool = False, sky: bool = False) -> object:
        key = (coding, photo, sky)
        if key not in _SCENES:
            _SCENES[key] = make_scene(coding, photo=photo, sky=sky)
        return _SCENES[key]

    return make
