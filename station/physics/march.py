"""The reference horizon march as a compiled loop (``shadows.horizon_reference``).

The march is a loop per point: step along the direction, sample the DEM bilinearly, keep
the steepest slope, stop when the grid ends or the highest point of the DEM could no longer
rise above what was found. Written as whole-array NumPy steps, every cell walked until the
last one finished and each step gathered a scattered sample per cell (about 20 ns each); a
compiled loop lets every point stop on its own and keeps its samples in the cache, so the
dense sky-view integral of a scene (64 marched azimuths) takes seconds instead of a minute.
The arithmetic is float64, step for step as a plain Python march would do it (the tests
compare the two); points run in threads (the loop releases the interpreter), and the
compiled code is cached on disk.

The march starts from points of the DEM (:func:`march_point_slopes`: fractional row and
column, bilinear height), the ground a perspective view's pixels see; a plan view's are
the cells' centres.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["march_point_slopes"]

Floats = NDArray[np.float64]

#: Threads the march runs in (at most the CPUs).
THREADS = 2


@njit(cache=True, inline="always")
def _bilinear(z: Floats, r: float, c: float) -> float:  # pragma: no cover - compiled
    """The DEM's bilinear height at (row ``r``, column ``c``) inside it."""
    h, w = z.shape
    ri = min(max(int(math.floor(r)), 0), h - 2)
    ci = min(max(int(math.floor(c)), 0), w - 2)
    fr, fc = r - ri, c - ci
    top = z[ri, ci] * (1 - fc) + z[ri, ci + 1] * fc
    bot = z[ri + 1, ci] * (1 - fc) + z[ri + 1, ci + 1] * fc
    return float(top * (1 - fr) + bot * fr)


@njit(cache=True, nogil=True, error_model="numpy")
def _march_points(  # pragma: no cover - compiled
    z: Floats,
    rows: Floats,
    cols: Floats,
    k0: int,
    k1: int,
    dr: float,
    dc: float,
    step: float,
    growth: float,
    t0: float,
    zmax: float,
    floor: float,
    curv: float,
    max_distance: float,
    out: Floats,
) -> None:
    """Steepest slopes (curvature included) from the points ``k0 .. k1 - 1``."""
    h, w = z.shape
    for k in range(k0, k1):
        i, j = rows[k], cols[k]
        zp = _bilinear(z, i, j)
        best = -np.inf
        t = t0
        while True:
            t += max(step, growth * t)
            r = i + dr * t
            c = j + dc * t
            if r < 0.0 or r > h - 1 or c < 0.0 or c > w - 1:
                break
            if (zmax - zp) / t - t * curv <= max(best, floor):
                break  # the highest point of the DEM can no longer rise above it
            if t > max_distance:
                break
            slope = (_bilinear(z, r, c) - zp) / t - t * curv
            if slope > best:
                best = slope
        out[k] = best


#: Points per task of the thread pool (:func:`march_point_slopes`).
POINTS_PER_TASK = 4096


def march_point_slopes(
    z: Floats,
    rows: Floats,
    cols: Floats,
    dr: float,
    dc: float,
    *,
    step: float,
    growth: float,
    t0: float,
    floor: float,
    curv: float,
    max_distance: float,
) -> Floats:
    """(N,) the steepest slope (curvature included) from each point (fractional ``rows``,
    ``cols`` inside the grid; its height bilinear) along the direction (``dr``, ``dc`` cells
    per metre), ``-inf`` where the march meets no terrain; the parameters as
    :func:`station.physics.shadows.horizon_reference_points` derives them."""
    z = np.ascontiguousarray(z, dtype=np.float64)
    r = np.ascontiguousarray(rows, dtype=np.float64).ravel()
    c = np.ascontiguousarray(cols, dtype=np.float64).ravel()
    if r.shape != c.shape:
        raise ValueError(f"rows {r.shape} and columns {c.shape} differ")
    n = r.size
    out = np.empty(n)
    zmax = float(z.max())

    def points(a: int) -> None:
        _march_points(
            z,
            r,
            c,
            a,
            min(a + POINTS_PER_TASK, n),
            dr,
            dc,
            step,
            growth,
            t0,
            zmax,
            floor,
            curv,
            max_distance,
            out,
        )

    workers = max(1, min(THREADS, os.cpu_count() or 1))
    with ThreadPoolExecutor(workers, thread_name_prefix="march") as pool:
        list(pool.map(points, range(0, n, POINTS_PER_TASK)))
    return out
