"""Horizon banks: the horizon angle of every cell per azimuth sector, and its sky-view factor.

Preprocessing for cast shadows and sky light (``station.physics.shadows`` has the physics).
The device tests the sun against the horizon interpolated between the two sector centres
either side of it, through LUTs, so the scene carries one 8-bit bank per sector
(``horizon_00`` .. ``horizon_NN``, sector ``k`` centred on azimuth ``k * 360 / N``) and one
``skyview`` bank; only the banks of the sun's two sectors are ever on the device.

**The sweep.** The horizon of a cell in one direction is the steepest line from it to any
terrain point behind it along that direction. The grid is turned so that the direction
points up the rows, ``s`` columns sideways per row (``0 <= s <= 1``). The near field,
``NEAR_ROWS`` rows, is marched exactly on each cell's own line: its crossings of the rows
and columns are bilinear samples of the grid. The far field comes from the digital lines
one column apart (heights linear along each row), pooled along each line into a pyramid
of blocks of ``2^L`` rows that keeps each
block's highest point (a real terrain point: the pooling never raises a horizon, and a
block is at most a seventh of its distance); from the top level down, each block keeps the
steepest of its parent's point and the ``FAR_OFFSETS + 1`` blocks an octave of distance up
the line, seen from the block's middle height. A cell takes the far horizon of the two
lines beside it, weighted by its distance to them, corrected for its own height against
theirs (exact on a plane). Against the marched reference the angles are closer than the
exact hull walk along the lines that an earlier version made (RMS 0.05-0.09 deg against
0.08-0.13 deg on Jacksboro). Earth curvature (with standard refraction, ``R_EFF``) enters
the far field as ``z - u^2 / (2 R)`` on the distance
``u`` along the line, and a ``-u / R`` correction of each cell's slope; the near field
takes ``-d / (2 R)`` on its own distance ``d``.

The loops run compiled (:mod:`station.scene.horizon_kernels`, row by row so each row's work
stays in the cache); the sectors that turn the grid the same way share one turned copy of
it, and those groups run side by side in threads. :func:`horizon_banks` codes each sector as
it is swept and adds its term to the sky-view factor on the way (the integral of
:func:`station.physics.shadows.sky_view_from_horizons`, in terms of the slopes: no angle of
every sector is kept, and no trigonometric call is made per cell).

**Perspective views.** A perspective picture's pixels are not DEM cells, but each sees one
point of the DEM (:func:`station.scene.views.dem_positions`). Its banks are the plan-grid
horizons and sky view of the whole DEM sampled at those points (``PERSPECTIVE_SAMPLING``),
coded over the range the terrain pixels reach. The map is not stored: it is the render of
the recorded camera over the DEM, made again when needed (a fraction of a second), so the
bundle keeps only the DEM (``SceneBundle.dem_elevation``), which the exact reference needs
anyway; the reference marches from each pixel's own point of the DEM
(:func:`station.physics.shadows.sun_visibility_points`).

Quantisation (recorded in the bundle, :class:`HorizonCoding`, :class:`SkyViewCoding`):
horizon angles uniform in degrees over the range the sector's cells reach (clipped below
at ``FLOOR_DEG``: a horizon below it never hides a sun that gives direct light), the
sky-view factor uniform over its range.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from station.errors import SceneError
from station.physics.shadows import DIRECT_FLOOR_DEG, R_EFF
from station.scene.codings import BankCoding
from station.scene.quantise import padded_bounds, padded_range, uniform_centres, uniform_codes

__all__ = [
    "SECTORS",
    "FLOOR_DEG",
    "HorizonCoding",
    "SkyViewCoding",
    "HorizonBanks",
    "horizon_angles",
    "horizon_banks",
    "sector_of",
    "sector_bank",
    "sector_banks",
    "has_horizon",
    "add_horizon",
    "ground_points",
    "reference_light",
]

Floats = NDArray[np.float64]
F32 = NDArray[np.float32]

#: Sectors of the horizon banks: 64 sectors of 5.625 degrees. The device interpolates the
#: horizon between the two sector centres either side of the sun; ``bench shadows --quick
#: --sectors N`` measures the wrong-side pixels at 10 degrees of sun on Jacksboro through
#: the compiled LUTs: worst 0.93 % with 32 sectors, 0.50 % with 48, 0.41 % with 64 (mean
#: 0.26 %), against a target of 0.5 % at every azimuth; 64 leaves the margin.
SECTORS = 64
#: Horizons below this many degrees are coded as this value: the direct light is faded out
#: before the sun sinks that low (``station.physics.lighting.DIRECT_FADE``).
FLOOR_DEG = DIRECT_FLOOR_DEG
SKYVIEW_BANK = "skyview"
#: Rows next to a cell whose terrain is marched exactly on the cell's own line.
NEAR_ROWS = 14
#: Blocks per octave of distance in the far field's pyramid (see ``horizon_kernels.far``): the
#: highest point of a block at most a seventh of its distance stands for the whole block.
FAR_OFFSETS = 8
#: How a perspective pixel takes the plan-grid horizon at the point of the DEM it sees.
#: Bilinear: on Jacksboro (default camera, 10 degree sun, 12 azimuths, 64 sectors, through
#: the sector bracket) the wrong-side share is 0.74 % mean against 1.93 % for the nearest
#: cell (on the DEM itself, before ``REFINE_MAX``).
PERSPECTIVE_SAMPLING = "bilinear"
#: Sectors of a perspective scene swept at once (their float angles are kept to be sampled).
PERSPECTIVE_BATCH = 8
#: A perspective scene's DEM is refined this many times at most (bilinearly: the surface the
#: reference marches on) before the sweep, and to at most ``REFINE_CELLS`` cells: a
#: foreground cell spans many pixels, and the horizon between cells is not linear. On
#: Jacksboro at a 10 degree sun the wrong-side share of the float horizons sampled at the
#: pixels falls from 0.8 % (the DEM itself) to 0.25 % (2x), 0.18 % (3x), 0.13 % (4x).
REFINE_MAX = 3
REFINE_CELLS = 1 << 21
#: Groups of sectors swept at once (threads; at most the CPUs).
THREADS = 2
#: Lines per chunk of the far field (the pyramid of a chunk stays in the cache).
FAR_CHUNK = 128


def sector_bank(k: int) -> str:
    """The bank name of sector ``k``."""
    return f"horizon_{k:02d}"


def sector_of(azimuth: float, sectors: int) -> int:
    """The sector whose centre is nearest ``azimuth`` (degrees clockwise from north)."""
    width = 360.0 / sectors
    return int(math.floor((azimuth % 360.0) / width + 0.5)) % sectors


def sector_banks(banks: dict[str, Any]) -> int:
    """How many horizon sectors a scene's banks hold (0: none)."""
    n = 0
    while sector_bank(n) in banks:
        n += 1
    return n


def has_horizon(banks: dict[str, Any]) -> bool:
    """Whether a scene carries horizon banks and its sky-view bank."""
    return sector_banks(banks) > 0 and SKYVIEW_BANK in banks


@dataclass(frozen=True)
class HorizonCoding(BankCoding):
    """The horizon angle of one sector on 8 bits, uniform in degrees over ``[lo, hi]``.

    ``sector`` of ``sectors`` (centred on azimuth ``sector * 360 / sectors``); ``top`` the
    highest horizon of the sector's cells before quantisation (a sun whose lower limb is
    above it casts no shadow in this sector: no bank needed).
    """

    sector: int
    sectors: int
    lo: float
    hi: float
    top: float
    kind: ClassVar[str] = "horizon"

    @property
    def azimuth(self) -> float:
        return self.sector * 360.0 / self.sectors

    def encode(self, degrees: np.ndarray) -> np.ndarray:
        return uniform_codes(np.maximum(degrees, self.lo), self.lo, self.hi, 256)

    def values(self) -> np.ndarray:
        """(256,) the horizon angle of each code in degrees (cell centre)."""
        return uniform_centres(self.lo, self.hi, 256)

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.kind,
            "sector": self.sector,
            "sectors": self.sectors,
            "azimuth": self.azimuth,
            "scale": "degrees",
            "lo": self.lo,
            "hi": self.hi,
            "top": self.top,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> HorizonCoding:
        sector, sectors = int(data["sector"]), int(data["sectors"])
        if not (sectors > 0 and 0 <= sector < sectors):
            raise ValueError(f"sector {sector} of {sectors}")
        lo, hi, top = float(data["lo"]), float(data["hi"]), float(data["top"])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and math.isfinite(top)):
            raise ValueError(f"horizon range [{lo}, {hi}], top {top}")
        return cls(sector, sectors, lo, hi, top)


@dataclass(frozen=True)
class SkyViewCoding(BankCoding):
    """The sky-view factor on 8 bits, uniform over ``[lo, hi]`` within 0..1."""

    lo: float
    hi: float
    sectors: int
    kind: ClassVar[str] = "skyview"

    def encode(self, v: np.ndarray) -> np.ndarray:
        return uniform_codes(v, self.lo, self.hi, 256)

    def values(self) -> np.ndarray:
        """(256,) the sky-view factor of each code (cell centre)."""
        out: np.ndarray = np.clip(uniform_centres(self.lo, self.hi, 256), 0.0, 1.0)
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.kind,
            "scale": "linear",
            "lo": self.lo,
            "hi": self.hi,
            "sectors": self.sectors,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SkyViewCoding:
        lo, hi = float(data["lo"]), float(data["hi"])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"sky-view range [{lo}, {hi}]")
        return cls(lo, hi, int(data["sectors"]))


# ------------------------------------------------------------------ the sweep


def _orient(azimuth: float, cell_x: float, cell_y: float) -> tuple[bool, bool, bool, float]:
    """How to turn the grid so the direction points up the rows: (transpose, flip rows,
    flip columns, columns per row step in [0, 1])."""
    a = math.radians(azimuth)
    dr, dc = -math.cos(a) / cell_y, math.sin(a) / cell_x  # cells per metre
    transpose = abs(dc) > abs(dr)
    if transpose:
        dr, dc = dc, dr
    flip_r, flip_c = dr > 0, dc < 0
    s = abs(dc) / abs(dr) if dr != 0 else 0.0
    return transpose, flip_r, flip_c, min(s, 1.0)


def _turn(a: np.ndarray, transpose: bool, flip_r: bool, flip_c: bool) -> np.ndarray:
    """The view of a plan-view grid turned as :func:`_orient` says."""
    g = a.T if transpose else a
    if flip_r:
        g = g[::-1]
    return g[:, ::-1] if flip_c else g


def _unturn(a: np.ndarray, transpose: bool, flip_r: bool, flip_c: bool) -> np.ndarray:
    """The plan-view view of a turned grid (the inverse of :func:`_turn`)."""
    g = a[:, ::-1] if flip_c else a
    if flip_r:
        g = g[::-1]
    return g.T if transpose else g


def _crossings(
    s: float, step: float, start: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The near field's crossings of a cell's own line with the rows and the columns within
    ``NEAR_ROWS`` rows, from ``start`` rows out: rows up ``a``, columns right ``b``, the
    bilinear fractions (row ``i - a + fr``, column ``j + b + fc``), ``1 / d`` and the
    curvature drop ``d / 2R``."""
    ts = [float(k) for k in range(start, NEAR_ROWS + 1)]  # row crossings, in rows
    if s > 0:  # column crossings
        ts += [
            m / s
            for m in range(1, int(NEAR_ROWS * s) + 1)
            if start - 1e-9 <= m / s < NEAR_ROWS - 1e-9
        ]
    cr: list[tuple[int, int, float, float, float, float]] = []
    for t in ts:
        a = int(math.ceil(t - 1e-9))
        b = int(math.floor(s * t + 1e-9))
        fr, fc = max(a - t, 0.0), max(s * t - b, 0.0)
        fr, fc = (fr if fr > 1e-9 else 0.0), (fc if fc > 1e-9 else 0.0)
        d = t * step
        cr.append((a, b, fr, fc, 1.0 / d, d / (2.0 * R_EFF)))

    def col(k: int, dtype: type[np.generic]) -> np.ndarray:
        return np.array([c[k] for c in cr], dtype=dtype)

    f32 = np.float32
    return col(0, np.int64), col(1, np.int64), col(2, f32), col(3, f32), col(4, f32), col(5, f32)


@dataclass
class _Sector:
    """One sector's result: its angles (plan view; None unless kept), the lowest and
    highest angle of the terrain cells, and its bank (None unless coded)."""

    angles: F32 | None
    low: float
    high: float
    codes: NDArray[np.uint8] | None


class _Scratch:
    """Arrays one thread reuses from sector to sector: a fresh large array costs the
    system a page fault per 4 KB on first touch, about as long as the sweep itself."""

    def __init__(self) -> None:
        self._flat: dict[str, np.ndarray] = {}

    def take(self, name: str, shape: tuple[int, ...], dtype: type[np.generic]) -> np.ndarray:
        """A C-contiguous (uninitialised) array of ``shape`` under ``name``."""
        size = math.prod(shape)
        flat = self._flat.get(name)
        if flat is None or flat.dtype != dtype or flat.size < size:
            flat = self._flat[name] = np.empty(size, dtype)
        return flat[:size].reshape(shape)


def _sweep(
    g: F32,
    s: float,
    row_m: float,
    col_m: float,
    mask: NDArray[np.bool_],
    sky: tuple[Floats, F32, F32, F32, float] | None,
    scratch: _Scratch,
    start: int = 1,
) -> tuple[F32, float, float]:
    """Horizon angles (degrees) of a grid whose obstacles lie up the rows, ``s`` columns to
    the right per row (0 <= s <= 1); -90 where nothing is in the way (in ``scratch``: valid
    until its next sweep). Also the lowest and highest angle of the cells in ``mask``; with
    ``sky`` (its running integral, the cells' ``n_x / n_z``, ``n_y / n_z``, ``n_z`` and the
    azimuth in radians) the sky-view term of this azimuth is added to the integral.

    The near field (``NEAR_ROWS`` rows) is marched exactly on each cell's own line, at its
    crossings of the rows and columns (bilinear heights). The far field comes from lines one
    column apart (line ``l`` passes row ``i`` at column ``l - i s``, heights linear along
    the row), whose far horizon points (the pyramid, ``horizon_kernels.far``) each cell
    sees from its own height, weighted between the two lines beside it by its distance to
    them. ``start``: the rows next to a cell left out (the cell's own facet; more on a
    refined grid).
    """
    from station.scene import horizon_kernels as hk

    n, w = g.shape
    step = math.hypot(row_m, s * col_m)  # metres along the line per row
    wc = w + int(math.ceil((n - 1) * s)) + 1
    curv = 1.0 / (2.0 * R_EFF)
    hz = scratch.take("hz", ((n + 1) // 2, wc), np.float32)
    hr = scratch.take("hr", ((n + 1) // 2, wc), np.float32)
    hk.far(g, s, step, curv, FAR_OFFSETS, FAR_CHUNK, hz, hr)
    deg = scratch.take("deg", (n, w), np.float32)
    if sky is None:
        none = np.zeros((0, 0), np.float32)
        acc, px, py, nz, az = np.zeros((0, 0)), none, none, none, 0.0
    else:
        acc, px, py, nz, az = sky
    low, high = hk.sweep_rows(
        g, hz, hr, s, step, R_EFF, curv, *_crossings(s, step, start),
        px, py, nz, math.sin(az), math.cos(az), acc, mask, deg,
    )  # fmt: skip
    return deg, float(low), float(high)


def _sectors(
    z: Floats,
    cell_x: float,
    cell_y: float,
    azimuths: list[float] | np.ndarray,
    mask: NDArray[np.bool_],
    *,
    keep: bool,
    code: bool,
    normals: Floats | None,
    start: int = 1,
) -> tuple[list[_Sector], Floats | None]:
    """Every sector's :class:`_Sector` and, given ``normals``, the sky-view integral's sum
    over them. The sectors that turn the grid the same way run together (one turned copy
    of the grid, the normals and the integral), those groups side by side in threads, each
    thread with its own :class:`_Scratch`."""
    from station.scene import horizon_kernels as hk

    z32 = z.astype(np.float32)
    groups: dict[tuple[bool, bool, bool], list[tuple[int, float]]] = {}
    for k, a in enumerate(azimuths):
        transpose, flip_r, flip_c, s = _orient(float(a), cell_x, cell_y)
        groups.setdefault((transpose, flip_r, flip_c), []).append((k, s))
    results: list[_Sector | None] = [None] * len(azimuths)
    total = None
    grads: tuple[F32, F32, F32] | None = None
    if normals is not None:
        total = np.zeros(z.shape)
        nzc = np.maximum(normals[..., 2], 1e-6)
        grads = (
            (normals[..., 0] / nzc).astype(np.float32),
            (normals[..., 1] / nzc).astype(np.float32),
            nzc.astype(np.float32),
        )
    lock = threading.Lock()
    order = sorted(groups, key=lambda how: -len(groups[how]))
    workers = max(1, min(THREADS, os.cpu_count() or 1, len(order)))
    spare: queue.SimpleQueue[_Scratch] = queue.SimpleQueue()
    for _ in range(workers):
        spare.put(_Scratch())

    def turned(
        a: np.ndarray, how: tuple[bool, bool, bool], name: str, scratch: _Scratch
    ) -> np.ndarray:
        view = _turn(a, *how)
        out = scratch.take(name, view.shape, a.dtype.type)
        hk.copy_view(out, view)
        return out

    def group(how: tuple[bool, bool, bool]) -> None:
        scratch = spare.get()
        try:
            sweep_group(how, scratch)
        finally:
            spare.put(scratch)

    def sweep_group(how: tuple[bool, bool, bool], scratch: _Scratch) -> None:
        transpose = how[0]
        g = turned(z32, how, "g", scratch)
        row_m, col_m = (cell_x, cell_y) if transpose else (cell_y, cell_x)
        m = turned(mask, how, "mask", scratch)
        sky = None
        if grads is not None:
            px, py, nz = (turned(a, how, f"n{i}", scratch) for i, a in enumerate(grads))
            acc = scratch.take("sky", g.shape, np.float64)
            acc[...] = 0.0
        for k, s in groups[how]:
            if grads is not None:
                sky = (acc, px, py, nz, math.radians(float(azimuths[k])))
            deg, low, high = _sweep(g, s, row_m, col_m, m, sky, scratch, start)
            angles = codes = None
            if keep:
                angles = np.empty(z.shape, np.float32)
                hk.copy_view(angles, _unturn(deg, *how))
            if code:
                lo, hi = _coded_range(low, high)
                codes = np.empty(z.shape, np.uint8)  # coded straight into the plan view
                hk.encode(deg, lo, 256 / (hi - lo), 256, _turn(codes, *how))
            results[k] = _Sector(angles, low, high, codes)
        if total is not None:
            with lock:
                hk.add_view(total, _unturn(acc, *how))

    # the compiled loops let go of the interpreter: the groups run side by side
    if workers == 1:
        for how in order:
            group(how)
    else:
        with ThreadPoolExecutor(workers, thread_name_prefix="horizon") as pool:
            list(pool.map(group, order))
    done = [r for r in results if r is not None]
    assert len(done) == len(results)
    return done, total


def _coded_range(low: float, high: float) -> tuple[float, float]:
    """The range a sector's codes span: its terrain's angles, floored at ``FLOOR_DEG``."""
    floor = np.float32(FLOOR_DEG)
    lo = float(max(np.float32(low), floor))
    hi = float(max(np.float32(high), floor))
    return padded_bounds(lo, hi)


def _grid(elevation: np.ndarray) -> Floats:
    z = np.asarray(elevation, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2 or not np.isfinite(z).all():
        raise SceneError("horizon angles need a finite 2-D elevation grid of at least 2x2")
    return z


def horizon_angles(
    elevation: np.ndarray, cell_x: float, cell_y: float, azimuths: list[float] | np.ndarray
) -> NDArray[np.float32]:
    """Horizon elevation angle (degrees) of every cell in each azimuth, (K, H, W) float32.

    ``elevation`` (H, W) metres, row 0 north; ``cell_x``/``cell_y`` the east-west and
    north-south spacing (m). A cell with no terrain behind it in a direction (at the edge
    of the grid facing out) gets -90.

    Examples
    --------
    >>> z = np.zeros((5, 5)); z[0, :] = 100.0  # a wall along the north edge
    >>> h = horizon_angles(z, 100.0, 100.0, [0.0, 180.0])
    >>> round(float(h[0, 1, 2]), 1), float(h[1, 1, 2]) < 0
    (45.0, True)
    """
    z = _grid(elevation)
    everywhere = np.ones(z.shape, bool)
    done, _ = _sectors(z, cell_x, cell_y, azimuths, everywhere, keep=True, code=False, normals=None)
    out = np.empty((len(done), *z.shape), dtype=np.float32)
    for k, sector in enumerate(done):
        assert sector.angles is not None
        out[k] = sector.angles
    return out


# ------------------------------------------------------------------ banks


@dataclass(frozen=True)
class HorizonBanks:
    """The horizon and sky-view banks of a scene, their codings and the float sky view."""

    banks: dict[str, np.ndarray]
    codings: dict[str, BankCoding]
    sky_view: Floats  #: (H, W) unquantised sky-view factor
    sectors: int


def horizon_banks(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    normals: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    sectors: int = SECTORS,
) -> HorizonBanks:
    """Horizon banks of ``sectors`` sectors and the sky-view bank of a plan-view grid.

    Each sector is coded as it is swept and the sky-view factor summed over the sectors on
    the way (:func:`station.physics.shadows.sky_view_from_horizons` of the sectors' angles,
    in the slopes' terms: no float angles of every sector are kept).

    Examples
    --------
    >>> from station.scene.orientation import horn_normals
    >>> z = np.random.default_rng(1).normal(size=(16, 16)).cumsum(0) * 5
    >>> hb = horizon_banks(z, 30.0, 30.0, horn_normals(z, 30.0, 30.0), sectors=8)
    >>> sorted(hb.banks)[:2], hb.banks["skyview"].dtype
    (['horizon_00', 'horizon_01'], dtype('uint8'))
    """
    if not 4 <= sectors <= 256:
        raise SceneError(f"horizon sectors must be 4..256, not {sectors}")
    z = _grid(elevation)
    terrain = np.ones(z.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
    if not terrain.any():
        terrain = np.ones(z.shape, bool)
    az = np.arange(sectors) * (360.0 / sectors)
    n = np.asarray(normals, dtype=np.float64)
    done, total = _sectors(z, cell_x, cell_y, az, terrain, keep=False, code=True, normals=n)
    assert total is not None
    banks: dict[str, np.ndarray] = {}
    codings: dict[str, BankCoding] = {}
    for k, sector in enumerate(done):
        assert sector.codes is not None
        lo, hi = _coded_range(sector.low, sector.high)
        codings[sector_bank(k)] = HorizonCoding(k, sectors, lo, hi, sector.high)
        banks[sector_bank(k)] = sector.codes
    total *= 2.0 / sectors  # (1/pi) * sum * (2 pi / K)
    svf = np.clip(total, 0.0, 1.0, out=total)
    lo, hi = padded_range(svf[terrain])
    sv = SkyViewCoding(lo, hi, sectors)
    banks[SKYVIEW_BANK] = sv.encode(svf)
    codings[SKYVIEW_BANK] = sv
    return HorizonBanks(banks, codings, svf, sectors)


def add_horizon(
    bundle: Any, elevation: np.ndarray | None = None, *, sectors: int = SECTORS
) -> None:
    """Give a scene bundle its horizon banks (in place; nothing if it has them).

    The elevation (the DEM grid, vertical exaggeration included) comes from ``elevation``,
    the bundle's own (``attributes.elevation`` of a plan view, ``dem_elevation`` of a
    perspective one), or, for a sample scene, the sample DEM read again. A plan view's
    banks are per DEM cell; a perspective view's are sampled at the point of the DEM each
    pixel sees (:func:`perspective_horizon_banks`). SceneError for a scene whose DEM is not
    at hand or does not match it.
    """
    if has_horizon(bundle.banks):
        return
    geometry = bundle.meta.get("geometry") or {}
    view = geometry.get("view", "plan")
    if view not in ("plan", "perspective"):
        raise SceneError(f"shadows and sky light: unknown view {view!r}")
    z = _scene_dem(bundle, elevation)
    cx, cy = _cell(bundle)
    if view == "plan":
        if z.shape != bundle.shape:
            raise SceneError(f"elevation {z.shape} does not match the scene {bundle.shape}")
        hb = horizon_banks(
            z, cx, cy, bundle.attributes.normals, bundle.attributes.mask, sectors=sectors
        )
        if getattr(bundle.attributes, "elevation", None) is None:
            bundle.attributes.elevation = z
        extra: dict[str, Any] = {}
    else:
        rows, cols, _ = _positions(bundle, z)
        hb = perspective_horizon_banks(z, cx, cy, rows, cols, bundle.attributes.mask, sectors)
        bundle.dem_elevation = z
        extra = {"dem_shape": [int(z.shape[0]), int(z.shape[1])]}
        extra |= {"sampling": PERSPECTIVE_SAMPLING, "refine": refine_factor(z.shape)}
    for name, bank in hb.banks.items():
        bank.setflags(write=False)
        bundle.banks[name] = bank
        bundle.codings[name] = hb.codings[name]
    bundle.meta["horizon"] = {"sectors": hb.sectors, "earth_radius_m": R_EFF, **extra}


def _cell(bundle: Any) -> tuple[float, float]:
    cell = (bundle.meta.get("geometry") or {}).get("cell") or [1.0, 1.0]
    return float(cell[0]), float(cell[1])


def _scene_dem(bundle: Any, elevation: np.ndarray | None) -> Floats:
    """The DEM grid of a scene: given, kept in the bundle, or a sample's read again."""
    geometry = bundle.meta.get("geometry") or {}
    plan = geometry.get("view", "plan") == "plan"
    z = elevation
    if z is None:
        own = "elevation" if plan else "dem_elevation"
        z = getattr(bundle.attributes if plan else bundle, own, None)
    if z is None:
        source = str((bundle.meta.get("provenance") or {}).get("source") or "")
        if not source.startswith("sample:"):
            raise SceneError(
                "the scene has no horizon banks: build it with station scene build --horizon"
            )
        from station.scene.dem import load_dem

        dem = load_dem(source)
        z = dem.elevation * float(geometry.get("z_factor", 1.0))
    return _grid(z)


_POSITIONS: dict[int, tuple[Floats, Floats, Floats, NDArray[np.bool_]]] = {}


def _positions(bundle: Any, z: Floats) -> tuple[Floats, Floats, NDArray[np.bool_]]:
    """(rows, cols, seen) of a perspective scene's pixels on the DEM ``z``
    (:func:`station.scene.views.dem_positions` of the recorded camera; kept per scene).
    SceneError when the DEM does not give the scene's picture."""
    from station.scene.views import Camera, dem_positions

    hit = _POSITIONS.get(id(bundle))
    if hit is not None and hit[0] is z:
        return hit[1], hit[2], hit[3]
    geometry = bundle.meta.get("geometry") or {}
    try:
        camera = Camera.from_json(geometry["camera"])
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f"the perspective scene records no usable camera ({exc})") from None
    if (camera.height, camera.width) != tuple(bundle.shape):
        raise SceneError(f"the camera's picture does not match the scene {bundle.shape}")
    cx, cy = _cell(bundle)
    rows, cols, seen = dem_positions(z, cx, cy, camera)
    if np.any(np.asarray(bundle.attributes.mask, dtype=bool) & ~seen):
        raise SceneError("the DEM does not give the scene's picture (terrain pixels see none)")
    if len(_POSITIONS) > 4:
        _POSITIONS.pop(next(iter(_POSITIONS)))
    _POSITIONS[id(bundle)] = (z, rows, cols, seen)
    return rows, cols, seen


def ground_points(bundle: Any) -> tuple[Floats, Floats, Floats, NDArray[np.intp]]:
    """(DEM, rows, cols, pixels) of a perspective scene: the flat indices of its terrain
    pixels and the fractional DEM position each sees."""
    z = _scene_dem(bundle, None)
    rows, cols, _ = _positions(bundle, z)
    pix = np.flatnonzero(np.asarray(bundle.attributes.mask, dtype=bool))
    return z, rows.ravel()[pix], cols.ravel()[pix], pix


def _sample_grid(grid: np.ndarray, rows: Floats, cols: Floats, how: str) -> Floats:
    """Samples of a (H, W) grid at fractional (rows, cols) inside it: ``nearest`` cell or
    ``bilinear`` between the four around."""
    h, w = grid.shape
    if how == "nearest":
        ri = np.clip(np.rint(rows), 0, h - 1).astype(np.intp)
        ci = np.clip(np.rint(cols), 0, w - 1).astype(np.intp)
        out: Floats = grid[ri, ci].astype(np.float64)
        return out
    r0 = np.clip(np.floor(rows), 0, h - 2).astype(np.intp)
    c0 = np.clip(np.floor(cols), 0, w - 2).astype(np.intp)
    fr, fc = rows - r0, cols - c0
    g = grid.astype(np.float64, copy=False)
    top = g[r0, c0] * (1.0 - fc) + g[r0, c0 + 1] * fc
    bottom = g[r0 + 1, c0] * (1.0 - fc) + g[r0 + 1, c0 + 1] * fc
    values: Floats = top * (1.0 - fr) + bottom * fr
    return values


def refine_factor(shape: tuple[int, ...]) -> int:
    """How many times a perspective scene's DEM of ``shape`` is refined for its horizons:
    ``REFINE_MAX``, or less to stay within ``REFINE_CELLS`` (1 for a large DEM)."""
    cells = max(1, int(shape[0]) * int(shape[1]))
    return max(1, min(REFINE_MAX, math.isqrt(REFINE_CELLS // cells)))


def _refined(z: Floats, k: int) -> Floats:
    """The DEM on a grid ``k`` times finer: its bilinear surface (what the reference
    marches on) sampled at the finer nodes; ``z`` itself for ``k`` = 1."""
    if k == 1:
        return z
    h, w = z.shape
    rows = np.repeat(np.arange((h - 1) * k + 1) / k, (w - 1) * k + 1)
    cols = np.tile(np.arange((w - 1) * k + 1) / k, (h - 1) * k + 1)
    return _sample_grid(z, rows, cols, "bilinear").reshape((h - 1) * k + 1, (w - 1) * k + 1)


def perspective_horizon_banks(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    rows: np.ndarray,
    cols: np.ndarray,
    mask: np.ndarray,
    sectors: int = SECTORS,
    *,
    sampling: str = PERSPECTIVE_SAMPLING,
    refine: int | None = None,
) -> HorizonBanks:
    """Horizon and sky-view banks of a perspective picture: per terrain pixel (``mask``),
    the plan-grid horizon of every sector and the sky view at the fractional DEM position
    (``rows``, ``cols``, each (H, W)) it sees, sampled ``nearest`` or ``bilinear``; coded
    over the range the terrain pixels reach (sky pixels get code 0). The grid is the DEM
    refined ``refine`` times (default :func:`refine_factor`), its march starting that many
    rows out (one cell of the DEM, as the reference's)."""
    from station.scene.orientation import horn_normals

    if not 4 <= sectors <= 256:
        raise SceneError(f"horizon sectors must be 4..256, not {sectors}")
    if sampling not in ("nearest", "bilinear"):
        raise SceneError(f"unknown horizon sampling {sampling!r}")
    k = refine_factor(np.shape(elevation)) if refine is None else int(refine)
    if not 1 <= k <= NEAR_ROWS // 2:
        raise SceneError(f"horizon refinement must be 1..{NEAR_ROWS // 2}, not {k}")
    z = _refined(_grid(elevation), k)
    cell_x, cell_y = cell_x / k, cell_y / k
    shape = np.shape(mask)
    m = np.asarray(mask, dtype=bool).ravel()
    if not m.any():
        m = np.ones(m.shape, bool)
    r = np.asarray(rows, dtype=np.float64).ravel()[m] * k
    c = np.asarray(cols, dtype=np.float64).ravel()[m] * k
    everywhere = np.ones(z.shape, bool)
    normals = horn_normals(z, cell_x, cell_y)
    az = np.arange(sectors) * (360.0 / sectors)
    floor = float(np.float32(FLOOR_DEG))
    banks: dict[str, np.ndarray] = {}
    codings: dict[str, BankCoding] = {}
    total = np.zeros(z.shape)
    for k0 in range(0, sectors, PERSPECTIVE_BATCH):
        batch = az[k0 : k0 + PERSPECTIVE_BATCH]
        done, part = _sectors(
            z, cell_x, cell_y, batch, everywhere, keep=True, code=False, normals=normals, start=k
        )
        assert part is not None
        total += part
        for j, sector in enumerate(done, start=k0):
            assert sector.angles is not None
            # a horizon below the floor never hides the sun: no -90 of an edge leaks in
            seen = _sample_grid(np.maximum(sector.angles, floor), r, c, sampling)
            low, high = float(seen.min()), float(seen.max())
            lo, hi = _coded_range(low, high)
            coding = HorizonCoding(j, sectors, lo, hi, high)
            bank = np.zeros(m.size, np.uint8)
            bank[m] = coding.encode(seen)
            banks[sector_bank(j)] = bank.reshape(shape)
            codings[sector_bank(j)] = coding
    svf_grid = np.clip(total * (2.0 / sectors), 0.0, 1.0)  # (1/pi) * sum * (2 pi / K)
    svf = np.ones(m.size)
    svf[m] = np.clip(_sample_grid(svf_grid, r, c, sampling), 0.0, 1.0)
    lo, hi = padded_range(svf[m])
    sv = SkyViewCoding(lo, hi, sectors)
    banks[SKYVIEW_BANK] = sv.encode(svf).reshape(shape)
    codings[SKYVIEW_BANK] = sv
    return HorizonBanks(banks, codings, svf.reshape(shape), sectors)


# ------------------------------------------------------------------ the exact reference

_SVF_CACHE: dict[int, tuple[Any, Floats]] = {}


def reference_light(bundle: Any, aspect: Any) -> tuple[Floats | None, Floats | None]:
    """(sun_visible, sky_view) of the float64 reference for an aspect of a scene, or None
    for each the aspect does not ask for (``station.physics.reference.render_radiance``).

    Both come from the scene's elevation, independently of the banks: the sun by marching
    along its exact direction (:func:`station.physics.shadows.sun_visibility`), the sky by
    dense integration (:func:`station.physics.shadows.sky_view_reference`, once per scene).
    A perspective scene marches from the point of the DEM each terrain pixel sees (the
    ``*_points`` variants; sky pixels get 1).
    """
    shadows = bool(getattr(aspect, "shadows", False)) and aspect.shading
    skylight = bool(getattr(aspect, "skylight", False)) and aspect.shading
    if not (shadows or skylight):
        return None, None
    geometry = bundle.meta.get("geometry") or {}
    if geometry.get("view", "plan") == "perspective":
        return _perspective_reference(bundle, aspect, shadows, skylight)
    from station.physics.shadows import sky_view_reference, sun_visibility

    z = getattr(bundle.attributes, "elevation", None)
    if z is None:
        raise SceneError("the scene has no elevation: build it with station scene build --horizon")
    cx, cy = _cell(bundle)
    vis = None
    if shadows:
        az, el = aspect.sun()
        vis = sun_visibility(z, cx, cy, az, el)
    svf = None
    if skylight:
        hit = _SVF_CACHE.get(id(bundle))
        if hit is not None and hit[0] is z:
            svf = hit[1]
        else:
            svf = sky_view_reference(z, cx, cy, bundle.attributes.normals)
            _remember_svf(bundle, z, svf)
    return vis, svf


def _remember_svf(bundle: Any, key: Any, svf: Floats) -> None:
    if len(_SVF_CACHE) > 4:
        _SVF_CACHE.pop(next(iter(_SVF_CACHE)))
    _SVF_CACHE[id(bundle)] = (key, svf)


def _perspective_reference(
    bundle: Any, aspect: Any, shadows: bool, skylight: bool
) -> tuple[Floats | None, Floats | None]:
    """:func:`reference_light` of a perspective scene, from its pixels' points of the DEM."""
    from station.physics.shadows import sky_view_reference_points, sun_visibility_points

    z, rows, cols, pix = ground_points(bundle)
    cx, cy = _cell(bundle)
    vis = None
    if shadows:
        az, el = aspect.sun()
        vis = np.ones(bundle.shape)
        vis.ravel()[pix] = sun_visibility_points(z, cx, cy, az, el, rows, cols)
    svf = None
    if skylight:
        hit = _SVF_CACHE.get(id(bundle))
        if hit is not None and hit[0] is z:
            svf = hit[1]
        else:
            normals = np.asarray(bundle.attributes.normals).reshape(-1, 3)[pix]
            svf = np.ones(bundle.shape)
            svf.ravel()[pix] = sky_view_reference_points(z, cx, cy, rows, cols, normals)
            _remember_svf(bundle, z, svf)
    return vis, svf
