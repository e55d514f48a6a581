"""Fixed-point look-up tables for the kinds of processor evaluation the compiler uses.

Every evaluation computes ``r = sat((A[a] + B[b]) >> shift)`` and its output LUTs map the
entry that ``r`` selects to 8 bits (SPEC section 1).  The builders work in *levels*: one
level is one output-LUT entry, ``level = entry - E / 2`` for ``E`` entries, so the levels
are ``[lo, hi] = [-E/2, E/2 - 1]`` (-4096..4095 for 8192 entries) whatever the ALU width.
An input-LUT value holds ``2 ** frac`` units per level, with ``frac >= output_shift`` (the
ALU result bits the index drops) and the ALU shift ``frac - output_shift``
(:class:`Datapath`, from the profile).  The levels are laid out the same way for every
kind so guards never collide with data:

- ``hi`` is reserved for **sky** (and the frame outside the scene): a sky code holds
  ``lut_max``, which saturates to the last entry;
- ``lo`` is reserved for **zero** in the log domain (a shading ``max(0, S.N)`` of 0, an
  albedo of 0, a haze product below the 8-bit noise): ``lut_min`` on either path saturates
  there whatever the other path holds, so ``exp`` of it is exactly 0;
- everything between is data, scaled so that the *reachable* values fill it.

How much room the guards leave is a property of the profile: with a 13-bit ALU a 16-bit
input LUT spans several times the output's levels, with a 16-bit ALU exactly once, so a
path that a zero guard must override holds only the lower half (``Datapath.zero_top``) and
the linear shading uses half the levels (``Datapath.shade_scale``); ample for 8-bit output.

Kinds (``Linear``: sums for Lambert shading, equation (3) being linear in N before its clamp;
``Log``: products as ``exp(log a + log b)``; ``Haze``: equation (4) with the sign of
``I' - I00`` coded into two disjoint ranges of levels, so one processor does it; ``Table``:
one bank's code straight to the output LUTs, for a function of that code alone).
All builders are vectorised NumPy over the 256 (or 65536) codes; none loops over pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.profile import Profile
from station.physics.shadows import (
    BRACKET_CLIP_DEG,
    BRACKET_MIN_UNIT,
    SUN_RADIUS_DEG,
    disc_fraction,
)

__all__ = [
    "Datapath",
    "SKY",
    "ZERO",
    "NORMAL",
    "Layout",
    "LinearLayout",
    "LogLayout",
    "HazeLayout",
    "linear_luts",
    "log_luts",
    "fixed_log_luts",
    "log_factor",
    "SunlitLayout",
    "sunlit_luts",
    "haze_luts",
    "table_luts",
    "table_index",
    "IntermediateCode",
    "partial_quantizer",
    "to_uint8",
]

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]
I16 = npt.NDArray[np.int16]
U8 = npt.NDArray[np.uint8]
Kinds = npt.NDArray[np.int8]
Bools = npt.NDArray[np.bool_]

#: Shading S.N in [0, 1] spans this share of the levels: r = scale * S.N + (lo + 1), fixed
#: (not fitted to the sun) so the output LUTs of a constant albedo never change with the
#: sun; 1 % headroom for linear3, whose quantised components may sum a little above 1.
SHADE_SHARE = 8100 / 8192
PARTIAL_SHARE = 4000 / 8192  #: linear3's partial sum fills this share of the levels
LOG_FRAC = 2  #: log/haze kinds: input LUTs carry at least 2 bits below one level
NORMAL, SKY, ZERO = 0, 1, 2  # per-code kinds of an input table
MAX_RANGE_NATS = 9.0  # below e^-9 of the brightest value a product is neglected (< 0.03 DN)
UNIFORM_SHARE = 0.5  # partial_quantizer: share of the bins spread uniformly over the span


@dataclass(frozen=True)
class Datapath:
    """What the LUT builders need to know of the device's datapath, read from the profile.

    Examples
    --------
    >>> from protocol.profile import get_profile
    >>> dp = Datapath.of(get_profile("gmr270"))
    >>> dp.lo, dp.hi, dp.shift(LOG_FRAC)
    (-4096, 4095, 2)
    """

    alu_min: int
    alu_max: int
    lut_min: int
    lut_max: int
    entries: int  #: output LUT entries
    drop: int  #: ALU result bits below the output LUT index (``profile.output_shift``)
    input_entries: int  #: entries of a one-bank input LUT
    pair_entries: int  #: entries of a bank-pair input LUT (0: none)

    @classmethod
    def of(cls, profile: Profile) -> Datapath:
        dp = cls(
            profile.alu_min,
            profile.alu_max,
            profile.lut_min,
            profile.lut_max,
            profile.output_lut_entries,
            profile.output_shift,
            profile.input_lut_entries,
            profile.pair_lut_entries,
        )
        if dp.drop < 0 or dp.lut_max < dp.unit(dp.drop) * dp.hi:
            raise ValueError(
                f"profile {profile.name!r}: an input LUT value cannot reach the last output entry"
            )
        return dp

    @property
    def lo(self) -> int:
        """The lowest level (the zero marker)."""
        return -(self.entries // 2)

    @property
    def hi(self) -> int:
        """The highest level (the sky)."""
        return self.entries // 2 - 1

    @property
    def input_size(self) -> int:
        """Entries of every input LUT (large enough for a bank pair if offered)."""
        return max(self.input_entries, self.pair_entries)

    def frac(self, wanted: int) -> int:
        """Bits below one level an input LUT carries: ``wanted``, or more if the ALU is
        wider than the output's index."""
        return max(wanted, self.drop)

    def unit(self, frac: int) -> int:
        """Input-LUT units per level."""
        return 1 << frac

    def shift(self, frac: int) -> int:
        """The ALU shift that turns sums with ``frac`` bits below a level into levels."""
        return frac - self.drop

    def levels(self) -> Ints:
        """Every level, ``lo .. hi`` (output LUT entry ``i`` is level ``i + lo``)."""
        return np.arange(self.lo, self.hi + 1, dtype=np.int64)

    def index(self, s: npt.NDArray[np.integer], shift: int) -> Ints:
        """The output LUT entry of ALU sums ``s`` (SPEC section 1: saturate, then the top
        bits)."""
        r = np.clip(
            np.right_shift(np.asarray(s, dtype=np.int64), shift), self.alu_min, self.alu_max
        )
        out: Ints = np.right_shift(r - self.alu_min, self.drop)
        return out

    def zero_top(self, frac: int) -> int:
        """The highest level a path may hold so that ``lut_min`` on the other path still
        saturates to ``lo``: ``lut_min + x < 2**frac (lo + 1)``."""
        m = self.unit(frac)
        return (m * (self.lo + 1) - self.lut_min - 1) // m

    def sky_floor(self, frac: int) -> int:
        """The lowest input-LUT value (in units) a path may hold so that ``lut_max`` on the
        other path still saturates to ``hi``."""
        return self.unit(frac) * self.hi - self.lut_max

    def capacity(self, frac: int) -> int:
        """Levels one input-LUT value can span."""
        return (self.lut_max - self.lut_min + 1) // self.unit(frac)

    @property
    def shade_scale(self) -> float:
        """Levels of shading 0..1.  A path of the linear3 cascade carries the partial sum in
        [-1, 1], so the scale is at most half of what one input-LUT value spans."""
        return SHADE_SHARE * min(self.entries, self.capacity(self.frac(0)) // 2)

    @property
    def shade_offset(self) -> int:
        """The level of shading 0 (below it saturates to ``lo``, also black)."""
        return self.lo + 1

    @property
    def partial_scale(self) -> float:
        """Levels the largest partial sum of linear3 reaches."""
        return PARTIAL_SHARE * min(self.entries, self.capacity(self.frac(0)) // 2)

    @property
    def partial_has_sky(self) -> bool:
        """Whether linear3's partial code reserves a sky code: needed when a ``lut_max`` on the
        nz path alone cannot override the partial sum there."""
        frac = self.frac(0)
        return self.sky_floor(frac) > -self.unit(frac) * self.shade_scale

    def to_lut(self, x: npt.ArrayLike) -> I16:
        """Round and clip to input-LUT values (clipping first: never wrap around)."""
        v = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0)
        return np.clip(np.rint(v), self.lut_min, self.lut_max).astype(np.int16)


def to_uint8(x: npt.ArrayLike) -> U8:
    """Round and clip to uint8 (clipping first: never wrap around)."""
    v = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0)
    return np.clip(np.rint(v), 0, 255).astype(np.uint8)


class Layout:
    """What a level stands for: ``value(r)`` (float, 0 for the zero marker).

    ``shift`` is the ALU shift the input LUTs were built for.
    """

    shift: int

    def value(self, r: npt.ArrayLike) -> Floats:  # pragma: no cover - interface
        raise NotImplementedError


# ------------------------------------------------------------------ linear (shading)

LINEAR_LIMIT_SHARE = 16000 / 8192  #: |levels| of a linear entry, in output entries


@dataclass(frozen=True)
class LinearLayout(Layout):
    """``r = scale * (a + b) + offset``: a sum, clipped to the data range by the builder."""

    scale: float
    offset: float = 0.0
    shift: int = 0

    def value(self, r: npt.ArrayLike) -> Floats:
        out: Floats = (np.asarray(r, dtype=np.float64) - self.offset) / self.scale
        return out


def _interval_pick(lo: float, hi: float) -> int:
    """The integer nearest 0 in ``[lo, hi]``."""
    if lo > hi:
        raise ValueError(f"no split of a linear sum fits the input LUTs ({lo:.1f} > {hi:.1f})")
    if lo > 0:
        return math.ceil(lo)
    if hi < 0:
        return math.floor(hi)
    return 0


def linear_luts(
    dp: Datapath, va: Floats, ka: Kinds, vb: Floats, kb: Kinds, scale: float, offset: float = 0.0
) -> tuple[I16, I16, LinearLayout]:
    """Input LUTs of a sum ``scale * (va + vb) + offset`` (levels) with the sky guard.

    Parameters
    ----------
    dp : Datapath
        The device's datapath.
    va, vb : ndarray of float
        Value of each code on path A and B.
    ka, kb : ndarray of int8
        Kind of each code (``NORMAL`` or ``SKY``); a sky code holds ``lut_max`` on the path
        that carries it, which saturates to ``hi`` for any value the other path holds at the
        same pixels: the other path's own sky code (sky codes of the banks and of the
        intermediates come together), or any of its values if it has no sky code.
    scale, offset : float
        Levels per unit of value, and where 0 lies; the caller keeps the reachable sums
        inside ``[lo + 1, hi - 1]``.

    Path B carries the offset, unless the input LUTs are too narrow for it (a wide ALU): then
    whole levels move from B to A, which changes no sum.
    """
    frac = dp.frac(0)
    m = dp.unit(frac)
    lim = LINEAR_LIMIT_SHARE * dp.entries
    a = np.clip(va * scale, -lim, lim)
    b = np.clip(vb * scale + offset, -lim, lim)
    sky_a, sky_b = ka == SKY, kb == SKY
    # c levels move from B to A: both must fit, and a path without sky codes must stay above
    # what a sky guard on the other path tolerates.
    data_a, data_b = a[~sky_a], b[~sky_b]
    cap_lo, cap_hi = dp.lut_min / m, dp.lut_max / m
    lo, hi = -math.inf, math.inf
    floor = dp.sky_floor(frac) / m
    if data_a.size:
        lo, hi = max(lo, cap_lo - data_a.min()), min(hi, cap_hi - data_a.max())
        if sky_b.any() and not sky_a.any():
            lo = max(lo, floor - data_a.min())
    if data_b.size:
        lo, hi = max(lo, data_b.max() - cap_hi), min(hi, data_b.min() - cap_lo)
        if sky_a.any() and not sky_b.any():
            hi = min(hi, data_b.min() - floor)
    c = _interval_pick(lo, hi)
    a = np.where(sky_a, dp.lut_max, m * (a + c))
    b = np.where(sky_b, dp.lut_max, m * (b - c))
    return dp.to_lut(a), dp.to_lut(b), LinearLayout(scale, offset, dp.shift(frac))


# ------------------------------------------------------------------ log (products)


@dataclass(frozen=True)
class LogLayout(Layout):
    """``r = top + K (ln x - ln xmax)``: a product in the log domain (level ``zero`` = 0)."""

    k: float
    xmax: float
    top: int
    shift: int
    zero: int  #: the zero marker (the lowest level)

    def value(self, r: npt.ArrayLike) -> Floats:
        rf = np.asarray(r, dtype=np.float64)
        # r is a floor of (A + B) / 2**frac: the centre of its bin is r + 0.5 (below top).
        centre = np.minimum(rf + 0.5, self.top)
        v = self.xmax * np.exp((centre - self.top) / self.k)
        out: Floats = np.where(rf <= self.zero, 0.0, v)
        return out


def _log_span(x: Floats, reach: Bools) -> tuple[float, float]:
    """(max, ln(max/min)) of the positive reachable values (a tiny span if none)."""
    pos = x[reach & (x > 0)]
    if pos.size == 0:
        return 1.0, 1e-3
    hi, lo = float(pos.max()), float(pos.min())
    return hi, min(MAX_RANGE_NATS, max(1e-3, math.log(hi / lo)))


def log_luts(
    dp: Datapath, xa: Floats, ka: Kinds, ra: Bools, xb: Floats, kb: Kinds, rb: Bools
) -> tuple[I16, I16, LogLayout]:
    """Input LUTs of a product ``xa * xb`` (both >= 0) as ``exp(log xa + log xb)``.

    The logarithm's argument is guarded: a code whose value is <= 0 (shading in shadow, albedo
    0) holds ``lut_min``, which saturates the sum to ``lo``, decoded as exactly 0.  The
    scale fills the levels with the reachable dynamic range (``ra``, ``rb``: reachable
    codes), up to the highest level the zero guard leaves path A (``Datapath.zero_top``).
    """
    amax, xa_span = _log_span(xa, ra)
    bmax, xb_span = _log_span(xb, rb)
    frac = dp.frac(LOG_FRAC)
    top = min(dp.hi - 1, dp.zero_top(frac))
    # Data occupies [top - K (spanA + spanB) - 2, top], which must stay above lo.
    k = (top - (dp.lo + 1) - 4) / (xa_span + xb_span)
    m = float(dp.unit(frac))
    with np.errstate(divide="ignore", invalid="ignore"):
        la = np.maximum(np.log(np.maximum(xa, 1e-300) / amax), -xa_span)
        lb = np.maximum(np.log(np.maximum(xb, 1e-300) / bmax), -xb_span)
    a = m * (top + k * la)
    b = m * (k * lb)
    a = np.where(xa > 0, a, dp.lut_min)
    b = np.where(xb > 0, b, dp.lut_min)
    a = np.where(ka == SKY, dp.lut_max, a)
    b = np.where(kb == SKY, 0.0, b)
    return dp.to_lut(a), dp.to_lut(b), LogLayout(k, amax * bmax, top, dp.shift(frac), dp.lo)


#: The fixed log layout of a cast shadow: shading down to e^-9 (below 0.03 DN), the sun's
#: visible share down to e^-7 (0.1 %); fixed so the output LUTs never follow the sun.
SHADOW_SPANS = (MAX_RANGE_NATS, 7.0)


def fixed_log_luts(
    dp: Datapath, xa: Floats, ka: Kinds, xb: Floats, kb: Kinds
) -> tuple[I16, I16, LogLayout]:
    """Input LUTs of a product ``xa * xb`` of two values in ``[0, 1]`` on a fixed log scale.

    As :func:`log_luts`, with the maximum and the spans fixed (``SHADOW_SPANS``) instead of
    fitted to the reachable values: the layout, and so the output LUTs, are the same for
    every sun, and a sun move sends input-LUT entries only.
    """
    span_a, span_b = SHADOW_SPANS
    frac = dp.frac(LOG_FRAC)
    top = min(dp.hi - 1, dp.zero_top(frac))
    k = (top - (dp.lo + 1) - 4) / (span_a + span_b)
    m = float(dp.unit(frac))
    with np.errstate(divide="ignore", invalid="ignore"):
        la = np.maximum(np.log(np.clip(xa, 1e-300, 1.0)), -span_a)
        lb = np.maximum(np.log(np.clip(xb, 1e-300, 1.0)), -span_b)
    a = np.where(xa > 0, m * (top + k * la), dp.lut_min)
    b = np.where(xb > 0, m * (k * lb), dp.lut_min)
    a = np.where(ka == SKY, dp.lut_max, a)
    b = np.where(kb == SKY, 0.0, b)
    return dp.to_lut(a), dp.to_lut(b), LogLayout(k, 1.0, top, dp.shift(frac), dp.lo)


def log_factor(dp: Datapath, lut: I16, layout: LogLayout) -> Floats:
    """The factor each entry of a :func:`fixed_log_luts` path B stands for (0 at the guard)."""
    m = float(dp.unit(dp.frac(LOG_FRAC)))
    v = np.asarray(lut, dtype=np.float64)
    out: Floats = np.where(v <= dp.lut_min, 0.0, np.exp(np.minimum(v, 0.0) / (m * layout.k)))
    return out


# ------------------------------------------------------------------ sunlit (two horizon banks)

#: Levels per degree of the sunlit sum (in the smaller weight's units): 1/32 degree, a fifth
#: of a horizon code's step on Jacksboro; the sum stays within +-2 T of 0, far from the guards.
SUNLIT_SCALE = 32.0


@dataclass(frozen=True)
class SunlitLayout(Layout):
    """``r = round(scale * u)``: the sun's visible share is that of its disc ``n u / scale``
    degrees below the interpolated horizon (``physics.shadows.bracket_visibility``)."""

    scale: float
    n: float  #: the smaller weight of the bracket (degrees of horizon per unit of ``u``)
    shift: int

    def value(self, r: npt.ArrayLike) -> Floats:
        d = np.asarray(r, dtype=np.float64) * (self.n / self.scale)
        return disc_fraction(-d / SUN_RADIUS_DEG)


def sunlit_luts(
    dp: Datapath,
    ha: Floats,
    ka: Kinds,
    hb: Floats,
    kb: Kinds,
    sun_elevation: float,
    weight_b: float,
) -> tuple[I16, I16, SunlitLayout]:
    """Input LUTs of the horizon between two sectors' banks against the sun's elevation.

    Path A reads one sector's horizon bank (``ha`` degrees per code), path B the other's,
    weighted ``1 - weight_b`` and ``weight_b``; each path holds its term of
    ``bracket_visibility``, ``clip((h - e) w_p / n, +-T)``, on a fixed scale: the smaller
    weight's path holds ``clip(h - e, +-T)`` whatever the weights (while it is at least
    ``BRACKET_MIN_UNIT``), the larger's is clipped outside a band of ``T n / w_p`` degrees,
    so a sun move sends the entries within ``T`` of the sun and, on an azimuth move, the
    larger weight's band and the output entries of the disc's soft edge. Path B carries
    half a level, so the floor of the ALU rounds. A sky code holds ``lut_max`` on both paths
    (the banks' sky pixels are the same).
    """
    w = float(weight_b)
    n = max(min(w, 1.0 - w), BRACKET_MIN_UNIT)
    t = BRACKET_CLIP_DEG
    frac = dp.frac(LOG_FRAC)
    m = float(dp.unit(frac))
    ua = np.clip((ha - sun_elevation) * ((1.0 - w) / n), -t, t)
    ub = np.clip((hb - sun_elevation) * (w / n), -t, t)
    a = np.where(ka == SKY, dp.lut_max, m * SUNLIT_SCALE * ua)
    b = np.where(kb == SKY, dp.lut_max, m * (SUNLIT_SCALE * ub + 0.5))
    return dp.to_lut(a), dp.to_lut(b), SunlitLayout(SUNLIT_SCALE, n, dp.shift(frac))


# ------------------------------------------------------------------ haze (equation 4)


@dataclass(frozen=True)
class HazeLayout(Layout):
    """Signed product ``v * exp(-Z (D - dmin))`` with the sign in two disjoint level ranges.

    Positive ``v`` occupy ``[pos_bottom, pos_top]``, negative ``v`` ``[neg_bottom, neg_top]``
    below them; level ``zero`` is a product below the noise (decoded 0: the pixel shows the
    horizon radiance), the highest level the sky.
    """

    k: float
    pos_top: int
    pos_max: float  # |v| at pos_top (includes exp(-Z dmin))
    neg_top: int
    neg_max: float
    pos_bottom: int
    shift: int
    zero: int

    def value(self, r: npt.ArrayLike) -> Floats:
        rf = np.asarray(r, dtype=np.float64)
        pos = rf >= self.pos_bottom
        top = np.where(pos, self.pos_top, self.neg_top)
        vmax = np.where(pos, self.pos_max, -self.neg_max)
        centre = np.minimum(rf + 0.5, top)
        v = vmax * np.exp((centre - top) / self.k)
        out: Floats = np.where(rf <= self.zero, 0.0, v)
        return out


def haze_luts(
    dp: Datapath,
    v: Floats,
    ka: Kinds,
    ra: Bools,
    depth: Floats,
    kb: Kinds,
    rb: Bools,
    z: float,
    noise: float = 1e-4,
) -> tuple[I16, I16, HazeLayout]:
    """Input LUTs of ``v * t`` with ``t = exp(-z D)``, for equation (4) ``I00 + (I' - I00) t``.

    Parameters
    ----------
    dp : Datapath
        The device's datapath.
    v : ndarray
        ``I' - I00`` of each code on path A (changes sign: coded as sign and log-magnitude).
    depth : ndarray
        Metres of each depth code on path B.
    z : float
        Scattering coefficient (1/m) of the channel.
    noise : float
        Radiance below which a product is neglected (far below half a DN).
    """
    reach_d = depth[rb & (kb != SKY)]
    dmin = float(reach_d.min()) if reach_d.size else 0.0
    dmax = float(reach_d.max()) if reach_d.size else 0.0
    tau = z * (np.maximum(depth, 0.0) - dmin)  # optical depth beyond the nearest point
    att0 = math.exp(-z * dmin) if math.isfinite(z * dmin) else 0.0
    pos_v, neg_v = v[ra & (v > 0)], -v[ra & (v < 0)]
    pmax = float(pos_v.max()) if pos_v.size else 0.0
    nmax = float(neg_v.max()) if neg_v.size else 0.0
    vmax = max(pmax, nmax)
    # Optical depth beyond which every product is below the noise: neglected (zero marker).
    tau_cut = math.log(max(vmax * att0, noise) / noise) if vmax * att0 > noise else 0.0
    span_b = max(1e-3, min(z * (dmax - dmin), tau_cut, MAX_RANGE_NATS))

    def span(vals: Floats, vm: float) -> float:
        if vals.size == 0 or vm * att0 <= noise:
            return 0.0
        lo = max(float(vals.min()), noise / max(att0, 1e-300))
        return max(1e-3, min(math.log(vm / lo), math.log(vm * att0 / noise), MAX_RANGE_NATS))

    span_p, span_n = span(pos_v, pmax), span(neg_v, nmax)
    spans = (span_p + span_b if span_p else 0.0) + (span_n + span_b if span_n else 0.0)
    frac = dp.frac(LOG_FRAC)
    pos_top = min(dp.hi - 1, dp.zero_top(frac))
    usable = pos_top - (dp.lo + 1) - 8
    k = usable / max(spans, 1e-3)
    pos_bottom = pos_top - int(math.ceil(k * (span_p + span_b))) - 2 if span_p else pos_top
    neg_top = pos_bottom - 2
    m = float(dp.unit(frac))
    absv = np.abs(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = np.log(np.maximum(absv, 1e-300) / max(pmax, 1e-300))
        ln_ = np.log(np.maximum(absv, 1e-300) / max(nmax, 1e-300))
    a_pos = m * (pos_top + k * np.maximum(lp, -span_p))
    a_neg = m * (neg_top + k * np.maximum(ln_, -span_n))
    a = np.where(v > 0, a_pos, a_neg)
    small = (absv * att0 <= noise) | ((v > 0) & (span_p == 0)) | ((v < 0) & (span_n == 0))
    a = np.where(small | (v == 0), dp.lut_min, a)
    a = np.where(ka == SKY, dp.lut_max, a)
    b = np.where(tau > span_b + 1e-12, dp.lut_min, m * (-k * np.minimum(tau, span_b)))
    b = np.where(kb == SKY, 0.0, b)
    layout = HazeLayout(
        k, pos_top, pmax * att0, neg_top, nmax * att0, pos_bottom, dp.shift(frac), dp.lo
    )
    return dp.to_lut(a), dp.to_lut(b), layout


# ------------------------------------------------------------------ tables (one bank)

TABLE_BASE = 0  # level of code 0: codes 0..255 give 0..255, far from both guards


def table_luts(dp: Datapath, ka: Kinds) -> tuple[I16, I16, int]:
    """Input LUTs that send each code of one bank to its own level, and the ALU shift.

    ``r = TABLE_BASE + code`` (path B holds 0), and the code of kind ``SKY`` holds
    ``lut_max``, which saturates to ``hi`` (the sky entry of the output LUTs); the
    output LUTs then hold any function of the code, exactly (``table_index``).
    """
    frac = dp.frac(0)
    a = dp.unit(frac) * (np.arange(len(ka), dtype=np.float64) + TABLE_BASE)
    a = np.where(ka == SKY, dp.lut_max, a)
    return dp.to_lut(a), np.zeros(len(ka), dtype=np.int16), dp.shift(frac)


def table_index(dp: Datapath, code: npt.ArrayLike) -> Ints:
    """Output LUT entry (``r - lo``) of each code under ``table_luts``."""
    out: Ints = np.asarray(code, dtype=np.int64) + TABLE_BASE - dp.lo
    return out


# ------------------------------------------------------------------ 8-bit intermediates


@dataclass(frozen=True)
class IntermediateCode:
    """An 8-bit code of a radiance-like value ``x`` in ``[0, xmax]`` between two evaluations.

    Codes ``0..254`` are ``xmax * (q / 254) ** gamma`` (the display's gamma, so the code
    steps are even in displayed levels); code 255 is the sky.
    """

    xmax: float
    gamma: float = 1.0
    SKY_CODE = 255

    def encode(self, x: npt.ArrayLike) -> U8:
        if self.xmax <= 0:
            return np.zeros(np.shape(x), dtype=np.uint8)
        u = np.clip(np.asarray(x, dtype=np.float64) / self.xmax, 0.0, 1.0)
        return to_uint8(254.0 * u ** (1.0 / self.gamma))

    def decode(self) -> tuple[Floats, Kinds]:
        """(value, kind) of each of the 256 codes."""
        q = np.arange(256, dtype=np.float64)
        val = self.xmax * np.clip(q / 254.0, 0.0, 1.0) ** self.gamma
        kind = np.zeros(256, dtype=np.int8)
        kind[self.SKY_CODE] = SKY
        val[self.SKY_CODE] = 0.0
        return val, kind


def partial_quantizer(
    dp: Datapath, r: Ints, weights: Floats, values: Floats, sky: bool = False
) -> tuple[U8, Floats, Kinds]:
    """An 8-bit quantiser of the reachable levels ``r`` (weighted by pixel counts).

    Bins follow the density to the power 1/3 (the high-resolution optimum for the mean
    squared error) and each code decodes to the pixel-weighted mean of the exact ``values``
    that fall in it, so the partial sum of the ``linear3`` cascade loses as little as 8 bits
    allow.  ``sky``: code 255 is kept for the sky (the highest level), the terrain gets
    0..254 (see ``Datapath.partial_has_sky``).

    Returns
    -------
    code_of_r : ndarray uint8 (entries,)
        Code for every level (indexed ``r - lo``).
    decoded : ndarray float (256,)
        Value each code stands for.
    kinds : ndarray int8 (256,)
        Kind of each code (``SKY`` for the sky's).
    """
    n = dp.entries
    ncodes = 255 if sky else 256
    kinds = np.zeros(256, dtype=np.int8)
    if sky:
        kinds[255] = SKY
    idx = np.asarray(r, dtype=np.int64) - dp.lo
    w = np.asarray(weights, dtype=np.float64)
    hist = np.bincount(idx, weights=w, minlength=n)
    # Density^(1/3) for the mean error, plus a uniform floor over the reachable span so the
    # rare tails keep bins no wider than ~1/(256 (1 - share)) of the span (bounds the max).
    g = np.cbrt(hist)
    support = np.flatnonzero(hist > 0)
    if support.size:
        span = np.zeros(n)
        span[support[0] : support[-1] + 1] = 1.0
        g = (1.0 - UNIFORM_SHARE) * g / max(g.sum(), 1e-300) + UNIFORM_SHARE * span / span.sum()
    total = g.sum()
    if total <= 0:
        code = np.zeros(n, dtype=np.uint8)
        if sky:
            code[-1] = 255
        return code, np.zeros(256), kinds
    c = (np.cumsum(g) - 0.5 * g) / total
    code = np.clip(np.floor(c * ncodes), 0, ncodes - 1).astype(np.uint8)
    if sky:
        code[-1] = 255
    pix_code = code[idx]
    num = np.bincount(pix_code, weights=w * values, minlength=256)
    den = np.bincount(pix_code, weights=w, minlength=256)
    decoded = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)  # unreached: unused
    return code, decoded, kinds
