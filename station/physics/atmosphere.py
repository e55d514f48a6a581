"""Haze: visibility to per-channel scattering coefficients and horizon radiance (eq. 4).

Koschmieder's law relates the meteorological visibility ``V`` (contrast threshold 2%) to
the extinction coefficient at 550 nm: ``Z = -ln(0.02) / V = 3.912 / V``. Haze scatters blue
more than red; we give each channel ``Z_k = 3.912 / V * (lambda_k / 550 nm) ** -q`` with
``lambda = 650, 550, 450 nm`` for R, G, B (an Angstrom law). The default ``q = 1.3`` is
Angstrom's classic value for continental aerosol; ``wavelength_exponent="kruse"`` uses
Kruse's visibility-dependent exponent instead (1.6 above 50 km, 1.3 from 6 to 50 km,
``0.585 V^(1/3)`` below 6 km: thick haze and fog are nearly grey).

Units: ``Z_k`` in 1/m (V is given in km), depth ``D`` in metres. ``V = math.inf`` gives
``Z_k = 0`` exactly and a transmittance of exactly 1 at every depth (infinite included);
very small ``V`` (10 m) gives a transmittance that underflows cleanly to 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["DEFAULT_HORIZON", "KOSCHMIEDER", "WAVELENGTHS_NM", "Atmosphere", "kruse_exponent"]

KOSCHMIEDER = -math.log(0.02)  # 3.912: visibility at a 2% contrast threshold
WAVELENGTHS_NM = (650.0, 550.0, 450.0)  # R, G, B
DEFAULT_EXPONENT = 1.3
DEFAULT_HORIZON = (0.66, 0.71, 0.80)  # bluish-grey haze, relative radiance units
#: Largest scattering coefficient (1/m), the dense-fog limit: a visibility of 4 micrometres;
#: shorter ones (down to the smallest float) are the same opaque fog at any depth.
MAX_SCATTERING = 1e6


def kruse_exponent(visibility_km: float) -> float:
    """Kruse's wavelength exponent ``q(V)`` (V in km)."""
    if visibility_km > 50.0:
        return 1.6
    if visibility_km > 6.0:
        return 1.3
    return 0.585 * math.pow(float(visibility_km), 1.0 / 3.0)


def _check_rgb(
    name: str, values: tuple[float, float, float], lo: float, hi: float
) -> tuple[float, float, float]:
    out = [float(v) for v in values]
    if len(out) != 3 or not all(math.isfinite(v) and lo <= v <= hi for v in out):
        raise ValueError(f"{name} must be three finite values in [{lo}, {hi}], not {values!r}")
    return (out[0], out[1], out[2])


@dataclass(frozen=True)
class Atmosphere:
    """Scattering coefficients and horizon radiance of equation (4).

    Attributes
    ----------
    scattering : tuple of 3 floats
        ``Z_k`` for R, G, B in 1/m, >= 0 (0 = clear).
    horizon : tuple of 3 floats
        Horizon radiance ``I_k00`` for R, G, B, 0..1 (relative radiance units).
    """

    scattering: tuple[float, float, float] = (0.0, 0.0, 0.0)
    horizon: tuple[float, float, float] = DEFAULT_HORIZON

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "scattering", _check_rgb("scattering", self.scattering, 0.0, math.inf)
        )
        object.__setattr__(self, "horizon", _check_rgb("horizon", self.horizon, 0.0, 1.0))

    @classmethod
    def from_visibility(
        cls,
        visibility_km: float,
        horizon: tuple[float, float, float] | None = None,
        wavelength_exponent: float | Literal["kruse"] = DEFAULT_EXPONENT,
    ) -> Atmosphere:
        """Atmosphere for a meteorological visibility (Koschmieder + Angstrom/Kruse).

        Parameters
        ----------
        visibility_km : float
            Visibility in km, > 0; ``math.inf`` for a clear atmosphere.
        horizon : tuple of 3 floats, optional
            Horizon radiance ``I_k00``; default ``DEFAULT_HORIZON`` (bluish grey).
        wavelength_exponent : float or "kruse"
            Angstrom exponent ``q`` (default 1.3), or Kruse's ``q(V)``.

        Examples
        --------
        >>> a = Atmosphere.from_visibility(10.0)
        >>> round(a.scattering[1] * 1000, 4)  # per km, green = 3.912 / V
        0.3912
        >>> Atmosphere.from_visibility(math.inf).is_clear
        True
        """
        v = float(visibility_km)
        if math.isnan(v) or v <= 0.0:
            raise ValueError(f"visibility must be > 0 km (math.inf = clear), not {visibility_km}")
        q = kruse_exponent(v) if wavelength_exponent == "kruse" else float(wavelength_exponent)
        if not math.isfinite(q):
            raise ValueError(f"wavelength exponent must be finite, not {wavelength_exponent}")
        # A visibility below 4 micrometres (whose coefficient may overflow) is the dense fog.
        base = 0.0 if math.isinf(v) else min(KOSCHMIEDER / (v * 1000.0), MAX_SCATTERING)
        zr, zg, zb = (base * (lam / 550.0) ** -q for lam in WAVELENGTHS_NM)
        return cls(scattering=(zr, zg, zb), horizon=DEFAULT_HORIZON if horizon is None else horizon)

    @classmethod
    def clear(cls, horizon: tuple[float, float, float] | None = None) -> Atmosphere:
        """No haze: ``Z_k = 0``, transmittance 1 (equation (3) only)."""
        return cls(
            scattering=(0.0, 0.0, 0.0), horizon=DEFAULT_HORIZON if horizon is None else horizon
        )

    @property
    def is_clear(self) -> bool:
        """True when no channel scatters (the renderer then skips equation (4))."""
        return all(z == 0.0 for z in self.scattering)

    @property
    def visibility_km(self) -> float:
        """The Koschmieder visibility of the green (550 nm) channel, km (inf when clear)."""
        z = self.scattering[1]
        return math.inf if z == 0.0 else KOSCHMIEDER / z / 1000.0

    def transmittance(self, depth_m: np.ndarray) -> np.ndarray:
        """``exp(-Z_k D)`` per channel, shape ``depth.shape + (3,)``, in [0, 1].

        Negative depths count as 0; ``inf`` depth gives 0 in a scattering channel and 1
        in a clear one (never NaN). NaN depth is rejected.
        """
        d = np.asarray(depth_m, dtype=np.float64)
        if np.isnan(d).any():
            raise ValueError("depth contains NaN")
        d = np.maximum(d, 0.0)[..., None]
        z = np.asarray(self.scattering, dtype=np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            optical = np.where(z > 0.0, z * d, 0.0)
        return np.exp(-optical)
