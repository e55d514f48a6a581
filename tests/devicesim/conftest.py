"""Fixtures of the device-core tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture(params=["fast", "staged"])
def engine(request: pytest.FixtureRequest) -> Iterator[str]:
    yield request.param
