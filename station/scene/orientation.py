"""Surface orientation by Horn's 3x3 method, and the gdaldem-style hillshade built on it.

Conventions (CONTRACTS): x east, y north, z up; row 0 of a grid is north, so the north
derivative takes the rows in reverse. Horn (1981) weights the centre row/column twice:

    dz/dx = ((z3 + 2 z6 + z9) - (z1 + 2 z4 + z7)) / (8 cell_x)
    dz/dy = ((z1 + 2 z2 + z3) - (z7 + 2 z8 + z9)) / (8 cell_y)     (z1 z2 z3 = north row)

and the unit normal is (-dz/dx, -dz/dy, 1) normalised. Edges: the grid is padded by linear
extrapolation (``2 a - b``), which is what ``gdaldem -compute_edges`` does and which keeps
a plane exact up to the border; ``edges="replicate"`` repeats the border instead.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from station.physics.sun import sun_vector

__all__ = ["horn_gradients", "horn_normals", "hillshade"]

Edges = Literal["extrapolate", "replicate"]


def _pad(z: np.ndarray, edges: Edges) -> np.ndarray:
    if edges == "replicate":
        return np.pad(z, 1, mode="edge")
    if edges != "extrapolate":
        raise ValueError(f"edges must be 'extrapolate' or 'replicate', not {edges!r}")
    p = np.empty((z.shape[0] + 2, z.shape[1] + 2), dtype=np.float64)
    p[1:-1, 1:-1] = z
    p[0, 1:-1] = 2 * z[0] - z[1]
    p[-1, 1:-1] = 2 * z[-1] - z[-2]
    p[:, 0] = 2 * p[:, 1] - p[:, 2]
    p[:, -1] = 2 * p[:, -2] - p[:, -3]
    return p


def horn_gradients(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    z_factor: float = 1.0,
    *,
    edges: Edges = "extrapolate",
) -> tuple[np.ndarray, np.ndarray]:
    """Horn's 3x3 estimate of (dz/dx, dz/dy), x east and y north, in metres per metre.

    Parameters
    ----------
    elevation : (H, W) array
        North-up grid (row 0 north), H, W >= 2.
    cell_x, cell_y : float
        East-west and north-south spacing in the elevation's horizontal unit (metres).
    z_factor : float
        Vertical exaggeration (elevations are multiplied by it).
    edges : {"extrapolate", "replicate"}
        How the border cells get their missing neighbours.

    Returns
    -------
    dzdx, dzdy : (H, W) float64
    """
    z = np.asarray(elevation, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"elevation must be 2-D with both sides >= 2, got {z.shape}")
    p = _pad(z, edges)
    if z_factor != 1.0:
        p = p * z_factor
    h, w = z.shape
    # Separable: a [1, 2, 1] smoothing across, a central difference along.
    cols = p[:, 2:] - p[:, :-2]  # east - west, per padded row
    dzdx = cols[0:h] + cols[2 : h + 2]
    dzdx += 2.0 * cols[1 : h + 1]
    dzdx *= 1.0 / (8.0 * cell_x)
    rows = p[0:h] - p[2 : h + 2]  # north - south, per padded column
    dzdy = rows[:, 0:w] + rows[:, 2 : w + 2]
    dzdy += 2.0 * rows[:, 1 : w + 1]
    dzdy *= 1.0 / (8.0 * cell_y)
    return dzdx, dzdy


def horn_normals(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    z_factor: float = 1.0,
    *,
    edges: Edges = "extrapolate",
) -> np.ndarray:
    """Unit surface normals (H, W, 3) in the world frame (x east, y north, z up).

    ``N = (-dz/dx, -dz/dy, 1) / |.|`` with Horn's gradients; ``nz > 0`` everywhere.

    Examples
    --------
    >>> z = np.add.outer(np.zeros(4), np.arange(5.0))  # rises to the east, 1 m per cell
    >>> horn_normals(z, 1.0, 1.0)[2, 2].round(4)
    array([-0.7071, -0.    ,  0.7071])
    """
    dzdx, dzdy = horn_gradients(elevation, cell_x, cell_y, z_factor, edges=edges)
    n = np.empty(dzdx.shape + (3,), dtype=np.float64)
    inv = np.multiply(dzdx, dzdx)
    inv += dzdy * dzdy
    inv += 1.0
    np.sqrt(inv, out=inv)
    np.divide(1.0, inv, out=inv)
    np.multiply(dzdx, inv, out=n[..., 0])
    np.negative(n[..., 0], out=n[..., 0])
    np.multiply(dzdy, inv, out=n[..., 1])
    np.negative(n[..., 1], out=n[..., 1])
    n[..., 2] = inv
    return n


def hillshade(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
    z_factor: float = 1.0,
    *,
    compute_edges: bool = False,
) -> np.ndarray:
    """gdaldem-style hillshade: ``1 + 254 max(0, S.N)`` on the float64 Horn normal.

    As ``gdaldem hillshade`` (DESIGN section 8): values 1..255 on the terrain and the outer
    ring of cells 0 (nodata) unless ``compute_edges``, in which case the border uses the
    linearly extrapolated neighbours as ``-compute_edges`` does. Unrounded float64.
    """
    n = horn_normals(elevation, cell_x, cell_y, z_factor, edges="extrapolate")
    s = sun_vector(azimuth_deg, altitude_deg)
    out: np.ndarray = 1.0 + 254.0 * np.maximum(0.0, n @ s)
    if not compute_edges:
        out[0, :] = out[-1, :] = 0.0
        out[:, 0] = out[:, -1] = 0.0
    return out
