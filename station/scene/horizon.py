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
takes ``-d / (2 R)`` on its own distance ``d``. The sectors run two at a time in threads.

The sky-view factor integrates the sectors' horizons over the circle
(:func:`station.physics.shadows.sky_view_from_horizons`).

Quantisation (recorded in the bundle, :class:`HorizonCoding`, :class:`SkyViewCoding`):
horizon angles uniform in degrees over the range the sector's cells reach (clipped below
at ``FLOOR_DEG``: a horizon below it never hides a sun that gives direct light), the
sky-view factor uniform over its range.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from station.errors import SceneError
from station.physics.shadows import DIRECT_FLOOR_DEG, R_EFF, sky_view_from_horizons
from station.scene.codings import BankCoding
from station.scene.quantise import padded_range, uniform_centres, uniform_codes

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

#: Sectors of the horizon banks: 32 sectors of 11.25 degrees. ``bench shadows`` measures
#: the wrong-side pixels at 10 degrees of sun on Jacksboro: about 0.1-0.4 % at a sector's
#: centre (the sweep and the 8-bit code) and about 3 % at its edge (the sun 5.6 degrees off
#: the bank's azimuth). Interpolating the two neighbouring banks would bring the edge to
#: about 0.7-0.9 % with 32 sectors and 0.4-0.5 % with 64 (measured offline on the banks).
SECTORS = 32
#: Horizons below this many degrees are coded as this value: the direct light is faded out
#: before the sun sinks that low (``station.physics.lighting.DIRECT_FADE``).
FLOOR_DEG = DIRECT_FLOOR_DEG
SKYVIEW_BANK = "skyview"
#: Rows next to a cell whose terrain is marched exactly on the cell's own line.
NEAR_ROWS = 14
#: Blocks per octave of distance in the far field's pyramid (see ``_far_chunk``): the
#: highest point of a block at most a seventh of its distance stands for the whole block.
FAR_OFFSETS = 8
#: Sectors swept at once (threads; at most the CPUs).
THREADS = 2
#: Cells per block of the sky-view integral.
SKY_BLOCK = 32768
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


def _shifted(g: F32, a: int, fr: float, b: int, fc: float) -> F32:
    """Heights (bilinear) at row ``i - a + fr`` and column ``j + b + fc`` for the cells
    ``i >= a``, ``j < w - b - (fc > 0)`` that have them (``0 <= fr, fc < 1``)."""
    n, w = g.shape
    rows, cols = n - a, w - b - (1 if fc > 0 else 0)
    zz: F32 = g[:rows, b : b + cols]
    if fc > 0:
        zz = zz + (g[:rows, b + 1 : b + 1 + cols] - zz) * np.float32(fc)
    if fr > 0:
        low: F32 = g[1 : rows + 1, b : b + cols]
        if fc > 0:
            low = low + (g[1 : rows + 1, b + 1 : b + 1 + cols] - low) * np.float32(fc)
        zz = zz + (low - zz) * np.float32(fr)
    return zz


def _near(g: F32, s: float, step: float) -> F32:
    """The steepest slope (curvature included) from each cell to its own line's crossings of
    the rows and the columns within ``NEAR_ROWS`` rows (-inf where the line leaves the grid)."""
    n, w = g.shape
    ts = [float(k) for k in range(1, NEAR_ROWS + 1)]  # row crossings, in rows
    if s > 0:  # column crossings
        ts += [m / s for m in range(1, int(NEAR_ROWS * s) + 1) if m / s < NEAR_ROWS - 1e-9]
    best = np.full((n, w), -np.inf, dtype=np.float32)
    for t in ts:
        a = int(math.ceil(t - 1e-9))
        b = int(math.floor(s * t + 1e-9))
        fr, fc = max(a - t, 0.0), max(s * t - b, 0.0)
        fr, fc = (fr if fr > 1e-9 else 0.0), (fc if fc > 1e-9 else 0.0)
        cols = w - b - (1 if fc > 0 else 0)
        if a >= n or cols <= 0:
            continue
        d = t * step
        sl = _shifted(g, a, fr, b, fc) - g[a:, :cols]
        sl *= np.float32(1.0 / d)
        sl -= np.float32(d / (2.0 * R_EFF))
        np.maximum(best[a:, :cols], sl, out=best[a:, :cols])
    return best


def _lines(g: F32, s: float, step: float) -> F32:
    """(n, W) the heights of the lines at each row less the curvature drop from row 0, -inf
    off the grid: line ``l`` passes row ``i`` at column ``l - i s`` (linear along the row)."""
    n, w = g.shape
    wc = w + int(math.ceil((n - 1) * s)) + 1
    lam = np.arange(wc, dtype=np.float64)
    xs = np.arange(w, dtype=np.float64)
    zs = np.empty((n, wc), dtype=np.float32)
    curv = 1.0 / (2.0 * R_EFF)
    for i in range(n):
        u = i * step
        zs[i] = np.interp(lam - i * s, xs, g[i], left=-np.inf, right=-np.inf) - curv * u * u
    return zs


def _far(zs: F32) -> tuple[F32, F32]:
    """The far horizon point (height, row) of every pair of rows of each line: the terrain
    ``2 FAR_OFFSETS - 3`` rows or more up the line (height -inf: none); line by line in
    chunks, so that the pyramid of a chunk stays in the cache."""
    n, wc = zs.shape
    nb = (n + 1) // 2
    hz = np.empty((nb, wc), np.float32)
    hr = np.empty((nb, wc), np.float32)
    for a in range(0, wc, FAR_CHUNK):
        hz[:, a : a + FAR_CHUNK], hr[:, a : a + FAR_CHUNK] = _far_chunk(
            np.ascontiguousarray(zs[:, a : a + FAR_CHUNK])
        )
    return hz, hr


def _far_chunk(zs: F32) -> tuple[F32, F32]:
    """:func:`_far` of a few lines.

    Level ``L`` of the pyramid pools blocks of ``2^L`` rows: the highest point of each
    block (its height and row: a real terrain point, so the horizon is never raised by the
    pooling) and the middle height of the block's cells as its viewer. From the top level
    down, each block takes its parent's far point and keeps the steepest, seen from its
    viewer, of that and of the blocks ``FAR_OFFSETS - 1 .. 2 FAR_OFFSETS - 1`` up the line
    (an octave of distance per level, the block at most a seventh of its distance).
    """
    n, wc = zs.shape
    levels: list[tuple[F32, F32, F32]] = []  # per level: highest point, its row, viewer
    pz: F32 = zs
    pr: F32 = np.broadcast_to(np.arange(n, dtype=np.float32)[:, None], zs.shape)
    lo: F32 = np.where(np.isfinite(zs), zs, np.float32(np.nan))  # the viewers' heights
    hi: F32 = lo
    size = 1
    while True:
        if pz.shape[0] % 2:
            pz = np.concatenate([pz, np.full((1, wc), -np.inf, np.float32)])
            pr = np.concatenate([pr, np.zeros((1, wc), np.float32)])
            lo, hi = np.concatenate([lo, lo[-1:]]), np.concatenate([hi, hi[-1:]])
        take = pz[1::2] > pz[0::2]
        pz = np.where(take, pz[1::2], pz[0::2])
        pr = np.where(take, pr[1::2], pr[0::2])
        lo, hi = np.fmin(lo[0::2], lo[1::2]), np.fmax(hi[0::2], hi[1::2])  # nan: no cell
        size *= 2
        levels.append((pz, pr, np.nan_to_num((lo + hi) * np.float32(0.5))))
        if pz.shape[0] <= FAR_OFFSETS or size >= n:
            break
    bz: F32 | None = None
    br: F32 = np.zeros((0, wc), np.float32)
    for lev in range(len(levels) - 1, -1, -1):
        pz, pr, view = levels[lev]
        nb = pz.shape[0]
        u = ((np.arange(nb, dtype=np.float32) + 0.5) * 2 ** (lev + 1) - 0.5)[:, None]
        if bz is None:
            bz = np.full((nb, wc), -np.inf, np.float32)
            br = np.zeros((nb, wc), np.float32)
            sl = np.full((nb, wc), -np.inf, np.float32)
        else:
            bz, br = np.repeat(bz, 2, axis=0)[:nb], np.repeat(br, 2, axis=0)[:nb]
            sl = (bz - view) / (u - br)
        cs = np.empty((nb, wc), np.float32)
        den = np.empty((nb, wc), np.float32)
        up = np.empty((nb, wc), bool)
        for k in range(FAR_OFFSETS - 1, min(2 * FAR_OFFSETS, nb)):
            m = nb - k
            np.subtract(pz[:m], view[k:], out=cs[:m])
            np.subtract(u[k:], pr[:m], out=den[:m])
            np.divide(cs[:m], den[:m], out=cs[:m])
            np.greater(cs[:m], sl[k:], out=up[:m])
            np.copyto(sl[k:], cs[:m], where=up[:m])
            np.copyto(bz[k:], pz[:m], where=up[:m])
            np.copyto(br[k:], pr[:m], where=up[:m])
    assert bz is not None
    return bz, br


def _sweep(z: Floats, s: float, row_m: float, col_m: float) -> NDArray[np.float32]:
    """Horizon angles (degrees) of a grid whose obstacles lie up the rows, ``s`` columns to
    the right per row (0 <= s <= 1); -90 where nothing is in the way.

    The near field (``NEAR_ROWS`` rows) is marched exactly on each cell's own line, at its
    crossings of the rows and columns (bilinear heights). The far field comes from lines one
    column apart (line ``l`` passes row ``i`` at column ``l - i s``, heights linear along
    the row), whose far horizon points (:func:`_far`) each cell sees from its own height,
    weighted between the two lines beside it by its distance to them.
    """
    n, w = z.shape
    g = z.astype(np.float32)
    step = math.hypot(row_m, s * col_m)  # metres along the line per row
    zs = _lines(g, s, step)
    wc = zs.shape[1]
    hz, hr = _far(zs)
    rows = np.arange(n)
    u_row = rows * step
    zcell = g - (u_row * u_row / (2.0 * R_EFF)).astype(np.float32)[:, None]
    off = np.floor(rows * s + 1e-9).astype(np.intp)  # the line at cell (i, 0) is off[i]
    frac = (rows * s - off).astype(np.float32)[:, None]
    ucell = u_row.astype(np.float32)[:, None]
    acc, dsum, wsum, zsum, zw = (np.zeros((n, w), np.float32) for _ in range(5))
    for shift, weight in ((0, 1.0 - frac), (1, frac)):
        if not (weight > 0).any():
            continue  # an axis direction: the cells lie on the lines
        # row i of the cells lies on w consecutive lines; row i // 2 of their far points
        at = (rows >> 1) * wc + off + shift
        pz = sliding_window_view(hz.reshape(-1), w)[at]  # copies
        du = sliding_window_view(hr.reshape(-1), w)[at]
        zl = sliding_window_view(zs.reshape(-1), w)[rows * wc + off + shift]
        on = np.isfinite(zl) & (weight > 0)
        ok = on & np.isfinite(pz)
        np.copyto(zl, np.float32(0.0), where=~on)
        zsum += weight * zl
        zw += weight * on
        np.copyto(pz, zl, where=~ok)
        du *= np.float32(-step)
        du += ucell
        np.maximum(du, np.float32(1e-3), out=du)
        wk = weight * ok
        acc += wk * ((pz - zl) / du)
        dsum += wk * du
        wsum += wk
    # the mean of the lines' own horizons, and the cell's height against theirs
    has = wsum > 0
    np.copyto(wsum, np.float32(1.0), where=~has)
    np.copyto(dsum, np.float32(1.0), where=~has)
    np.copyto(zw, np.float32(1.0), where=zw <= 0)
    far = (acc + (zsum / zw - zcell) * (wsum * wsum / dsum)) / wsum
    far -= (u_row / R_EFF).astype(np.float32)[:, None]
    np.copyto(far, np.float32(-np.inf), where=~has)
    slope = np.maximum(far, _near(g, s, step))
    out: NDArray[np.float32] = np.arctan(slope) * np.float32(180.0 / math.pi)
    return out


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
    z = np.asarray(elevation, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2 or not np.isfinite(z).all():
        raise SceneError("horizon angles need a finite 2-D elevation grid of at least 2x2")
    out = np.empty((len(azimuths), *z.shape), dtype=np.float32)

    def one(k: int) -> None:
        transpose, flip_r, flip_c, s = _orient(float(azimuths[k]), cell_x, cell_y)
        g = z.T if transpose else z
        row_m, col_m = (cell_x, cell_y) if transpose else (cell_y, cell_x)
        if flip_r:
            g = g[::-1]
        if flip_c:
            g = g[:, ::-1]
        h = _sweep(np.ascontiguousarray(g), s, row_m, col_m)
        if flip_c:
            h = h[:, ::-1]
        if flip_r:
            h = h[::-1]
        out[k] = h.T if transpose else h

    # numpy lets go of the interpreter in its loops: the sectors run side by side
    workers = max(1, min(THREADS, os.cpu_count() or 1, len(azimuths)))
    if workers == 1:
        for k in range(len(azimuths)):
            one(k)
    else:
        with ThreadPoolExecutor(workers, thread_name_prefix="horizon") as pool:
            list(pool.map(one, range(len(azimuths))))
    return out


# ------------------------------------------------------------------ banks


@dataclass(frozen=True)
class HorizonBanks:
    """The horizon and sky-view banks of a scene, their codings and the float sky view."""

    banks: dict[str, np.ndarray]
    codings: dict[str, BankCoding]
    sky_view: Floats  #: (H, W) unquantised sky-view factor
    sectors: int


def _sky_view(hz: NDArray[np.float32], az: Floats, normals: Floats) -> Floats:
    """:func:`station.physics.shadows.sky_view_from_horizons` in blocks of rows (each block's
    temporaries stay in the cache), side by side in threads: the same values."""
    n, w = hz.shape[1:]
    rows = max(1, SKY_BLOCK // max(w, 1))
    out = np.empty((n, w))

    def block(a: int) -> None:
        out[a : a + rows] = sky_view_from_horizons(hz[:, a : a + rows], az, normals[a : a + rows])

    with ThreadPoolExecutor(max(1, min(THREADS, os.cpu_count() or 1))) as pool:
        list(pool.map(block, range(0, n, rows)))
    return out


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
    z = np.asarray(elevation, dtype=np.float64)
    terrain = np.ones(z.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
    az = np.arange(sectors) * (360.0 / sectors)
    hz = horizon_angles(z, cell_x, cell_y, az)
    banks: dict[str, np.ndarray] = {}
    codings: dict[str, BankCoding] = {}
    for k in range(sectors):
        h = hz[k]
        vals = h[terrain] if terrain.any() else h.reshape(-1)
        top = float(vals.max())
        lo, hi = padded_range(np.maximum(vals, FLOOR_DEG).astype(np.float64))
        coding = HorizonCoding(k, sectors, lo, hi, top)
        banks[sector_bank(k)] = coding.encode(h)
        codings[sector_bank(k)] = coding
    svf = _sky_view(hz, az.astype(np.float64), np.asarray(normals, dtype=np.float64))
    lo, hi = padded_range(svf[terrain] if terrain.any() else svf.reshape(-1))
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
