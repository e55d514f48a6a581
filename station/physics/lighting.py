"""Lighting of the scene for one sun position: direction, direct-light and sky scales.

Equation (3) of the paper only knows a sun direction. A sun at or below the horizon needs
two more numbers so the aspect stays physical (and free of NaN) through sunset:

``direct``
    The direct sunlight scale. The sun is a disc of 0.27 degree radius seen through an
    airmass that grows steeply at the horizon, so its light does not switch off at
    elevation 0: it fades smoothly (a C1 smoothstep) from 1 at an apparent elevation of
    +2 degrees to 0 at -1 degree (upper limb well below the horizon).
``sky``
    The scale of the horizon radiance ``I_k00``: 1 while the sun is up, fading smoothly
    through civil twilight (apparent elevation 0 to -6 degrees) to a small night floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from station.physics.sun import sun_vector

__all__ = ["DIRECT_FADE", "NIGHT_SKY", "SKY_FADE", "Lighting", "smoothstep"]

DIRECT_FADE = (-1.0, 2.0)  # apparent elevation (degrees): direct light 0 .. 1
SKY_FADE = (-6.0, 0.0)  # civil twilight: sky scale NIGHT_SKY .. 1
NIGHT_SKY = 0.02  # sky scale at night (moon/starlight/airglow floor)


def smoothstep(x: float, lo: float, hi: float) -> float:
    """0 below ``lo``, 1 above ``hi``, ``3u^2 - 2u^3`` between (continuous slope)."""
    u = min(1.0, max(0.0, (x - lo) / (hi - lo)))
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True, eq=False)
class Lighting:
    """Sun direction and the direct/sky light scales (see the module docstring).

    Attributes
    ----------
    sun : numpy.ndarray, shape (3,)
        Unit vector towards the sun (x east, y north, z up); read-only.
    direct : float
        Direct-light scale in [0, 1].
    sky : float
        Scale in [0, 1] applied to the horizon radiance ``I_k00``.
    """

    sun: np.ndarray
    direct: float = 1.0
    sky: float = 1.0

    def __post_init__(self) -> None:
        v = np.array(self.sun, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(v))
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(f"sun vector must be finite and non-zero, not {self.sun!r}")
        v = v / norm
        v.setflags(write=False)
        object.__setattr__(self, "sun", v)
        for name in ("direct", "sky"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], not {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_sun(cls, azimuth_deg: float, elevation_deg: float) -> Lighting:
        """Lighting for a sun at an azimuth (clockwise from north) and apparent elevation.

        Parameters
        ----------
        azimuth_deg : float
            Any finite value (wrapped to 0..360).
        elevation_deg : float
            Apparent elevation, -90..90 degrees.

        Examples
        --------
        >>> Lighting.from_sun(180.0, 30.0).direct
        1.0
        >>> Lighting.from_sun(180.0, -10.0).direct, Lighting.from_sun(180.0, -10.0).sky
        (0.0, 0.02)
        """
        if not (math.isfinite(elevation_deg) and -90.0 <= elevation_deg <= 90.0):
            raise ValueError(f"sun elevation must be in -90..90 degrees, not {elevation_deg}")
        direct = smoothstep(elevation_deg, *DIRECT_FADE)
        sky = NIGHT_SKY + (1.0 - NIGHT_SKY) * smoothstep(elevation_deg, *SKY_FADE)
        return cls(sun=sun_vector(azimuth_deg, elevation_deg), direct=direct, sky=sky)

    @property
    def azimuth(self) -> float:
        """Sun azimuth in degrees clockwise from north, [0, 360)."""
        return math.degrees(math.atan2(self.sun[0], self.sun[1])) % 360.0

    @property
    def elevation(self) -> float:
        """Sun elevation in degrees."""
        return math.degrees(math.asin(max(-1.0, min(1.0, float(self.sun[2])))))

    def _key(self) -> tuple[float, ...]:
        return (*(float(c) for c in self.sun), self.direct, self.sky)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Lighting):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (
            f"Lighting(azimuth={self.azimuth:.3f}, elevation={self.elevation:.3f}, "
            f"direct={self.direct:.4f}, sky={self.sky:.4f})"
        )
