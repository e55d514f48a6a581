"""Sun position against NREL SPA (pvlib), time zones, refraction, the ``station sun`` CLI."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pandas as pd
import pvlib
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import station.apps.cli
from station.apps.cli import main
from station.physics.sun import refraction, sun_position, sun_vector

TOLERANCE = 0.02  # degrees of arc between the two sun directions
_T0 = datetime(1900, 1, 1, tzinfo=UTC).timestamp()
_T1 = datetime(2100, 12, 31, 23, 59, tzinfo=UTC).timestamp()


def _spa(times: pd.DatetimeIndex, lat: float, lon: float) -> pd.DataFrame:
    # 1010 hPa and 10 C: the standard atmosphere of Bennett's refraction, as sun_position.
    return pvlib.solarposition.spa_python(
        times, lat, lon, pressure=101000.0, temperature=10.0, delta_t=None
    )


def _angle(az1: float, el1: float, az2: float, el2: float) -> float:
    dot = float(sun_vector(az1, el1) @ sun_vector(az2, el2))
    return math.degrees(math.acos(min(1.0, dot)))


def test_against_spa_on_a_seeded_grid() -> None:
    rng = np.random.default_rng(1982)
    errors = []
    for lat in np.linspace(-70.0, 70.0, 15):
        lon = float(rng.uniform(-180.0, 180.0))
        secs = np.round(rng.uniform(_T0, _T1, 120))
        times = pd.to_datetime(secs, unit="s", utc=True)
        spa = _spa(times, float(lat), lon)
        for t, az, el in zip(times, spa["azimuth"], spa["apparent_elevation"], strict=True):
            if el <= 1.0:
                continue
            # Half of the instants are given in a local time zone instead of UTC.
            when = t.to_pydatetime()
            if rng.random() < 0.5:
                when = when.astimezone(timezone(timedelta(minutes=int(rng.integers(-720, 841)))))
            pos = sun_position(when, float(lat), lon)
            errors.append(_angle(pos.azimuth, pos.elevation, az, el))
    errors_arr = np.array(errors)
    assert errors_arr.size > 500
    assert errors_arr.max() < TOLERANCE
    assert np.sqrt(np.mean(errors_arr**2)) < 0.01


offsets = st.integers(-12 * 60, 14 * 60).map(lambda m: timezone(timedelta(minutes=m)))


@settings(max_examples=80, deadline=None)
@given(st.floats(-70.0, 70.0), st.floats(-180.0, 180.0), st.floats(_T0, _T1), offsets)
def test_against_spa_with_time_zones(lat: float, lon: float, ts: float, tz: timezone) -> None:
    when = datetime.fromtimestamp(round(ts), tz=tz)
    spa = _spa(pd.DatetimeIndex([pd.Timestamp(when)]), lat, lon).iloc[0]
    if spa["apparent_elevation"] <= 1.0:
        return
    pos = sun_position(when, lat, lon)
    assert _angle(pos.azimuth, pos.elevation, spa["azimuth"], spa["apparent_elevation"]) < TOLERANCE
    assert 0.0 <= pos.azimuth < 360.0


def test_naive_is_utc_and_zones_agree() -> None:
    naive = datetime(2024, 3, 20, 15, 30)
    aware = naive.replace(tzinfo=UTC)
    tokyo = aware.astimezone(timezone(timedelta(hours=9)))
    assert sun_position(naive, 36.7, -84.4) == sun_position(aware, 36.7, -84.4)
    a, b = sun_position(aware, 36.7, -84.4), sun_position(tokyo, 36.7, -84.4)
    assert a.azimuth == pytest.approx(b.azimuth, abs=1e-9)
    assert a.elevation == pytest.approx(b.elevation, abs=1e-9)


def test_range_checks() -> None:
    with pytest.raises(ValueError, match="1900-2100"):
        sun_position(datetime(1899, 12, 31), 0.0, 0.0)
    with pytest.raises(ValueError, match="1900-2100"):
        sun_position(datetime(2101, 1, 1), 0.0, 0.0)
    # The range is of the UTC instant, whatever the local calendar says.
    plus_one = timezone(timedelta(hours=1))
    sun_position(datetime(2101, 1, 1, 0, 30, tzinfo=plus_one), 0.0, 0.0)
    sun_position(datetime(2100, 12, 31, 23, 59, 59), 0.0, 0.0)
    with pytest.raises(ValueError, match="1900-2100"):
        sun_position(datetime(1900, 1, 1, 0, 30, tzinfo=plus_one), 0.0, 0.0)
    with pytest.raises(ValueError):
        sun_position(datetime(2000, 1, 1), 95.0, 0.0)
    with pytest.raises(ValueError):
        sun_position(datetime(2000, 1, 1), 10.0, math.nan)


def test_refraction_is_finite_continuous_and_keeps_elevation_increasing() -> None:
    true_el = np.linspace(-90.0, 90.0, 180001)
    ref = np.array([refraction(e) for e in true_el])
    assert np.all(np.isfinite(ref)) and ref.min() >= 0.0 and ref.max() < 0.7
    assert np.max(np.abs(np.diff(ref))) < 1e-3  # continuous (0.001 degree steps)
    assert np.all(np.diff(true_el + ref) > 0.0)
    assert refraction(90.0) < 1e-4 and refraction(-10.0) == 0.0
    assert refraction(0.0) == pytest.approx(0.483, abs=0.005)  # ~29 arcmin at the horizon


def test_sun_below_horizon_and_at_the_poles_is_finite() -> None:
    night = sun_position(datetime(2024, 12, 21, 0, 0), 36.7, -84.4 + 180.0)
    assert night.elevation < 0 and night.elevation == pytest.approx(night.true_elevation)
    for lat in (-90.0, 90.0):
        pos = sun_position(datetime(2024, 6, 21, 12), lat, 0.0)
        assert math.isfinite(pos.azimuth) and math.isfinite(pos.elevation)


@pytest.fixture
def only_sun_command(monkeypatch: pytest.MonkeyPatch) -> None:
    """The real ``station`` entry point with only this package's subcommand registered."""
    monkeypatch.setattr(station.apps.cli, "_COMMAND_MODULES", ("station.apps.sun",))


@pytest.mark.usefixtures("only_sun_command")
def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "sun",
                "--lat",
                "36.7",
                "--lon",
                "-84.4",
                "--time",
                "2024-06-21T13:00:00-04:00",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    pos = sun_position(datetime(2024, 6, 21, 17, 0), 36.7, -84.4)
    assert out == {"azimuth": pos.azimuth, "elevation": pos.elevation}
    assert main(["sun", "--lat", "36.7", "--lon", "-84.4", "--time", "2024-06-21T17:00"]) == 0
    assert "azimuth" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["--lat", "36.7", "--lon", "-84.4", "--time", "yesterday noon"],
        ["--lat", "136.7", "--lon", "-84.4", "--time", "2024-06-21T17:00"],
        ["--lat", "36.7", "--lon", "-84.4", "--time", "1850-06-21T17:00"],
    ],
)
@pytest.mark.usefixtures("only_sun_command")
def test_cli_bad_input_is_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sun", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("station sun: error:") and "\n" not in err
