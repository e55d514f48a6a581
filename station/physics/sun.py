"""Sun position from date, time and place (the seasonal and diurnal part of the aspect).

The solar coordinates are NOAA's solar calculator (Meeus, *Astronomical Algorithms*,
ch. 25, low precision), with two cheap refinements over NOAA's sheet: the hour angle comes
from the apparent sidereal time (Meeus 12.4) and the right ascension instead of the
truncated equation-of-time series, and the elevation gets the solar parallax (topocentric,
as SPA). Written in scalar ``math``, one call costs about ten microseconds: the console
recomputes it for every trackball event. Against NREL's SPA the sun direction agrees within
about 0.01 degree (RMS 0.003) for 1900-2100.

Refraction is Bennett's formula (the one SPA uses) for a standard atmosphere; it is scaled
by pressure and temperature like SPA's. Bennett's formula has a pole at a true elevation of
about -5.1 degrees, so below the astronomical horizon limit (-0.8333 degree: upper limb on
the horizon, as SPA) the correction is tapered linearly to zero over two degrees. That keeps
the apparent elevation finite, continuous and increasing in the true elevation everywhere,
which the lighting's horizon fade relies on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

__all__ = ["SunPosition", "refraction", "sun_position", "sun_vector"]

_RAD = math.pi / 180.0
_DEG = 180.0 / math.pi
_JD_UNIX_EPOCH = 2440587.5
_J2000 = 2451545.0
_YEAR_MIN = 1900
_YEAR_MAX = 2100
_JD_MIN = 2415020.5  # 1900-01-01T00:00Z
_JD_MAX = 2488434.5  # 2101-01-01T00:00Z
_HORIZON_LIMIT = -0.8333  # true elevation below which SPA stops refracting (degrees)
_TAPER = 2.0  # degrees over which the refraction fades out below that limit
_PARALLAX = 0.00244  # solar horizontal parallax, degrees (8.79 arcsec)


@dataclass(frozen=True, slots=True)
class SunPosition:
    """Where the sun is in the local sky.

    Attributes
    ----------
    azimuth : float
        Degrees clockwise from north, in [0, 360).
    elevation : float
        Apparent elevation in degrees (includes atmospheric refraction).
    true_elevation : float
        Geometric elevation in degrees (no refraction).
    """

    azimuth: float
    elevation: float
    true_elevation: float


def refraction(
    true_elevation: float, pressure_hpa: float = 1010.0, temperature_c: float = 10.0
) -> float:
    """Atmospheric refraction in degrees to add to a true elevation (finite everywhere).

    Parameters
    ----------
    true_elevation : float
        Geometric elevation in degrees, -90..90.
    pressure_hpa, temperature_c : float
        Local air pressure and temperature; Bennett's formula is for 1010 hPa, 10 C.

    Returns
    -------
    float
        Refraction in degrees, >= 0; zero at the zenith and deep below the horizon.

    Examples
    --------
    >>> round(refraction(0.0), 3)
    0.483
    """
    scale = (pressure_hpa / 1010.0) * (283.0 / (273.0 + temperature_c))
    e = max(true_elevation, _HORIZON_LIMIT)
    bennett = 1.02 / (60.0 * math.tan((e + 10.3 / (e + 5.11)) * _RAD))
    if true_elevation < _HORIZON_LIMIT:
        bennett *= max(0.0, 1.0 - (_HORIZON_LIMIT - true_elevation) / _TAPER)
    return max(0.0, scale * bennett)


def _julian_day(when: datetime) -> float:
    """Julian day (UT) of an aware or naive-UTC datetime."""
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return when.timestamp() / 86400.0 + _JD_UNIX_EPOCH


def sun_position(
    when: datetime,
    lat: float,
    lon: float,
    *,
    pressure_hpa: float = 1010.0,
    temperature_c: float = 10.0,
) -> SunPosition:
    """Solar azimuth and apparent elevation at a time and place (NOAA/Meeus).

    Parameters
    ----------
    when : datetime
        The instant, in any time zone; a naive datetime is taken as UTC. Years 1900-2100
        (of the UTC date).
    lat : float
        Latitude in degrees, north positive, -90..90.
    lon : float
        Longitude in degrees, east positive (any value; wrapped).
    pressure_hpa, temperature_c : float, keyword-only
        Air pressure and temperature for the refraction correction.

    Returns
    -------
    SunPosition

    Raises
    ------
    ValueError
        For a year outside 1900-2100 or a latitude/longitude that is not a finite number in
        range.

    Examples
    --------
    >>> from datetime import datetime, timezone
    >>> p = sun_position(datetime(2024, 6, 21, 12, 0, tzinfo=timezone.utc), 51.48, 0.0)
    >>> round(p.elevation, 1)
    62.0
    """
    jd = _julian_day(when)
    if not _JD_MIN <= jd < _JD_MAX:
        raise ValueError(
            f"sun position is valid for years {_YEAR_MIN}-{_YEAR_MAX} (UTC), not {when.isoformat()}"
        )
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise ValueError(f"latitude must be in -90..90 degrees, not {lat}")
    if not math.isfinite(lon):
        raise ValueError(f"longitude must be a finite number of degrees, not {lon}")
    if not (pressure_hpa > 0.0 and temperature_c > -273.0):
        raise ValueError("pressure must be > 0 hPa and temperature above absolute zero")

    d = jd - _J2000
    t = d / 36525.0  # Julian centuries since J2000
    # Low-precision solar coordinates (Meeus ch. 25, NOAA's calculator).
    l0 = (280.46646 + t * (36000.76983 + t * 0.0003032)) % 360.0
    mr = (357.52911 + t * (35999.05029 - 0.0001537 * t)) * _RAD
    centre = (
        math.sin(mr) * (1.914602 - t * (0.004817 + 0.000014 * t))
        + math.sin(2.0 * mr) * (0.019993 - 0.000101 * t)
        + math.sin(3.0 * mr) * 0.000289
    )
    omega = (125.04452 - 1934.136261 * t) * _RAD
    nutation = -0.00478 * math.sin(omega) - 0.000367 * math.sin(2.0 * l0 * _RAD)  # dpsi
    app_long = (l0 + centre - 0.00569 + nutation) * _RAD  # aberration and nutation
    arcsec = 21.448 - t * (46.815 + t * (0.00059 - t * 0.001813))
    obliq = (23.0 + (26.0 + arcsec / 60.0) / 60.0 + 0.00256 * math.cos(omega)) * _RAD
    sin_long, cos_obliq = math.sin(app_long), math.cos(obliq)
    ra = math.atan2(cos_obliq * sin_long, math.cos(app_long))
    sin_dec = math.sin(obliq) * sin_long
    cos_dec = math.sqrt(max(0.0, 1.0 - sin_dec * sin_dec))

    # Apparent sidereal time (Meeus 12.4 + equation of the equinoxes) gives the hour angle
    # directly; this is more accurate than NOAA's truncated equation-of-time series.
    gmst = (280.46061837 + 360.98564736629 * d + t * t * (0.000387933 - t / 38710000.0)) % 360.0
    hour_angle = (gmst + nutation * cos_obliq + lon) * _RAD - ra

    latr = lat * _RAD
    sin_lat, cos_lat = math.sin(latr), math.cos(latr)
    cos_ha = math.cos(hour_angle)
    cos_zen = sin_lat * sin_dec + cos_lat * cos_dec * cos_ha
    true_el = math.asin(max(-1.0, min(1.0, cos_zen))) * _DEG
    true_el -= _PARALLAX * math.cos(true_el * _RAD)  # topocentric, as SPA
    # Azimuth from south westward (Meeus 13.5), turned to clockwise from north.
    az = (
        math.atan2(math.sin(hour_angle) * cos_dec, cos_ha * cos_dec * sin_lat - sin_dec * cos_lat)
        * _DEG
        + 180.0
    )
    az %= 360.0
    app_el = min(90.0, true_el + refraction(true_el, pressure_hpa, temperature_c))
    return SunPosition(azimuth=az, elevation=app_el, true_elevation=true_el)


def sun_vector(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector towards the sun in the world frame (x east, y north, z up).

    ``S = (sin(az) cos(el), cos(az) cos(el), sin(el))``; any azimuth (wrapped).

    Examples
    --------
    >>> sun_vector(90.0, 0.0).round(12).tolist()
    [1.0, 0.0, 0.0]
    """
    if not (math.isfinite(azimuth_deg) and math.isfinite(elevation_deg)):
        raise ValueError(f"sun direction must be finite, not ({azimuth_deg}, {elevation_deg})")
    az = (azimuth_deg % 360.0) * _RAD
    el = elevation_deg * _RAD
    cos_el = math.cos(el)
    v = np.array([math.sin(az) * cos_el, math.cos(az) * cos_el, math.sin(el)])
    unit: np.ndarray = v / np.linalg.norm(v)
    return unit
