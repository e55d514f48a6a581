"""The Aspect value: sun by angles or by date and place, validation, derived physics."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from station.aspect import Aspect
from station.physics.sun import sun_position


def test_sun_by_angles_and_by_time():
    a = Aspect(sun_azimuth=370.0, sun_elevation=30.0)
    assert a.sun() == (10.0, 30.0)
    when = datetime(2024, 3, 20, 17, 0, tzinfo=UTC)
    t = Aspect(time=when, lat=36.7, lon=-84.4)
    pos = sun_position(when, 36.7, -84.4)
    assert t.sun() == (pos.azimuth, pos.elevation)
    np.testing.assert_allclose(t.lighting().sun[2], math.sin(math.radians(pos.elevation)))


def test_with_switches_between_sun_and_time():
    when = datetime(2024, 6, 21, 12, tzinfo=UTC)
    t = Aspect(time=when, lat=47.0, lon=7.0)
    moved = t.with_(sun_azimuth=90.0)
    assert moved.time is None and moved.sun_azimuth == 90.0
    assert moved.sun_elevation == pytest.approx(t.sun()[1])
    back = moved.with_(time=when, lat=47.0, lon=7.0)
    assert back.sun_azimuth is None and back.sun() == t.sun()
    assert t.with_(visibility_km=3.0).time == when


def test_night_lighting_is_finite():
    night = Aspect(sun_azimuth=0.0, sun_elevation=-40.0)
    light = night.lighting()
    assert light.direct == 0.0 and 0.0 < light.sky < 1.0
    assert np.isfinite(light.sun).all()


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(sun_azimuth=10.0),
        dict(sun_elevation=10.0),
        dict(),
        dict(sun_azimuth=0.0, sun_elevation=95.0),
        dict(sun_azimuth=0.0, sun_elevation=10.0, visibility_km=0.0),
        dict(sun_azimuth=0.0, sun_elevation=10.0, albedo="texture"),
        dict(sun_azimuth=0.0, sun_elevation=10.0, method="fast"),
        dict(sun_azimuth=0.0, sun_elevation=10.0, colour=(1.2, 0.0, 0.0)),
        dict(time=datetime(2024, 1, 1, tzinfo=UTC), lat=95.0, lon=0.0),
    ],
)
def test_invalid_aspects(kwargs):
    with pytest.raises(ValueError):
        Aspect(**kwargs)


def test_atmosphere_and_monochrome():
    a = Aspect(sun_azimuth=0.0, sun_elevation=30.0)
    assert a.atmosphere() is None and not a.hazy
    h = a.with_(visibility_km=10.0)
    z = h.atmosphere().scattering
    assert z[2] > z[1] > z[0] > 0  # blue scatters most
    m = h.with_(monochrome=True, colour=(0.2, 0.6, 0.9))
    assert len(set(m.atmosphere().scattering)) == 1 and m.albedo_colour() == (0.6,) * 3
    assert m.to_json()["visibility_km"] == 10.0 and a.to_json()["visibility_km"] == "inf"
