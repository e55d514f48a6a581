"""The link tests' fake device with room for real chunk sizes, and a link identified on it."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import pytest

from station.transport.link import Link

from ..fake_device import TINY, FakeDevice, FakePort

#: A fake with room for real chunk sizes: 8 KiB banks, 4 KiB payloads.
ROOMY = replace(TINY, width=128, height=64, max_payload=4096)


def fake_link(device: FakeDevice, timeout: float = 0.5) -> Link:
    """A link identified on ``device``; reconnecting opens the same device again."""

    def reopen(url: str) -> FakePort:
        return FakePort(device)

    link = Link(FakePort(device), url="fake://", timeout=timeout, opener=reopen)
    link.identify()
    return link


@pytest.fixture
def device() -> FakeDevice:
    return FakeDevice(ROOMY)


@pytest.fixture
def link(device: FakeDevice) -> Iterator[Link]:
    lk = fake_link(device)
    yield lk
    lk.close()
