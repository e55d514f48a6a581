"""The trackball mapping: every button and mode, clamps, wraps, keys (pure functions)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import pytest

from station.aspect import Aspect
from station.operator.mapping import (
    KEYS,
    MIN_VISIBILITY_KM,
    Mode,
    OperatorState,
    TrackballMapping,
    UnknownKeyError,
)


@dataclass(frozen=True)
class Packet:
    """Shaped like ``protocol.trackball.MouseEvent`` (dy positive up)."""

    dx: int = 0
    dy: int = 0
    left: bool = False
    middle: bool = False
    right: bool = False


M = TrackballMapping(
    azimuth_deg=1.0, elevation_deg=0.5, visibility_log=0.1, time_minutes=10.0, day_days=1.0
)
SUN = OperatorState(Aspect(sun_azimuth=100.0, sun_elevation=30.0, visibility_km=10.0))


def test_x_moves_the_azimuth_and_y_the_elevation() -> None:
    s = M.mouse(SUN, Packet(dx=20, dy=10))
    assert s.aspect.sun() == pytest.approx((120.0, 35.0))
    assert s.aspect.visibility_km == 10.0 and s.mode is Mode.SUN


def test_azimuth_wraps_and_elevation_clamps_below_the_horizon() -> None:
    s = M.mouse(SUN, Packet(dx=300, dy=-1000))
    assert s.aspect.sun() == pytest.approx((40.0, -10.0))
    s = M.mouse(SUN, Packet(dx=-200, dy=1000))
    assert s.aspect.sun() == pytest.approx((260.0, 90.0))


def test_left_held_y_is_logarithmic_visibility_and_x_time_of_day() -> None:
    s = M.mouse(SUN, Packet(dy=10, left=True))
    assert s.aspect.visibility_km == pytest.approx(10.0 * math.e)
    assert s.aspect.sun() == SUN.aspect.sun()  # the sun stays
    s = M.mouse(SUN, Packet(dx=6, left=True))
    assert s.aspect.time == datetime(2026, 6, 21, 13, 0, tzinfo=UTC)
    assert s.aspect.visibility_km == 10.0


def test_visibility_stays_within_its_range_and_clears_past_the_top() -> None:
    s = M.mouse(SUN, Packet(dy=-10_000, left=True))
    assert s.aspect.visibility_km == MIN_VISIBILITY_KM
    s = M.mouse(SUN, Packet(dy=10_000, left=True))
    assert math.isinf(s.aspect.visibility_km)
    back = M.mouse(s, Packet(dy=-1, left=True))  # from clear: the top of the range
    assert back.aspect.visibility_km == pytest.approx(M.max_visibility_km)
    assert M.mouse(s, Packet(dy=5, left=True)).aspect.visibility_km == math.inf


def test_right_press_toggles_datetime_mode_where_x_is_time_and_y_the_day() -> None:
    s = M.mouse(SUN, Packet(right=True))
    assert s.mode is Mode.DATETIME and s.aspect.time == s.when
    held = M.mouse(s, Packet(dx=3, right=True))  # still held: no second toggle
    assert held.mode is Mode.DATETIME
    assert held.aspect.time == datetime(2026, 6, 21, 12, 30, tzinfo=UTC)
    day = M.mouse(M.mouse(held, Packet()), Packet(dy=-30))
    assert day.aspect.time == datetime(2026, 5, 22, 12, 30, tzinfo=UTC)
    az, el = day.aspect.sun()
    back = M.mouse(M.mouse(day, Packet()), Packet(right=True))
    assert back.mode is Mode.SUN and back.aspect.time is None
    assert back.aspect.sun() == pytest.approx((az, el))


def test_time_of_day_and_day_of_year_wrap() -> None:
    s = OperatorState(
        Aspect(time=datetime(2026, 12, 31, 23, 50, tzinfo=UTC), lat=47.0, lon=7.0),
        Mode.DATETIME,
        when=datetime(2026, 12, 31, 23, 50, tzinfo=UTC),
    )
    later = M.move(s, 2, 0)
    assert later.aspect.time == datetime(2026, 12, 31, 0, 10, tzinfo=UTC)
    next_day = M.move(s, 0, 1)
    assert next_day.aspect.time == datetime(2026, 1, 1, 23, 50, tzinfo=UTC)
    assert M.move(next_day, 0, -1).aspect.time == s.aspect.time


def test_middle_press_toggles_monochrome() -> None:
    s = M.mouse(SUN, Packet(middle=True))
    assert s.aspect.monochrome
    assert M.mouse(s, Packet(middle=True)).aspect.monochrome  # held: nothing
    assert not M.mouse(M.mouse(s, Packet()), Packet(middle=True)).aspect.monochrome


def test_keys_do_what_the_ball_does() -> None:
    n = M.key_counts
    assert M.key(SUN, "Right").aspect == M.move(SUN, n, 0).aspect
    assert M.key(SUN, "up").aspect == M.move(SUN, 0, n).aspect
    assert M.key(SUN, "page_down").aspect == M.move(SUN, 0, -n, held_left=True).aspect
    assert M.key(SUN, "]").aspect == M.move(SUN, n, 0, held_left=True).aspect
    assert M.key(SUN, "m").mode is Mode.DATETIME
    assert M.key(SUN, "c").aspect.monochrome
    assert set(KEYS) == {"left", "right", "up", "down", "page_up", "page_down", "[", "]", "m", "c"}
    with pytest.raises(UnknownKeyError, match="unknown key 'q'"):
        M.key(SUN, "q")


def test_gains_are_checked() -> None:
    with pytest.raises(ValueError, match="azimuth_deg"):
        TrackballMapping(azimuth_deg=0.0)
    with pytest.raises(ValueError, match="time_minutes"):
        TrackballMapping(time_minutes=math.nan)


def test_the_protocol_s_mouse_event_drives_the_mapping() -> None:
    from protocol.trackball import MouseEvent

    s = M.mouse(SUN, MouseEvent(dx=10, dy=-4))
    assert s.aspect.sun() == pytest.approx((110.0, 28.0))
    assert M.mouse(s, MouseEvent(right=True)).mode is Mode.DATETIME
