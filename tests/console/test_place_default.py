"""The console's default aspect is moved to the scene's place at the same local solar time."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from station.aspect import Aspect
from station.console.app import ConsoleOptions, at_scene

NOON_THERE = datetime(2026, 6, 21, 14, 0, tzinfo=UTC)


def test_a_dated_aspect_moves_to_the_scene_keeping_local_solar_time() -> None:
    aspect = Aspect(time=NOON_THERE, lat=36.7, lon=-84.4)
    moved = at_scene(aspect, (46.5, 8.0))
    assert (moved.lat, moved.lon) == (46.5, 8.0)
    assert moved.time == NOON_THERE - timedelta(hours=(8.0 + 84.4) / 15.0)


def test_a_direct_sun_or_no_place_is_left_alone() -> None:
    sun = Aspect(sun_azimuth=135.0, sun_elevation=35.0)
    assert at_scene(sun, (46.5, 8.0)) == sun
    dated = Aspect(time=NOON_THERE, lat=36.7, lon=-84.4)
    assert at_scene(dated, None) == dated


def test_options_default_to_the_scenes_place() -> None:
    assert ConsoleOptions().place is None
    assert ConsoleOptions(place=(1.0, 2.0)).place == pytest.approx((1.0, 2.0))
