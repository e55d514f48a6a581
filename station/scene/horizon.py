"""Horizon banks: the horizon angle of every cell per azimuth sector, and its sky-view factor.

Preprocessing for cast shadows and sky light (``station.physics.shadows`` has the physics).
The device tests the sun against the horizon of the sun's *sector* through a LUT, so the
scene carries one 8-bit bank per sector (``horizon_00`` .. ``horizon_NN``, sector ``k``
centred on azimuth ``k * 360 / N``) and one ``skyview`` bank; only the bank of the sun's
sector is ever on the device.

**The sweep.** The horizon of a cell in one direction is the steepest line from it to any
terrain point behind it along that direction. Along one line of cells, the candidates form
the upper convex hull of the profile behind the cell, and the hull of the next cell is this
one's from the tangent point on: so each cell keeps a pointer to its own horizon point, and
the next cell walks that chain while the slope still rises (exact, amortised a few steps a
cell).  Every line of a direction is swept at once, one row (or column) of the grid per step:
the grid is sheared so that the digital lines of the direction become columns (their cells
deviate at most half a cell sideways from the ideal line); for an oblique direction the lines
are ``LINE_DENSITY`` times as dense as the columns, which halves the sideways error (the
share of wrong-side shadow pixels against the marched reference halves with it, see
``bench shadows``) for twice the work.  Earth curvature (with standard
refraction, ``R_EFF``) enters as ``z - u^2 / (2 R)`` on the distance ``u`` along the line,
which keeps the hull exact, and a ``-u / R`` correction of each cell's slope.

The sky-view factor integrates the sectors' horizons over the circle
(:func:`station.physics.shadows.sky_view_from_horizons`).

Quantisation (recorded in the bundle, :class:`HorizonCoding`, :class:`SkyViewCoding`):
horizon angles uniform in degrees over the range the sector's cells reach (clipped below
at ``FLOOR_DEG``: a horizon below it never hides a sun that gives direct light), the
sky-view factor uniform over its range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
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

#: Sectors of the horizon banks: 32 sectors of 11.25 degrees. ``bench shadows`` measures
#: the wrong-side pixels at 10 degrees of sun on Jacksboro: about 0.3-0.5 % at a sector's
#: centre (the sweep and the 8-bit code) and about 3 % at its edge (the sun 5.6 degrees off
#: the bank's azimuth). Interpolating the two neighbouring banks would bring the edge to
#: about 0.7-0.9 % with 32 sectors and 0.4-0.5 % with 64 (measured offline on the banks).
SECTORS = 32
#: Horizons below this many degrees are coded as this value: the direct light is faded out
#: before the sun sinks that low (``station.physics.lighting.DIRECT_FADE``).
FLOOR_DEG = DIRECT_FLOOR_DEG
SKYVIEW_BANK = "skyview"
#: Rows next to a cell whose terrain is marched on the cell's own line (the sweep's lines
#: pass up to a column beside a cell, which matters most close by).
NEAR_ROWS = 2
#: Lines per column of an oblique sweep (an axis direction's lines are its columns).
LINE_DENSITY = 2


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


def _walk(
    flat: Floats,
    us: Floats,
    hull: NDArray[np.int32],
    wc: int,
    k: int,
    c: NDArray[np.intp],
    prev: NDArray[np.intp],
) -> NDArray[np.int32]:
    """Sample ``k`` of lines ``c`` (predecessor samples ``prev``): walk the hull chain from the
    predecessor while the slope rises; returns the tangent point (sample id) of each."""
    here = k * wc + c
    zp, up = flat[here], us[here]
    cand = prev.astype(np.int32)
    slope = (flat[prev * wc + c] - zp) / (up - us[prev * wc + c])
    act = np.arange(c.size)
    while act.size:
        nxt = hull[cand[act] * wc + c[act]]
        has = nxt >= 0
        act, nxt = act[has], nxt[has]
        at = nxt * wc + c[act]
        sn = (flat[at] - zp[act]) / (up[act] - us[at])
        rise = sn >= slope[act]
        act, nxt, sn = act[rise], nxt[rise], sn[rise]
        cand[act] = nxt
        slope[act] = sn
    return cand


def _sweep(z: Floats, s: float, row_m: float, col_m: float) -> NDArray[np.float32]:
    """Horizon angles (degrees) of a grid whose obstacles lie up the rows, ``s`` columns to
    the right per row (0 <= s <= 1); -90 where nothing is in the way.

    Line ``l`` passes row ``i`` at column ``l - i s``, where its height is interpolated along
    the row, and between two rows it may cross a column, where its height is interpolated
    along the column: the profile of the bilinear surface at every grid line it crosses
    (samples ``2 i + 1`` and ``2 i``). A cell between lines ``floor(l)`` and ``floor(l) + 1``
    takes the slope from its own height to each line's horizon point, weighted by its
    distance to the lines; lines are ``LINE_DENSITY`` to a column when ``s > 0``.
    """
    n, w = z.shape
    step = math.hypot(row_m, s * col_m)  # metres along the line per row
    shift = np.arange(n) * s
    dens = LINE_DENSITY if s > 0 else 1
    wc = (w + int(math.ceil(shift[-1])) + 1) * dens
    curv = 1.0 / (2.0 * R_EFF)
    lam = np.arange(wc, dtype=np.float64) / dens  # line positions, in columns at row 0
    zs = np.full((2 * n, wc), np.nan)
    us = np.zeros((2 * n, wc))
    # row crossings
    pos = lam[None, :] - shift[:, None]
    inside = (pos >= 0.0) & (pos <= w - 1.0)
    p = np.clip(pos, 0.0, w - 1.0)
    j0 = np.minimum(p.astype(np.intp), w - 2)
    f = p - j0
    rows = np.arange(n)[:, None]
    u_row = np.arange(n) * step
    zr = z[rows, j0] * (1.0 - f) + z[rows, j0 + 1] * f - (u_row * u_row * curv)[:, None]
    zs[1::2] = np.where(inside, zr, np.nan)
    us[1::2] = u_row[:, None]
    # column crossings between rows i - 1 and i (none for s = 0)
    if s > 0:
        m = np.floor(pos[:-1] - 1e-9)  # the column crossed after leaving row i - 1
        y = (lam[None, :] - m) / s  # the fractional row where it is crossed
        i0 = np.arange(n - 1)[:, None]
        frac = y - i0
        ok = (frac > 1e-9) & (frac < 1.0 - 1e-9) & (m >= 0) & (m <= w - 1)
        mc = np.clip(m, 0, w - 1).astype(np.intp)
        uc = y * step
        zc = z[i0, mc] * (1.0 - frac) + z[i0 + 1, mc] * frac - uc * uc * curv
        zs[2:-1:2] = np.where(ok, zc, np.nan)
        us[2:-1:2] = uc
    flat, uf = zs.reshape(-1), us.reshape(-1)
    valid = ~np.isnan(zs)
    hull = np.full(2 * n * wc, -1, dtype=np.int32)  # sample id of each sample's horizon point
    # the horizon point seen from each row sample among the samples NEAR_ROWS rows or more
    # away: the cells nearer than that are marched exactly on the cell's own line below
    view = np.full((n, wc), -1, dtype=np.int32)
    back = 2 * NEAR_ROWS
    for i in range(1, n):
        kc, kr = 2 * i, 2 * i + 1
        c = np.flatnonzero(valid[kc] & valid[kr - 2])
        if c.size:
            hull[kc * wc + c] = _walk(flat, uf, hull, wc, kc, c, np.full(c.size, kr - 2, np.intp))
        c = np.flatnonzero(valid[kr] & (valid[kr - 2] | valid[kc]))
        if c.size:
            prev = np.where(valid[kc, c], kc, kr - 2).astype(np.intp)
            hull[kr * wc + c] = _walk(flat, uf, hull, wc, kr, c, prev)
        if kr - back >= 1:
            c = np.flatnonzero(valid[kr] & valid[kr - back])
            if c.size:
                view[i, c] = _walk(flat, uf, hull, wc, kr, c, np.full(c.size, kr - back, np.intp))
    # each cell from its own height to the horizon points of its two neighbouring lines
    cl = (np.arange(w)[None, :] + shift[:, None]) * dens
    l0 = np.floor(cl).astype(np.intp)
    fl = cl - l0
    zcell = z - (u_row * u_row * curv)[:, None]
    acc = np.zeros((n, w))
    wsum = np.zeros((n, w))
    for lines, weight in ((l0, 1.0 - fl), (l0 + 1, fl)):
        lc = np.clip(lines, 0, wc - 1)
        hp = np.where((lines >= 0) & (lines < wc), view[np.arange(n)[:, None], lc], -1)
        ok = hp >= 0
        at = np.where(ok, hp, 0) * wc + lc
        du = np.maximum(u_row[:, None] - uf[at], 1e-9)
        sl = (flat[at] - zcell) / du
        acc += np.where(ok, weight * sl, 0.0)
        wsum += np.where(ok, weight, 0.0)
    far = np.where(wsum > 0, acc / np.maximum(wsum, 1e-300), -np.inf)
    slope = np.maximum(far, _near(z, s, row_m, col_m, step)) - u_row[:, None] / R_EFF
    out: NDArray[np.float32] = np.degrees(np.arctan(slope)).astype(np.float32)
    return out


def _near(z: Floats, s: float, row_m: float, col_m: float, step: float) -> Floats:
    """The steepest slope from each cell to its own line's crossings of the grid lines
    within ``NEAR_ROWS`` rows (bilinear heights; -inf where the line leaves the grid)."""
    n, w = z.shape
    ts = [float(k) for k in range(1, NEAR_ROWS + 1)]  # row crossings, in rows
    if s > 0:
        ts += [m / s for m in range(1, int(NEAR_ROWS * s) + 1) if m / s < NEAR_ROWS - 1e-9]
    best = np.full((n, w), -np.inf)
    rows = np.arange(n, dtype=np.float64)[:, None]
    cols = np.arange(w, dtype=np.float64)[None, :]
    for t in ts:
        r = np.broadcast_to(rows - t, (n, w))
        c = np.broadcast_to(cols + s * t, (n, w))
        ok = (r >= 0) & (c <= w - 1)
        r0 = np.clip(np.floor(r), 0, n - 2).astype(np.intp)
        c0 = np.clip(np.floor(c), 0, w - 2).astype(np.intp)
        fr, fc = np.clip(r - r0, 0, 1), np.clip(c - c0, 0, 1)
        zz = (z[r0, c0] * (1 - fc) + z[r0, c0 + 1] * fc) * (1 - fr) + (
            z[r0 + 1, c0] * (1 - fc) + z[r0 + 1, c0 + 1] * fc
        ) * fr
        d = t * step
        sl = (zz - z) / d - d / (2.0 * R_EFF)
        best = np.where(ok, np.maximum(best, sl), best)
    return best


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
    for k, az in enumerate(azimuths):
        transpose, flip_r, flip_c, s = _orient(float(az), cell_x, cell_y)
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
    svf = sky_view_from_horizons(hz, az, normals)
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
