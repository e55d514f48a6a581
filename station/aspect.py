"""The aspect of a scene: what the operator asks to see (sun, haze, albedo, colour, method).

An :class:`Aspect` is a small frozen value; the compiler turns (scene, profile, aspect) into
a device program and the controller sends only what changed between two aspects. The sun is
given either directly (azimuth/elevation) or by date, time and place, so the seasonal and
diurnal changes of the paper's title are one ``with_(time=...)`` away.

``shading=False`` is the paper's case 2, *visibility* alone: the haze of equation (4) over
an intensity the sun does not shade, ``I'_k = R_k`` (an aerial photograph already carries
its own illumination). The sun is then still given but ignored for the picture.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.sun import sun_position

__all__ = ["Aspect", "ALBEDO_MODES", "METHODS"]

ALBEDO_MODES = ("constant", "photo")
METHODS = ("auto", "multipass", "cascade")


@dataclass(frozen=True)
class Aspect:
    """One aspect of the scene.

    Attributes
    ----------
    sun_azimuth, sun_elevation : float or None
        Sun in degrees (clockwise from north; apparent elevation); or None with ``time``.
    time, lat, lon : datetime, float, float or None
        Date, time (tz-aware; naive = UTC) and place; used when the azimuth is None.
    visibility_km : float
        Meteorological visibility; ``math.inf`` = no haze (no depth bank, no haze pass).
    albedo : {"constant", "photo"}
        ``constant`` uses ``colour`` everywhere (no albedo bank); ``photo`` the scene's banks.
    colour : tuple of 3 floats
        The constant albedo per channel R, G, B, 0..1.
    method : {"auto", "multipass", "cascade"}
        How equation (5) is evaluated: write-back passes, or cascaded processors.
    monochrome : bool
        One channel only (green albedo bank, green haze coefficients) shown as grey: one
        evaluation per pass instead of three, and fewer banks.
    shading : bool
        True: ``I'_k = R_k max(0, S.N)`` (equation 3). False: case 2, ``I'_k = R_k``: no sun
        term, no orientation bank; the sun and time fields do not change the picture (the
        horizon radiance is the daylight one, see :meth:`lighting`).
    shadows : bool
        Cast shadows: the direct term times the share of the sun's disc above the cell's
        horizon (interpolated between the horizon banks of the two sectors either side of
        the sun; ``station.physics.shadows``).
    skylight : bool
        Sky light: ``I'_k = R_k ((1 - s) direct S.N v + s sky V)`` with the sky's share
        ``s`` and the sky-view factor ``V`` (the ``skyview`` bank).
    """

    sun_azimuth: float | None = None
    sun_elevation: float | None = None
    time: datetime | None = None
    lat: float | None = None
    lon: float | None = None
    visibility_km: float = math.inf
    albedo: str = "constant"
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    method: str = "auto"
    monochrome: bool = False
    shading: bool = True
    shadows: bool = False
    skylight: bool = False

    def __post_init__(self) -> None:
        direct = self.sun_azimuth is not None or self.sun_elevation is not None
        if direct:
            if self.sun_azimuth is None or self.sun_elevation is None:
                raise ValueError("give both sun_azimuth and sun_elevation")
            if not (
                math.isfinite(self.sun_azimuth)
                and math.isfinite(self.sun_elevation)
                and -90.0 <= self.sun_elevation <= 90.0
            ):
                raise ValueError("sun azimuth must be finite and elevation in -90..90 degrees")
        else:
            if self.time is None or self.lat is None or self.lon is None:
                raise ValueError("give the sun as azimuth/elevation or as time + lat + lon")
            if not (-90.0 <= self.lat <= 90.0 and -180.0 <= self.lon <= 360.0):
                raise ValueError(f"latitude/longitude out of range: {self.lat}, {self.lon}")
        v = float(self.visibility_km)
        if math.isnan(v) or v <= 0.0:
            raise ValueError(f"visibility must be > 0 km (inf = no haze), not {v}")
        if self.albedo not in ALBEDO_MODES:
            raise ValueError(f"albedo must be one of {ALBEDO_MODES}, not {self.albedo!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {self.method!r}")
        colour = tuple(float(c) for c in self.colour)
        if len(colour) != 3 or not all(0.0 <= c <= 1.0 for c in colour):
            raise ValueError(f"colour must be three values in 0..1, not {self.colour!r}")
        object.__setattr__(self, "colour", colour)
        object.__setattr__(self, "visibility_km", v)
        object.__setattr__(self, "shading", bool(self.shading))
        object.__setattr__(self, "shadows", bool(self.shadows))
        object.__setattr__(self, "skylight", bool(self.skylight))
        if not self.shading and (self.shadows or self.skylight):
            raise ValueError("shadows and sky light need shading (they light the terrain)")

    # ------------------------------------------------------------------ derived physics

    def sun(self) -> tuple[float, float]:
        """(azimuth, apparent elevation) in degrees."""
        if self.sun_azimuth is not None and self.sun_elevation is not None:
            return float(self.sun_azimuth) % 360.0, float(self.sun_elevation)
        assert self.time is not None and self.lat is not None and self.lon is not None
        pos = sun_position(self.time, self.lat, self.lon)
        return pos.azimuth, pos.elevation

    def lighting(self) -> Lighting:
        """Sun direction and direct/sky scales (no NaN below the horizon).

        Without shading (case 2) the picture does not depend on the sun: full daylight
        (sun at the zenith, ``direct = sky = 1``) whatever the sun fields say, so a sun or
        time change leaves the program, and the wire, untouched.
        """
        if not self.shading:
            return Lighting(sun=np.array([0.0, 0.0, 1.0]), direct=1.0, sky=1.0)
        az, el = self.sun()
        return Lighting.from_sun(az, max(-90.0, min(90.0, el)))

    def atmosphere(self) -> Atmosphere | None:
        """The haze of equation (4), or None for no haze (infinite visibility)."""
        if math.isinf(self.visibility_km):
            return None
        atm = Atmosphere.from_visibility(self.visibility_km)
        if self.monochrome:
            z, h = atm.scattering[1], atm.horizon[1]
            atm = dataclasses.replace(atm, scattering=(z, z, z), horizon=(h, h, h))
        return atm

    @property
    def hazy(self) -> bool:
        return not math.isinf(self.visibility_km)

    def albedo_colour(self) -> tuple[float, float, float]:
        """The constant albedo actually used (monochrome: the green value in every channel)."""
        if self.monochrome:
            return (self.colour[1],) * 3
        return self.colour

    def with_(self, **changes: object) -> Aspect:
        """A copy with some fields changed; giving a sun drops the time, and vice versa."""
        if ("sun_azimuth" in changes or "sun_elevation" in changes) and "time" not in changes:
            if self.sun_azimuth is None:  # from a time-based sun: keep where it stands now
                az, el = self.sun()
                changes.setdefault("sun_azimuth", az)
                changes.setdefault("sun_elevation", el)
            changes.setdefault("time", None)
            changes.setdefault("lat", None)
            changes.setdefault("lon", None)
        elif "time" in changes and changes["time"] is not None:
            changes.setdefault("sun_azimuth", None)
            changes.setdefault("sun_elevation", None)
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def to_json(self) -> dict[str, object]:
        """A JSON-friendly description (reports, session recordings)."""
        out: dict[str, object] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("shadows", "skylight") and not v:
                continue  # off by default: recordings made before them read the same
            if isinstance(v, datetime):
                v = v.isoformat()
            elif isinstance(v, float) and math.isinf(v):
                v = "inf"
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out
