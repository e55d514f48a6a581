"""Fixed-point look-up tables for the three kinds of processor evaluation the compiler uses.

Every evaluation computes ``r = sat13((A[a] + B[b]) >> shift)`` (SPEC section 1) and its
output LUTs map ``r`` to 8 bits.  The ALU range ``[alu_min, alu_max]`` is laid out the same
way for every kind so guards never collide with data:

- ``alu_max`` (4095) is reserved for **sky** (and the frame outside the scene): the sky code
  of path A holds ``lut_max`` and the sky code of path B holds 0, so the sum saturates there;
- ``alu_min`` (-4096) is reserved for **zero** in the log domain (a shading ``max(0, S.N)``
  of 0, an albedo of 0, a haze product below the 8-bit noise): ``lut_min`` on either path
  saturates there whatever the other path holds, so ``exp`` of it is exactly 0;
- everything between is data, scaled so that the *reachable* values fill it.

Kinds (``Linear``: sums for Lambert shading, equation (3) being linear in N before its clamp;
``Log``: products as ``exp(log a + log b)``; ``Haze``: equation (4) with the sign of
``I' - I00`` coded into two disjoint ranges of the ALU, so one processor does it; ``Table``:
one bank's code straight to the output LUTs, for a function of that code alone).
All builders are vectorised NumPy over the 256 (or 65536) codes; none loops over pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ALU_MIN", "ALU_MAX", "LUT_MIN", "LUT_MAX", "SHADE_SCALE", "SKY", "ZERO",
    "Layout", "LinearLayout", "LogLayout", "HazeLayout",
    "linear_luts", "log_luts", "haze_luts", "table_luts", "table_index", "IntermediateCode",
    "partial_quantizer",
    "to_int16", "to_uint8",
]

ALU_MIN, ALU_MAX = -4096, 4095  # 13-bit ALU (profile.alu_min / alu_max)
LUT_MIN, LUT_MAX = -32768, 32767  # int16 input LUT entries
# Shading S.N in [0, 1] spans the whole ALU: r = SHADE_SCALE * S.N + SHADE_OFFSET, fixed (not
# fitted to the sun) so the output LUTs of a constant albedo never change with the sun; 1 %
# headroom for linear3, whose quantised components may sum a little above 1.
SHADE_SCALE = 8100
SHADE_OFFSET = ALU_MIN + 1  # S.N = 0 at -4095; S.N < 0 saturates to alu_min, also black
LINEAR_LIMIT = 16000  # |entries| of a linear LUT: a sky entry (32767) still saturates
LOG_SHIFT = 2  # log/haze kinds: input LUTs carry 2 more bits than the ALU result
NORMAL, SKY, ZERO = 0, 1, 2  # per-code kinds of an input table
MAX_RANGE_NATS = 9.0  # below e^-9 of the brightest value a product is neglected (< 0.03 DN)
UNIFORM_SHARE = 0.5  # partial_quantizer: share of the bins spread uniformly over the span


def to_int16(x: np.ndarray) -> np.ndarray:
    """Round and clip to int16 (clipping first: never wrap around)."""
    return np.clip(np.rint(np.nan_to_num(x, nan=0.0)), LUT_MIN, LUT_MAX).astype(np.int16)


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Round and clip to uint8 (clipping first: never wrap around)."""
    return np.clip(np.rint(np.nan_to_num(x, nan=0.0)), 0, 255).astype(np.uint8)


def alu_values() -> np.ndarray:
    """Every ALU result, ``alu_min .. alu_max`` (the output LUT's index minus 4096)."""
    return np.arange(ALU_MIN, ALU_MAX + 1, dtype=np.int64)


class Layout:
    """What an ALU result stands for: ``value(r)`` (float, 0 for the zero marker)."""

    shift: int = 0

    def value(self, r: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


# ------------------------------------------------------------------ linear (shading)


@dataclass(frozen=True)
class LinearLayout(Layout):
    """``r = scale * (a + b) + offset``: a sum, clipped to the data range by the builder."""

    scale: float
    offset: float = 0.0
    shift: int = 0

    def value(self, r: np.ndarray) -> np.ndarray:
        return (np.asarray(r, dtype=np.float64) - self.offset) / self.scale


def linear_luts(va: np.ndarray, ka: np.ndarray, vb: np.ndarray, kb: np.ndarray,
                scale: float, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, LinearLayout]:
    """Input LUTs of a sum ``scale * (va + vb) + offset`` with the sky guard.

    Parameters
    ----------
    va, vb : ndarray of float
        Value of each code on path A and B.
    ka, kb : ndarray of int8
        Kind of each code (``NORMAL`` or ``SKY``); a sky code holds ``lut_max`` on the path
        that carries it, which saturates to ``alu_max`` for any value the other path holds
        (every other entry is clipped to ``LINEAR_LIMIT``).
    scale, offset : float
        ALU units per unit of value, and where 0 lies (path B carries the offset); the
        caller keeps the reachable sums inside ``[alu_min + 1, alu_max - 1]``.
    """
    lim = LINEAR_LIMIT
    a = np.clip(va * scale, -lim, lim)
    b = np.clip(vb * scale + offset, -lim, lim)
    a = np.where(ka == SKY, LUT_MAX, a)
    b = np.where(kb == SKY, LUT_MAX, b)
    return to_int16(a), to_int16(b), LinearLayout(scale, offset)


# ------------------------------------------------------------------ log (products)


@dataclass(frozen=True)
class LogLayout(Layout):
    """``r = top + K (ln x - ln xmax)``: a product in the log domain (``alu_min`` = 0)."""

    k: float
    xmax: float
    top: int = ALU_MAX - 1
    shift: int = LOG_SHIFT

    def value(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        # r is a floor of (A + B) / 2**shift: the centre of its bin is r + 0.5 (below top).
        centre = np.minimum(r + 0.5, self.top)
        v = self.xmax * np.exp((centre - self.top) / self.k)
        return np.where(r <= ALU_MIN, 0.0, v)


def _log_span(x: np.ndarray, reach: np.ndarray) -> tuple[float, float]:
    """(max, ln(max/min)) of the positive reachable values (a tiny span if none)."""
    pos = x[reach & (x > 0)]
    if pos.size == 0:
        return 1.0, 1e-3
    hi, lo = float(pos.max()), float(pos.min())
    return hi, min(MAX_RANGE_NATS, max(1e-3, math.log(hi / lo)))


def log_luts(xa: np.ndarray, ka: np.ndarray, ra: np.ndarray, xb: np.ndarray, kb: np.ndarray,
             rb: np.ndarray) -> tuple[np.ndarray, np.ndarray, LogLayout]:
    """Input LUTs of a product ``xa * xb`` (both >= 0) as ``exp(log xa + log xb)``.

    The logarithm's argument is guarded: a code whose value is <= 0 (shading in shadow, albedo
    0) holds ``lut_min``, which saturates the sum to ``alu_min``, decoded as exactly 0.  The
    scale fills the ALU with the reachable dynamic range (``ra``, ``rb``: reachable codes).
    """
    amax, xa_span = _log_span(xa, ra)
    bmax, xb_span = _log_span(xb, rb)
    top = ALU_MAX - 1
    # Data occupies [top - K (spanA + spanB) - 2, top], which must stay above alu_min.
    k = (top - (ALU_MIN + 1) - 4) / (xa_span + xb_span)
    m = float(1 << LOG_SHIFT)
    with np.errstate(divide="ignore", invalid="ignore"):
        la = np.maximum(np.log(np.maximum(xa, 1e-300) / amax), -xa_span)
        lb = np.maximum(np.log(np.maximum(xb, 1e-300) / bmax), -xb_span)
    a = m * (top + k * la)
    b = m * (k * lb)
    a = np.where(xa > 0, a, LUT_MIN)
    b = np.where(xb > 0, b, LUT_MIN)
    a = np.where(ka == SKY, LUT_MAX, a)
    b = np.where(kb == SKY, 0.0, b)
    return to_int16(a), to_int16(b), LogLayout(k, amax * bmax, top)


# ------------------------------------------------------------------ haze (equation 4)


@dataclass(frozen=True)
class HazeLayout(Layout):
    """Signed product ``v * exp(-Z (D - dmin))`` with the sign in two disjoint ALU ranges.

    Positive ``v`` occupy ``[pos_bottom, pos_top]``, negative ``v`` ``[neg_bottom, neg_top]``
    below them; ``alu_min`` is a product below the noise (decoded 0: the pixel shows the
    horizon radiance), ``alu_max`` the sky.
    """

    k: float
    pos_top: int
    pos_max: float  # |v| at pos_top (includes exp(-Z dmin))
    neg_top: int
    neg_max: float
    pos_bottom: int
    shift: int = LOG_SHIFT

    def value(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        pos = r >= self.pos_bottom
        top = np.where(pos, self.pos_top, self.neg_top)
        vmax = np.where(pos, self.pos_max, -self.neg_max)
        centre = np.minimum(r + 0.5, top)
        v = vmax * np.exp((centre - top) / self.k)
        return np.where(r <= ALU_MIN, 0.0, v)


def haze_luts(v: np.ndarray, ka: np.ndarray, ra: np.ndarray, depth: np.ndarray,
              kb: np.ndarray, rb: np.ndarray, z: float,
              noise: float = 1e-4) -> tuple[np.ndarray, np.ndarray, HazeLayout]:
    """Input LUTs of ``v * t`` with ``t = exp(-z D)``, for equation (4) ``I00 + (I' - I00) t``.

    Parameters
    ----------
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

    def span(vals: np.ndarray, vm: float) -> float:
        if vals.size == 0 or vm * att0 <= noise:
            return 0.0
        lo = max(float(vals.min()), noise / max(att0, 1e-300))
        return max(1e-3, min(math.log(vm / lo), math.log(vm * att0 / noise), MAX_RANGE_NATS))

    span_p, span_n = span(pos_v, pmax), span(neg_v, nmax)
    spans = (span_p + span_b if span_p else 0.0) + (span_n + span_b if span_n else 0.0)
    usable = (ALU_MAX - 1) - (ALU_MIN + 1) - 8
    k = usable / max(spans, 1e-3)
    pos_top = ALU_MAX - 1
    pos_bottom = pos_top - int(math.ceil(k * (span_p + span_b))) - 2 if span_p else pos_top
    neg_top = pos_bottom - 2
    m = float(1 << LOG_SHIFT)
    absv = np.abs(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = np.log(np.maximum(absv, 1e-300) / max(pmax, 1e-300))
        ln_ = np.log(np.maximum(absv, 1e-300) / max(nmax, 1e-300))
    a_pos = m * (pos_top + k * np.maximum(lp, -span_p))
    a_neg = m * (neg_top + k * np.maximum(ln_, -span_n))
    a = np.where(v > 0, a_pos, a_neg)
    small = (absv * att0 <= noise) | ((v > 0) & (span_p == 0)) | ((v < 0) & (span_n == 0))
    a = np.where(small | (v == 0), LUT_MIN, a)
    a = np.where(ka == SKY, LUT_MAX, a)
    b = np.where(tau > span_b + 1e-12, LUT_MIN, m * (-k * np.minimum(tau, span_b)))
    b = np.where(kb == SKY, 0.0, b)
    layout = HazeLayout(k, pos_top, pmax * att0, neg_top, nmax * att0, pos_bottom)
    return to_int16(a), to_int16(b), layout


# ------------------------------------------------------------------ tables (one bank)

TABLE_BASE = 0  # ALU result of code 0: codes 0..255 give 0..255, far from both guards


def table_luts(ka: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Input LUTs that send each code of one bank to its own ALU result.

    ``r = TABLE_BASE + code`` (path B holds 0), and the code of kind ``SKY`` holds
    ``lut_max``, which saturates to ``alu_max`` (the sky entry of the output LUTs); the
    output LUTs then hold any function of the code, exactly (``table_index``).
    """
    a = np.arange(len(ka), dtype=np.float64) + TABLE_BASE
    a = np.where(ka == SKY, LUT_MAX, a)
    return to_int16(a), np.zeros(len(ka), dtype=np.int16)


def table_index(code: np.ndarray) -> np.ndarray:
    """Output LUT index (``r - alu_min``) of each code under ``table_luts``."""
    return np.asarray(code, dtype=np.int64) + TABLE_BASE - ALU_MIN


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

    def encode(self, x: np.ndarray) -> np.ndarray:
        if self.xmax <= 0:
            return np.zeros(np.shape(x), dtype=np.uint8)
        u = np.clip(np.asarray(x, dtype=np.float64) / self.xmax, 0.0, 1.0)
        return to_uint8(254.0 * u ** (1.0 / self.gamma))

    def decode(self) -> tuple[np.ndarray, np.ndarray]:
        """(value, kind) of each of the 256 codes."""
        q = np.arange(256, dtype=np.float64)
        val = self.xmax * np.clip(q / 254.0, 0.0, 1.0) ** self.gamma
        kind = np.zeros(256, dtype=np.int8)
        kind[self.SKY_CODE] = SKY
        val[self.SKY_CODE] = 0.0
        return val, kind


def partial_quantizer(r: np.ndarray, weights: np.ndarray,
                      values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An 8-bit quantiser of the reachable ALU results ``r`` (weighted by pixel counts).

    Bins follow the density to the power 1/3 (the high-resolution optimum for the mean
    squared error) and each code decodes to the pixel-weighted mean of the exact ``values``
    that fall in it, so the partial sum of the ``linear3`` cascade loses as little as 8 bits
    allow.

    Returns
    -------
    code_of_r : ndarray uint8 (8192,)
        Code for every ALU result (indexed ``r - alu_min``).
    decoded : ndarray float (256,)
        Value each code stands for.
    """
    n = ALU_MAX - ALU_MIN + 1
    idx = np.asarray(r, dtype=np.int64) - ALU_MIN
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
        return code, np.zeros(256)
    c = (np.cumsum(g) - 0.5 * g) / total
    code = np.clip(np.floor(c * 256.0), 0, 255).astype(np.uint8)
    pix_code = code[idx]
    num = np.bincount(pix_code, weights=w * values, minlength=256)
    den = np.bincount(pix_code, weights=w, minlength=256)
    decoded = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)  # unreached: unused
    return code, decoded
