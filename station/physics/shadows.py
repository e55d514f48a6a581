"""Cast shadows and sky light: the exact physics the device's horizon banks approximate.

Beyond the paper, which lights every cell by its own orientation only:

- **Cast shadow.** The sun is hidden from a cell when it stands below the cell's *horizon*
  in the sun's azimuth: the largest elevation angle of the terrain seen from the cell along
  that direction. The sun is a disc of ``SUN_RADIUS_DEG`` (0.2665 degree), so the visible
  share of the direct light is the area of the disc above the horizon line
  (:func:`disc_fraction`), a soft edge half a degree wide.
- **Earth curvature.** A point at horizontal distance ``D`` lies ``D^2 / (2 R)`` below the
  tangent plane; with standard terrestrial refraction (coefficient 0.13) the effective
  radius is ``R_EFF = 6371 km / (1 - 0.13)``, consistent with the sun's *apparent* elevation
  the aspect gives.
- **Sky light.** An isotropic diffuse sky lights a cell in proportion to its *sky-view
  factor*: the cosine-weighted share of the sky hemisphere above its plane that the terrain
  leaves visible (:func:`sky_view_from_horizons`, Dozier & Frew 1990 for a tilted surface);
  1 on an open plain, ``(1 + cos S) / 2`` on an infinite slope S.

With sky light on, ``SKY_SHARE`` of the light comes from the sky:
``I' = R ((1 - SKY_SHARE) direct max(0, S.N) v + SKY_SHARE sky V`` with ``v`` the visible
share of the sun and ``V`` the sky-view factor (:func:`light_weights`); ``sky`` is the
lighting model's twilight scale, so the sky term fades through dusk as the haze does.

The reference functions here march along the exact sun direction over the DEM (bilinear
heights, quarter-cell steps) and integrate the sky over dense azimuths: the ground truth
the device's sector banks are measured against. They work on the DEM grid of a plan view
(row 0 north, ``cell_x`` east-west and ``cell_y`` north-south spacing in metres); the
``*_points`` variants march from any points of the DEM instead of its cells (the ground a
perspective view's pixels see).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from station.physics.lighting import DIRECT_FADE

__all__ = [
    "DIRECT_FLOOR_DEG",
    "R_EFF",
    "SKY_SHARE",
    "SUN_RADIUS_DEG",
    "BRACKET_CLIP_DEG",
    "BRACKET_MIN_UNIT",
    "bracket",
    "bracket_visibility",
    "disc_fraction",
    "light_weights",
    "sky_view_from_horizons",
    "sky_view_reference",
    "sky_view_reference_points",
    "sun_visibility",
    "sun_visibility_points",
    "horizon_reference",
    "horizon_reference_points",
]

Floats = NDArray[np.float64]

SUN_RADIUS_DEG = 0.2665  #: apparent radius of the sun's disc
R_EFF = 6371e3 / (1.0 - 0.13)  #: effective Earth radius with standard refraction (metres)
#: A horizon below this (degrees) never hides a sun that still gives direct light.
DIRECT_FLOOR_DEG = DIRECT_FADE[0] - 2.0 * SUN_RADIUS_DEG
SKY_SHARE = 0.2  #: share of the light that comes from the sky, when sky light is on
STEP_CELLS = 0.25  #: the reference's marching step, in cells
#: Where the march starts, in cells along the major axis: the cell's own facet (the first
#: cell around it) is its orientation, shaded by equation (3); a cast shadow comes from
#: other cells.
START_CELLS = 1.0
#: Between two sector centres each bank's horizon minus the sun's elevation, scaled by its
#: weight over the unit ``n`` (:func:`bracket_visibility`), is clipped to +- this many
#: degrees: codes beyond it need not follow a sun move.
BRACKET_CLIP_DEG = 3.0
#: The unit ``n`` is the smaller weight of a bracket but at least this, so that ``n`` times
#: the clip covers the sun's disc (0.27 degree) and the sum stays a few output entries wide.
BRACKET_MIN_UNIT = 0.1
DENSE_AZIMUTHS = 64  #: azimuths of the reference sky-view integration
SKY_GROWTH = 1.0 / 64  #: its steps grow to this share of the distance (1.6 %, past 16 cells)


def disc_fraction(x: ArrayLike) -> Floats:
    """Share of the sun's disc above the horizon, its centre ``x`` radii above it.

    0 for ``x <= -1``, 1 for ``x >= 1``; the area of a circular segment between.

    Examples
    --------
    >>> disc_fraction([-2.0, 0.0, 2.0]).tolist()
    [0.0, 0.5, 1.0]
    """
    u = np.clip(np.asarray(x, dtype=np.float64), -1.0, 1.0)
    out: Floats = 1.0 - (np.arccos(u) - u * np.sqrt(1.0 - u * u)) / math.pi
    return np.clip(out, 0.0, 1.0)


def bracket(azimuth: float, sectors: int) -> tuple[int, int, float]:
    """(lower sector, upper sector, weight of the upper) of the two sector centres either
    side of ``azimuth`` (sector ``k`` centred on ``k * 360 / sectors``).

    Examples
    --------
    >>> lower, upper, w = bracket(300.0, 64)
    >>> lower, upper, round(w, 3)
    (53, 54, 0.333)
    """
    u = (azimuth % 360.0) / (360.0 / sectors)
    k = int(math.floor(u))
    return k % sectors, (k + 1) % sectors, u - k


def bracket_visibility(
    h_a: ArrayLike, h_b: ArrayLike, weight_b: float, sun_elevation: float
) -> Floats:
    """The share of the sun's disc above the horizon interpolated between two sectors.

    The horizon is ``(1 - w) h_a + w h_b`` (``w = weight_b``, degrees). What the device
    evaluates is that in units of ``n``, the smaller weight (at least ``BRACKET_MIN_UNIT``),
    each term clipped: ``u = sum_p clip((h_p - e) w_p / n, +-T)`` with
    ``T = BRACKET_CLIP_DEG``, and the disc's share ``n u`` degrees below the sun. The
    smaller weight's term is then its bank's horizon alone (a sun move along the bracket
    changes none of it), the larger's is clipped outside a narrow band around the sun, and
    where neither is clipped this is the exact interpolation.

    Examples
    --------
    >>> bracket_visibility([9.0, 12.0, 12.0], [11.0, 8.0, 9.0], 0.5, 10.0).round(3).tolist()
    [0.5, 0.5, 0.0]
    """
    w = float(weight_b)
    n = max(min(w, 1.0 - w), BRACKET_MIN_UNIT)
    t = BRACKET_CLIP_DEG
    u_a = np.clip((np.asarray(h_a, dtype=np.float64) - sun_elevation) * ((1.0 - w) / n), -t, t)
    u_b = np.clip((np.asarray(h_b, dtype=np.float64) - sun_elevation) * (w / n), -t, t)
    return disc_fraction(-(u_a + u_b) * n / SUN_RADIUS_DEG)


def light_weights(skylight: bool) -> tuple[float, float]:
    """(weight of the direct term, weight of the sky term) of the lighting model."""
    return (1.0 - SKY_SHARE, SKY_SHARE) if skylight else (1.0, 0.0)


def sky_view_from_horizons(horizons: ArrayLike, azimuths: ArrayLike, normals: ArrayLike) -> Floats:
    """Cosine-weighted sky-view factor from horizon angles in equally spaced azimuths.

    Parameters
    ----------
    horizons : (K, H, W) array
        Horizon elevation angle in degrees per azimuth (``-inf``/-90: nothing in the way).
    azimuths : (K,) array
        The azimuths in degrees, equally spaced over the full circle.
    normals : (H, W, 3) array
        Unit normals (x east, y north, z up).

    Returns
    -------
    numpy.ndarray
        (H, W) in [0, 1]: the irradiance of an isotropic sky on the cell's plane, relative
        to an unobstructed horizontal plane. In each azimuth the sky starts at the highest of
        the terrain's horizon, the cell's own plane and the horizontal (the sky is the
        upper hemisphere, as in Dozier & Frew), and the elevation integral of
        ``(N . w) cos e`` over it is done in closed form.
    """
    h_deg = np.asarray(horizons, dtype=np.float64)
    az = np.radians(np.asarray(azimuths, dtype=np.float64))
    n = np.asarray(normals, dtype=np.float64)
    nz = np.maximum(n[..., 2], 1e-6)
    out = np.zeros(n.shape[:2])
    for k in range(len(az)):
        dn = n[..., 0] * math.sin(az[k]) + n[..., 1] * math.cos(az[k])  # N . d
        plane = np.arctan(-dn / nz)  # the cell's own plane in this azimuth
        # the sky is the upper hemisphere, above the terrain's horizon and the cell's plane
        h = np.maximum(np.radians(np.nan_to_num(h_deg[k], neginf=-90.0)), plane)
        h = np.clip(h, 0.0, 0.5 * math.pi)
        out += 0.5 * nz * np.cos(h) ** 2 + dn * (0.25 * math.pi - 0.5 * h - 0.25 * np.sin(2 * h))
    res: Floats = np.clip(out * (2.0 / len(az)), 0.0, 1.0)  # (1/pi) * sum * (2 pi / K)
    return res


def _cell_centres(elevation: ArrayLike) -> tuple[Floats, Floats]:
    """(rows, cols) of every cell of a grid, flattened: the points a plan view marches from."""
    rows, cols = np.indices(np.shape(elevation), dtype=np.float64)
    return rows.ravel(), cols.ravel()


def horizon_reference(
    elevation: ArrayLike,
    cell_x: float,
    cell_y: float,
    azimuth: float,
    *,
    above: float = -90.0,
    step_cells: float = STEP_CELLS,
    growth: float = 0.0,
    start: float = START_CELLS,
    max_distance: float = math.inf,
) -> Floats:
    """Horizon angle (degrees) of every cell in one azimuth, by marching over the DEM.

    Heights are interpolated bilinearly every ``step_cells`` cells along the direction until
    the march leaves the grid (``growth`` > 0: the step grows to ``growth`` times the
    distance once that is longer, for integrals over many azimuths). ``above``: only
    horizons above this angle matter (a shadow test at that sun elevation): a cell stops as
    soon as the highest point of the DEM could no longer rise above it, and cells whose
    horizon stays below it report at most ``above`` (they may report less). The march
    starts ``start`` cells out (the cell's own facet is its orientation, equation 3).
    ``-inf`` (no terrain in the way) comes out as -90. It is the march of
    :func:`horizon_reference_points` from the cells' centres.
    """
    rows, cols = _cell_centres(elevation)
    hz = horizon_reference_points(
        elevation,
        cell_x,
        cell_y,
        azimuth,
        rows,
        cols,
        above=above,
        step_cells=step_cells,
        growth=growth,
        start=start,
        max_distance=max_distance,
    )
    return hz.reshape(np.shape(elevation))


def horizon_reference_points(
    elevation: ArrayLike,
    cell_x: float,
    cell_y: float,
    azimuth: float,
    rows: ArrayLike,
    cols: ArrayLike,
    *,
    above: float = -90.0,
    step_cells: float = STEP_CELLS,
    growth: float = 0.0,
    start: float = START_CELLS,
    max_distance: float = math.inf,
) -> Floats:
    """:func:`horizon_reference` from points of the DEM: (N,) degrees.

    ``rows``, ``cols`` (N,) fractional grid positions inside the DEM (what a perspective
    view's pixels see), each at its bilinear height (a point on a cell centre has the
    cell's own).
    """
    from station.physics.march import march_point_slopes  # numba: loaded only when marching

    a = math.radians(azimuth)
    dr, dc = -math.cos(a) / cell_y, math.sin(a) / cell_x  # cells per metre
    step = step_cells * min(cell_x, cell_y)
    near = 1.0 / max(abs(dr), abs(dc))  # metres to the next row or column of cells
    best = march_point_slopes(
        np.asarray(elevation, dtype=np.float64),
        np.asarray(rows, dtype=np.float64),
        np.asarray(cols, dtype=np.float64),
        dr,
        dc,
        step=step,
        growth=growth,
        t0=start * near - max(step, growth * start * near),  # the first sample at ``start``
        floor=math.tan(math.radians(max(above, -89.0))),
        curv=1.0 / (2.0 * R_EFF),
        max_distance=max_distance,
    )
    out: Floats = np.degrees(np.arctan(best))
    return np.nan_to_num(out, neginf=-90.0)


def sun_visibility(
    elevation: ArrayLike, cell_x: float, cell_y: float, azimuth: float, sun_elevation: float
) -> Floats:
    """The exact share of the sun's disc each cell sees (0 shadowed .. 1 lit), (H, W).

    The horizon is marched along the sun's own azimuth (:func:`horizon_reference`) only as
    far as it can still reach the sun's lower limb.
    """
    rows, cols = _cell_centres(elevation)
    vis = sun_visibility_points(elevation, cell_x, cell_y, azimuth, sun_elevation, rows, cols)
    return vis.reshape(np.shape(elevation))


def sky_view_reference(
    elevation: ArrayLike,
    cell_x: float,
    cell_y: float,
    normals: ArrayLike,
    *,
    azimuths: int = DENSE_AZIMUTHS,
) -> Floats:
    """The sky-view factor by dense integration: marched horizons in ``azimuths``
    directions (offset half a step from north, so none is a device sector's centre)."""
    rows, cols = _cell_centres(elevation)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    svf = sky_view_reference_points(elevation, cell_x, cell_y, rows, cols, n, azimuths=azimuths)
    return svf.reshape(np.shape(elevation))


def sun_visibility_points(
    elevation: ArrayLike,
    cell_x: float,
    cell_y: float,
    azimuth: float,
    sun_elevation: float,
    rows: ArrayLike,
    cols: ArrayLike,
) -> Floats:
    """:func:`sun_visibility` of points of the DEM (fractional ``rows``, ``cols``), (N,)."""
    lower = sun_elevation - SUN_RADIUS_DEG
    hz = horizon_reference_points(elevation, cell_x, cell_y, azimuth, rows, cols, above=lower)
    return disc_fraction((sun_elevation - hz) / SUN_RADIUS_DEG)


def sky_view_reference_points(
    elevation: ArrayLike,
    cell_x: float,
    cell_y: float,
    rows: ArrayLike,
    cols: ArrayLike,
    normals: ArrayLike,
    *,
    azimuths: int = DENSE_AZIMUTHS,
) -> Floats:
    """:func:`sky_view_reference` of points of the DEM: (N,) from their positions
    (fractional ``rows``, ``cols``) and (N, 3) unit ``normals`` (the surface's there)."""
    az = (np.arange(azimuths) + 0.5) * (360.0 / azimuths)
    hz = np.stack(
        # a horizon below the horizontal lets the whole sky in (the integral clips it)
        [
            horizon_reference_points(
                elevation, cell_x, cell_y, float(a), rows, cols, above=0.0, growth=SKY_GROWTH
            )
            for a in az
        ]
    )
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 1, 3)
    out: Floats = sky_view_from_horizons(hz[:, :, None], az, n)[:, 0]
    return out
