"""Lighting through sunset: smooth, bounded, never NaN, azimuth wraps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.physics.lighting import NIGHT_SKY, Lighting
from station.physics.sun import sun_vector

elevations = st.floats(-90.0, 90.0, allow_nan=False)
azimuths = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(azimuths, elevations)
def test_lighting_is_bounded_and_finite_for_every_sun(az: float, el: float) -> None:
    light = Lighting.from_sun(az, el)
    assert np.all(np.isfinite(light.sun))
    assert math.isclose(float(np.linalg.norm(light.sun)), 1.0, rel_tol=1e-12)
    assert 0.0 <= light.direct <= 1.0
    assert NIGHT_SKY <= light.sky <= 1.0


@settings(max_examples=100, deadline=None)
@given(azimuths, elevations)
def test_azimuth_wraps_around(az: float, el: float) -> None:
    a, b = Lighting.from_sun(az, el), Lighting.from_sun(az + 360.0, el)
    np.testing.assert_allclose(a.sun, b.sun, atol=1e-9)
    assert a.direct == b.direct and a.sky == b.sky


def test_day_and_night_values() -> None:
    day = Lighting.from_sun(135.0, 40.0)
    assert day.direct == 1.0 and day.sky == 1.0
    night = Lighting.from_sun(135.0, -20.0)
    assert night.direct == 0.0 and night.sky == NIGHT_SKY
    civil_dusk = Lighting.from_sun(270.0, -3.0)
    assert civil_dusk.direct == 0.0 and NIGHT_SKY < civil_dusk.sky < 1.0


def test_direct_and_sky_fade_smoothly_and_monotonically_through_the_horizon() -> None:
    els = np.linspace(-8.0, 4.0, 1201)
    direct = np.array([Lighting.from_sun(200.0, e).direct for e in els])
    sky = np.array([Lighting.from_sun(200.0, e).sky for e in els])
    assert np.all(np.diff(direct) >= 0.0) and np.all(np.diff(sky) >= 0.0)
    # No jump larger than what a smooth ramp over its fade band gives per 0.01 degree step.
    assert np.max(np.diff(direct)) < 0.01
    assert np.max(np.diff(sky)) < 0.005
    assert direct[els <= -1.0].max() == 0.0 and direct[els >= 2.0].min() == 1.0
    assert 0.0 < direct[np.argmin(abs(els - 0.0))] < 1.0


def test_sun_vector_convention() -> None:
    np.testing.assert_allclose(sun_vector(0.0, 0.0), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sun_vector(90.0, 0.0), [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sun_vector(-90.0, 0.0), [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(sun_vector(123.0, 90.0), [0.0, 0.0, 1.0], atol=1e-15)
    light = Lighting.from_sun(-45.0, 30.0)
    assert light.azimuth == pytest.approx(315.0) and light.elevation == pytest.approx(30.0)


def test_lighting_equality_and_bad_input() -> None:
    assert Lighting.from_sun(10.0, 20.0) == Lighting.from_sun(370.0, 20.0)
    assert hash(Lighting.from_sun(10.0, 20.0)) == hash(Lighting.from_sun(10.0, 20.0))
    assert Lighting.from_sun(10.0, 20.0) != Lighting.from_sun(10.0, 21.0)
    for bad in (math.nan, 91.0, -90.5):
        with pytest.raises(ValueError):
            Lighting.from_sun(0.0, bad)
    with pytest.raises(ValueError):
        Lighting.from_sun(math.inf, 10.0)
    with pytest.raises(ValueError):
        Lighting(sun=np.zeros(3))
    with pytest.raises(ValueError):
        Lighting(sun=np.array([0.0, 0.0, 1.0]), direct=1.5)
