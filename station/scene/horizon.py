"""Horizon banks: the horizon angle of every cell per azimuth sector, and its sky-view factor.

Preprocessing for cast shadows and sky light (``station.physics.shadows`` has the physics).
The device tests the sun against the horizon of the sun's *sector* through a LUT, so the
scene carries one 8-bit bank per sector (``horizon_00`` .. ``horizon_NN``, sector ``k``
centred on azimuth ``k * 360 / N``) and one ``skyview`` bank; only the bank of the sun's
sector is ever on the device.

**The sweep.** The horizon of a cell in one direction is the steepest line from it to any
terrain point behind it along that direction; every cell of a direction is done at once, in
whole-array steps (no loop over lines or cells). The grid is turned so that the direction
points up the rows, ``s`` columns sideways per row (``0 <= s <= 1``). The near field,
``NEAR_ROWS`` rows, is marched exactly on each cell's own line: its crossings of the rows
and columns are shifted copies of the grid (bilinear, one array operation per crossing).
The far field comes from the digital lines one column apart (heights linear along each
row), pooled along each line into a pyramid of blocks of ``2^L`` rows that keeps each
block's highest point (a real terrain point: the pooling never raises a horizon, and a
block is at most a seventh of its distance); from the top level down, each block keeps the
steepest of its parent's point and the ``FAR_OFFSETS + 1`` blocks an octave of distance up
the line, seen from the block's middle height. A cell takes the far horizon of the two
lines beside it, weighted by its distance to them, corrected for its own height against
theirs (exact on a plane). Against the marched reference the angles are closer than the
exact hull walk along the lines that this replaced (RMS 0.05-0.09 deg against 0.08-0.13
deg on Jacksboro), and 9-12 times faster (``bench shadows``). Earth curvature (with
standard refraction, ``R_EFF``) enters the far field as ``z - u^2 / (2 R)`` on the distance
``u`` along the line, and a ``-u / R`` correction of each cell's slope; the near field
takes ``-d / (2 R)`` on its own distance ``d``.

The loops run compiled (:mod:`station.scene.horizon_kernels`, row by row so each row's work
stays in the cache); the sectors that turn the grid the same way share one turned copy of
it, and those groups run side by side in threads. :func:`horizon_banks` codes each sector as
it is swept and adds its term to the sky-view factor on the way (the integral of
:func:`station.physics.shadows.sky_view_from_horizons`, in terms of the slopes: no angle of
every sector is kept, and no trigonometric call is made per cell).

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
    s: float, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The near field's crossings of a cell's own line with the rows and the columns within
    ``NEAR_ROWS`` rows: rows up ``a``, columns right ``b``, the bilinear fractions (row
    ``i - a + fr``, column ``j + b + fc``), ``1 / d`` and the curvature drop ``d / 2R``."""
    ts = [float(k) for k in range(1, NEAR_ROWS + 1)]  # row crossings, in rows
    if s > 0:  # column crossings
        ts += [m / s for m in range(1, int(NEAR_ROWS * s) + 1) if m / s < NEAR_ROWS - 1e-9]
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
    them.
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
        g, hz, hr, s, step, R_EFF, curv, *_crossings(s, step),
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
            deg, low, high = _sweep(g, s, row_m, col_m, m, sky, scratch)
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
    """Give a plan-view scene bundle its horizon banks (in place; nothing if it has them).

    The elevation comes from ``elevation``, the bundle's own ``elevation`` attribute, or, for
    a sample scene, the sample DEM read again. SceneError for a perspective view (its
    pixels are not DEM cells) or a scene whose DEM is not at hand.
    """
    if has_horizon(bundle.banks):
        return
    geometry = bundle.meta.get("geometry") or {}
    if geometry.get("view", "plan") != "plan":
        raise SceneError(
            "shadows and sky light need a plan-view scene (the horizon banks are per DEM "
            "cell); build it with --view plan"
        )
    z = elevation if elevation is not None else getattr(bundle.attributes, "elevation", None)
    if z is None:
        source = str((bundle.meta.get("provenance") or {}).get("source") or "")
        if not source.startswith("sample:"):
            raise SceneError(
                "the scene has no horizon banks: build it with station scene build --horizon"
            )
        from station.scene.dem import load_dem

        dem = load_dem(source)
        z = dem.elevation * float(geometry.get("z_factor", 1.0))
    cell = geometry.get("cell") or [1.0, 1.0]
    z = np.asarray(z, dtype=np.float64)
    if z.shape != bundle.shape:
        raise SceneError(f"elevation {z.shape} does not match the scene {bundle.shape}")
    hb = horizon_banks(
        z,
        float(cell[0]),
        float(cell[1]),
        bundle.attributes.normals,
        bundle.attributes.mask,
        sectors=sectors,
    )
    if getattr(bundle.attributes, "elevation", None) is None:
        bundle.attributes.elevation = z
    for name, bank in hb.banks.items():
        bank.setflags(write=False)
        bundle.banks[name] = bank
        bundle.codings[name] = hb.codings[name]
    bundle.meta["horizon"] = {"sectors": hb.sectors, "earth_radius_m": R_EFF}


# ------------------------------------------------------------------ the exact reference

_SVF_CACHE: dict[int, tuple[Any, Floats]] = {}


def reference_light(bundle: Any, aspect: Any) -> tuple[Floats | None, Floats | None]:
    """(sun_visible, sky_view) of the float64 reference for an aspect of a scene, or None
    for each the aspect does not ask for (``station.physics.reference.render_radiance``).

    Both come from the scene's elevation, independently of the banks: the sun by marching
    along its exact direction (:func:`station.physics.shadows.sun_visibility`), the sky by
    dense integration (:func:`station.physics.shadows.sky_view_reference`, once per scene).
    """
    from station.physics.shadows import sky_view_reference, sun_visibility

    shadows = bool(getattr(aspect, "shadows", False)) and aspect.shading
    skylight = bool(getattr(aspect, "skylight", False)) and aspect.shading
    if not (shadows or skylight):
        return None, None
    z = getattr(bundle.attributes, "elevation", None)
    if z is None:
        raise SceneError("the scene has no elevation: build it with station scene build --horizon")
    cell = (bundle.meta.get("geometry") or {}).get("cell") or [1.0, 1.0]
    cx, cy = float(cell[0]), float(cell[1])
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
            if len(_SVF_CACHE) > 4:
                _SVF_CACHE.pop(next(iter(_SVF_CACHE)))
            _SVF_CACHE[id(bundle)] = (z, svf)
    return vis, svf
