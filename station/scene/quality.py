"""Measured error of the orientation codings: angle of the normal and Lambert shading.

The shading error is what the display shows: ``255 max(0, S.N)`` against the same with the
decoded normal (for linear3 the decoded vector is not renormalised, as the device sums
the three components), over a grid of sun positions, in 8-bit levels (DN), unrounded.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from station.physics.sun import sun_vector
from station.scene.codings import ORIENTATION_CODINGS, OrientationCoding, fit_orientation
from station.scene.dem import Dem, load_dem
from station.scene.orientation import horn_normals

__all__ = [
    "DEFAULT_SUNS",
    "USUAL_SHADE_RMS_DN",
    "coding_error",
    "coding_error_table",
    "coding_warning",
    "format_table",
]

#: Sun positions (azimuth, elevation) in degrees: az 0..315 step 45 x el 15..75 step 15.
DEFAULT_SUNS: tuple[tuple[float, float], ...] = tuple(
    (float(az), float(el)) for az in range(0, 360, 45) for el in (15, 30, 45, 60, 75)
)


def coding_error(
    normals: np.ndarray,
    mask: np.ndarray,
    coding: str | OrientationCoding,
    suns: Sequence[tuple[float, float]] = DEFAULT_SUNS,
) -> dict[str, Any]:
    """Error of one orientation coding on the terrain pixels.

    Parameters
    ----------
    normals : (H, W, 3) unit normals; mask : (H, W) bool terrain pixels.
    coding : a coding name (fitted here) or a fitted :class:`OrientationCoding`.
    suns : (azimuth, elevation) pairs in degrees.

    Returns
    -------
    dict
        ``coding``, ``angle_rms_deg``, ``angle_max_deg``, ``shade_rms_dn``, ``shade_max_dn``,
        ``pixels``, ``suns``.
    """
    c = fit_orientation(coding, normals, mask) if isinstance(coding, str) else coding
    banks = c.encode(normals)
    sel = mask.ravel()
    n = normals.reshape(-1, 3)[sel]
    d = c.decode(banks).reshape(-1, 3)[sel]
    du = d / np.linalg.norm(d, axis=1, keepdims=True)
    cos = np.clip(np.sum(n * du, axis=1), -1.0, 1.0)
    ang = np.degrees(np.arccos(cos))
    s = np.stack([sun_vector(az, el) for az, el in suns], axis=1)  # (3, S)
    err = 255.0 * (np.maximum(0.0, n @ s) - np.maximum(0.0, d @ s))
    return {
        "coding": c.name,
        "angle_rms_deg": float(np.sqrt(np.mean(ang**2))),
        "angle_max_deg": float(ang.max()),
        "shade_rms_dn": float(np.sqrt(np.mean(err**2))),
        "shade_max_dn": float(np.abs(err).max()),
        "pixels": int(sel.sum()),
        "suns": len(suns),
    }


#: Shading error (DN rms over :data:`DEFAULT_SUNS`) each coding stays below on ordinary
#: terrain: the rounded-up largest of ``scene quality`` on the two sample DEMs and a
#: rough synthetic one (paper44 1.9-11.7, palette 0.8-5.7, linear3 0.1-0.4, pair88
#: 0.1-0.7).
USUAL_SHADE_RMS_DN: dict[str, float] = {
    "paper44": 12.0,
    "palette": 6.0,
    "linear3": 0.5,
    "pair88": 1.0,
}
#: A scene warns when its coding's predicted error exceeds this many times the usual one.
WARN_FACTOR = 2.0
_WARN_PIXELS = 1 << 14  # terrain pixels the prediction samples (evenly spread)
_WARN_SUNS: tuple[tuple[float, float], ...] = DEFAULT_SUNS[::3]


def coding_warning(normals: np.ndarray, mask: np.ndarray, coding: OrientationCoding) -> str | None:
    """One line when ``coding``'s predicted shading error on this scene is far above its
    usual level (:data:`USUAL_SHADE_RMS_DN` times :data:`WARN_FACTOR`), naming the coding
    that does best here; None when it is ordinary.

    The prediction samples at most 16384 terrain pixels and 14 suns, so it costs a few
    tens of milliseconds whatever the picture size; the alternatives are fitted on the
    same sample (only when a warning is due).
    """
    usual = USUAL_SHADE_RMS_DN.get(coding.name)
    n = normals.reshape(-1, 3)[np.asarray(mask, dtype=bool).ravel()]
    if usual is None or n.shape[0] == 0:
        return None
    step = max(1, n.shape[0] // _WARN_PIXELS)
    sample = np.ascontiguousarray(n[::step][:, None, :])
    every = np.ones(sample.shape[:2], dtype=bool)
    here = coding_error(sample, every, coding, _WARN_SUNS)["shade_rms_dn"]
    if here <= WARN_FACTOR * usual:
        return None
    others = {
        name: coding_error(sample, every, name, _WARN_SUNS)["shade_rms_dn"]
        for name in ORIENTATION_CODINGS
        if name != coding.name
    }
    best = min(others, key=lambda k: others[k])
    return (
        f"coding {coding.name}: predicted shading error {here:.1f} DN rms on this scene "
        f"(usually below {usual:g}); {best} would give {others[best]:.1f} DN rms"
    )


def coding_error_table(
    source: str | Dem = "sample:jacksboro",
    codings: Iterable[str] = tuple(ORIENTATION_CODINGS),
    suns: Sequence[tuple[float, float]] = DEFAULT_SUNS,
) -> list[dict[str, Any]]:
    """:func:`coding_error` of every coding on a DEM's plan view (default: Jacksboro)."""
    dem = source if isinstance(source, Dem) else load_dem(source)
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    mask = ~dem.nodata
    return [dict(coding_error(normals, mask, name, suns), source=source) for name in codings]


def format_table(rows: Iterable[dict[str, Any]]) -> str:
    """A plain-text table of :func:`coding_error_table` rows."""
    lines = [f"{'coding':<8} {'angle rms':>9} {'angle max':>9} {'DN rms':>7} {'DN max':>7}"]
    for r in rows:
        lines.append(
            f"{r['coding']:<8} {r['angle_rms_deg']:>8.3f}° {r['angle_max_deg']:>8.3f}° "
            f"{r['shade_rms_dn']:>7.3f} {r['shade_max_dn']:>7.3f}"
        )
    return "\n".join(lines)
