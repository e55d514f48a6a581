"""How scene attributes are quantised into 8-bit memory banks, and how to decode them.

Every coding records what is needed to decode it (``to_json`` / :func:`coding_from_json`)
and gives the compiler the decoded value of every code:

- orientation on one bank (``paper44``, ``palette``): ``normals() -> (256, 3)`` unit normals;
- orientation on a bank pair (``pair88``): ``normals() -> (65536, 3)``, index ``256 hi + lo``;
- one normal component per bank (``linear3``: banks ``nx``, ``ny``, ``nz``), albedo per
  channel, depth: ``values() -> (256,)``.

An *orientation coding* (:class:`OrientationCoding`) is fitted to a scene's normals
(``fit``), writes its banks (``encode``) and names the per-bank codings the bundle stores
(``bank_codings``); its :class:`OrientationKind` says which banks hold the normal, which is
all the compiler needs to know of it to plan. Uniform codings are cell-centred: code ``k`` covers
``[lo + k step, lo + (k + 1) step)`` and decodes to the cell centre, i.e. the nearest level.

Ranges are robust to outliers. One 5000 m cliff or spike in a smooth DEM puts a few normals
a hundred times steeper than the rest; spanning the uniform range over them leaves the whole
scene a handful of levels (paper44 at 30-180 DN RMS, pair88 50 DN). So the uniform codings
(slope grids, linear3's components) span the *bulk* of the values (inside ``OUTLIER_FENCE``
interquartile ranges of the quartiles) and give the outliers codes of their own: a slope
grid its last row of ``p`` codes, a palette of normals fitted to the outliers; a component
its last :data:`OUTLIER_CODES` codes, values fitted to its outliers. Clipping the outliers
instead would show a cliff face lit as a gentle slope, tens of DN off on every cliff pixel.
A fit keeps the plain full-range coding when that predicts the smaller shading error
(:func:`predicted_shade_rms`), so ordinary scenes (Jacksboro) code exactly as before.

Speed (a 4096^2 scene in a few tenths of a second): a fit's ranges and the codes are
computed over blocks of :data:`BLOCK_NORMALS` normals with reused scratch, split between
two threads (``station.scene.parallel``), so no temporary the size of the scene is made.
The fences' quartiles come from an evenly spread sample and whether any value lies beyond
them from the ranges alone, so a scene without outliers is read once to fit and once to
encode; only one with outliers takes a second pass to split them off. The codes are those
of the whole-array formulas, bit for bit.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from station.errors import SceneError
from station.scene.palette import assign, fit_codebook, normal_histogram
from station.scene.parallel import in_threads
from station.scene.quantise import (
    padded_bounds,
    padded_range,
    uniform_centres,
    uniform_codes,
    uniform_codes_into,
)

__all__ = [
    "BankCoding",
    "OrientationKind",
    "OrientationCoding",
    "Paper44Coding",
    "PaletteCoding",
    "ComponentCoding",
    "Linear3Coding",
    "Pair88Coding",
    "AlbedoCoding",
    "DepthCoding",
    "ORIENTATION_CODINGS",
    "ERROR_BOUND_DN",
    "coding_from_json",
    "fit_orientation",
    "OUTLIER_FENCE",
    "OUTLIER_CODES",
    "predicted_shade_rms",
]

_FIT_SAMPLES = 1 << 21  # the palette is fitted on at most this many normals
_QUARTILE_SAMPLES = 1 << 20  # values the outlier fences' quartiles are taken from
#: Normals per block of the passes over a whole scene (fits' ranges, encoding): the
#: block's float64 scratch (512 KiB an array) stays in the cache, and no temporary the
#: size of the scene is made.
BLOCK_NORMALS = 1 << 16
#: A value further than this many interquartile ranges beyond its quartile is an outlier.
OUTLIER_FENCE = 6.0
#: Codes a component of linear3 gives its outliers, when it has any.
OUTLIER_CODES = 16
_PREDICT_PIXELS = 1 << 14  # terrain pixels a fit's choice samples (evenly spread)
_OUTLIER_SAMPLES = 1 << 15  # outliers their codes are fitted to, at most (evenly spread)
#: Suns (azimuth, elevation) over which a fit's choice predicts the shading error.
_PREDICT_SUNS = tuple((float(az), float(el)) for az in range(0, 360, 45) for el in (20, 50, 80))


def _bulk(values: np.ndarray) -> np.ndarray:
    """True for the values inside the outlier fences (all of them when there are none)."""
    if values.size < 8:
        return np.ones(values.shape, dtype=bool)
    lo, hi = _fences(_spread_sample(values, _QUARTILE_SAMPLES))
    out: np.ndarray = (values >= lo) & (values <= hi)
    return out


def _fences(sample: np.ndarray) -> tuple[np.floating[Any], np.floating[Any]]:
    """The outlier fences of values whose evenly spread sample is ``sample``: the
    quartiles (of the sample) minus and plus ``OUTLIER_FENCE`` interquartile ranges."""
    q1, q3 = np.percentile(sample, [25.0, 75.0])
    iqr = max(float(q3 - q1), 1e-12 * max(1.0, abs(float(q1)), abs(float(q3))))
    return q1 - OUTLIER_FENCE * iqr, q3 + OUTLIER_FENCE * iqr


def _no_outliers(
    count: int, fences: tuple[np.floating[Any], np.floating[Any]], lo: float, hi: float
) -> bool:
    """Whether :func:`_bulk` of ``count`` values ranging ``lo .. hi`` (``fences``: those
    of their evenly spread sample) is all True, found from the range alone."""
    return count < 8 or bool(lo >= fences[0] and hi <= fences[1])


def _terrain_sample(normals: np.ndarray, mask: np.ndarray, count: int) -> np.ndarray:
    """``_spread_sample(_masked(normals, mask), count)`` without gathering every terrain
    normal first."""
    flat = normals.reshape(-1, normals.shape[-1])
    m = np.asarray(mask, dtype=bool).reshape(-1)
    if m.all():
        return _spread_sample(flat, count)
    out: np.ndarray = flat[_spread_sample(np.flatnonzero(m), count)]
    return out


Parts = Callable[[np.ndarray], Sequence[np.ndarray]]


def _block_ranges(
    normals: np.ndarray, mask: np.ndarray, make_parts: Callable[[], Parts]
) -> tuple[list[tuple[float, float]], int]:
    """The (min, max) over the terrain pixels of each array ``parts`` makes of a block of
    normals (B, 3), found block by block (``make_parts()``: a ``parts`` with its own
    scratch, one per thread), and the number of terrain pixels; the ranges are
    (inf, -inf) when there are none. Min and max are exact, so the threads' share does
    not change them."""
    flat = normals.reshape(-1, normals.shape[-1])
    m = np.asarray(mask, dtype=bool).reshape(-1)
    every = bool(m.all())
    found: list[list[list[float]]] = []

    def blocks(span: tuple[int, int]) -> None:
        parts = make_parts()
        ranges: list[list[float]] = []
        for b in range(*span):
            start = b * BLOCK_NORMALS
            sel = None if every else m[start : start + BLOCK_NORMALS]
            if sel is not None and not sel.any():
                continue
            values = parts(flat[start : start + BLOCK_NORMALS])
            if not ranges:
                ranges = [[math.inf, -math.inf] for _ in values]
            for r, v in zip(ranges, values, strict=True):
                if sel is None:
                    r[0] = min(r[0], float(v.min()))
                    r[1] = max(r[1], float(v.max()))
                else:
                    r[0] = min(r[0], float(v.min(initial=math.inf, where=sel)))
                    r[1] = max(r[1], float(v.max(initial=-math.inf, where=sel)))
        if ranges:
            found.append(ranges)  # list.append is atomic

    in_threads(blocks, -(-len(flat) // BLOCK_NORMALS), flat.size)
    count = len(flat) if every else int(np.count_nonzero(m))
    if not found:
        return [], count
    merged = [
        (min(f[k][0] for f in found), max(f[k][1] for f in found)) for k in range(len(found[0]))
    ]
    return merged, count


def _split(
    normals: np.ndarray,
    mask: np.ndarray,
    parts: Callable[[np.ndarray], Sequence[np.ndarray]],
    fences: Sequence[tuple[np.floating[Any], np.floating[Any]]],
) -> tuple[list[tuple[float, float]], int, np.ndarray]:
    """The terrain normals split, block by block, into the bulk (every array ``parts``
    makes of a block inside its ``fences``) and the outliers: the (min, max) of each part
    over the bulk, the bulk's size and the outlier normals (M, 3), in pixel order."""
    flat = normals.reshape(-1, normals.shape[-1])
    m = np.asarray(mask, dtype=bool).reshape(-1)
    every = bool(m.all())
    ranges = [[math.inf, -math.inf] for _ in fences]
    bulk_count = 0
    odd: list[np.ndarray] = []
    for start in range(0, len(flat), BLOCK_NORMALS):
        block = flat[start : start + BLOCK_NORMALS]
        values = parts(block)
        if not every:
            sel = m[start : start + BLOCK_NORMALS]
            block = block[sel]
            values = [v[sel] for v in values]
        inside = np.ones(len(block), dtype=bool)
        for v, (lo, hi) in zip(values, fences, strict=True):
            inside &= (v >= lo) & (v <= hi)
        n_inside = int(np.count_nonzero(inside))
        bulk_count += n_inside
        if n_inside < len(block):
            odd.append(block[~inside])
        if n_inside:
            for r, v in zip(ranges, values, strict=True):
                r[0] = min(r[0], float(v.min(initial=math.inf, where=inside)))
                r[1] = max(r[1], float(v.max(initial=-math.inf, where=inside)))
    outliers = np.concatenate(odd) if odd else np.zeros((0, flat.shape[1]))
    return [(r[0], r[1]) for r in ranges], bulk_count, outliers


def _padded(lo: float, hi: float, count: int) -> tuple[float, float]:
    """``padded_range`` of ``count`` values ranging ``lo .. hi``."""
    return padded_bounds(lo, hi) if count else (-1.0, 1.0)


Fill = Callable[[np.ndarray, list[np.ndarray]], None]


def _encode_blocks(
    normals: np.ndarray, banks: int, make_fill: Callable[[], Fill]
) -> list[np.ndarray]:
    """``banks`` uint8 arrays (the normals' shape but the last axis), which
    ``fill(block, outs)`` writes a block of normals (B, 3) at a time (``outs``: the
    block's slice of each; ``make_fill()``: a ``fill`` with its own scratch, one per
    thread)."""
    flat = normals.reshape(-1, normals.shape[-1])
    outs = [np.empty(len(flat), dtype=np.uint8) for _ in range(banks)]

    def blocks(span: tuple[int, int]) -> None:
        fill = make_fill()
        for b in range(*span):
            block = flat[b * BLOCK_NORMALS : (b + 1) * BLOCK_NORMALS]
            start = b * BLOCK_NORMALS
            fill(block, [o[start : start + len(block)] for o in outs])

    in_threads(blocks, -(-len(flat) // BLOCK_NORMALS), flat.size)
    return [o.reshape(normals.shape[:-1]) for o in outs]


def _spread_sample(values: np.ndarray, count: int = _FIT_SAMPLES) -> np.ndarray:
    return values if len(values) <= count else values[:: -(-len(values) // count)]


def _kmeans(points: np.ndarray, k: int, iterations: int = 12) -> np.ndarray:
    """``k`` centres of ``points`` (N, D), Lloyd from evenly spread samples (deterministic);
    fewer distinct points than ``k``: those points, the last repeated."""
    uniq = np.unique(points, axis=0)
    if len(uniq) <= k:
        return np.concatenate([uniq, np.repeat(uniq[-1:], k - len(uniq), axis=0)])
    order = np.argsort(uniq[:, 0], kind="stable")
    centres = uniq[order[np.linspace(0, len(uniq) - 1, k).astype(np.intp)]].astype(np.float64)
    pts = points
    for _ in range(iterations):
        d = ((pts[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1)
        nearest = np.argmin(d, axis=1)
        for j in np.unique(nearest):
            centres[j] = pts[nearest == j].mean(axis=0)
    return centres


def predicted_shade_rms(normals: np.ndarray, decoded: np.ndarray) -> float:
    """RMS (DN) of ``255 max(0, S.N)`` between true and decoded normals (N, 3) over the
    suns a fit chooses by."""
    s = np.stack([_sun(az, el) for az, el in _PREDICT_SUNS], axis=1)
    err = 255.0 * (np.maximum(0.0, normals @ s) - np.maximum(0.0, decoded @ s))
    return float(np.sqrt(np.mean(err * err))) if err.size else 0.0


def _sun(az: float, el: float) -> np.ndarray:
    a, e = math.radians(az), math.radians(el)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def _better(
    normals: np.ndarray, mask: np.ndarray, plain: OrientationCoding, robust: OrientationCoding
) -> OrientationCoding:
    """Of two fits, the one predicting the smaller shading error on a terrain sample."""
    n = _spread_sample(_masked(normals, mask), _PREDICT_PIXELS)[:, None, :]
    errors = [
        predicted_shade_rms(n[:, 0], c.decode(c.encode(n)).reshape(-1, 3)) for c in (plain, robust)
    ]
    return robust if errors[1] < errors[0] else plain


def _masked(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """values[mask] as (N, ...) without a copy when every pixel is terrain."""
    out: np.ndarray = (
        values.reshape((-1,) + values.shape[mask.ndim :]) if mask.all() else values[mask]
    )
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    out: np.ndarray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def _slopes(
    normals: np.ndarray, p: np.ndarray | None = None, q: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(p, q) = (nx/nz, ny/nz) = (-dz/dx, -dz/dy): the paper's N1, N2 (into ``p`` and
    ``q``, float64 of the normals' shape but the last axis, when given)."""
    shape = normals.shape[:-1]
    p = np.empty(shape) if p is None else p
    q = np.empty(shape) if q is None else q
    np.maximum(normals[..., 2], 1e-12, out=q)  # nz, kept off zero
    np.divide(normals[..., 0], q, out=p)
    np.divide(normals[..., 1], q, out=q)
    return p, q


# The block passes reuse scratch buffers of BLOCK_NORMALS values: a fresh 512 KiB array
# per block costs more in page faults than the arithmetic on it.


def _slope_parts() -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """``_slopes`` of a block of normals (B, 3), into scratch reused for the next block."""
    p, q = np.empty(BLOCK_NORMALS), np.empty(BLOCK_NORMALS)
    return lambda block: _slopes(block, p[: len(block)], q[: len(block)])


def _component_parts() -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The x, y and z components (3, B) of a block of normals (B, 3), each contiguous (a
    reduction over a strided component runs several times slower), into scratch."""
    buf = np.empty((3, BLOCK_NORMALS))

    def parts(block: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = buf[:, : len(block)]
        np.copyto(out, block.T)
        return out[0], out[1], out[2]

    return parts


def _component_part(i: int) -> Callable[[np.ndarray], tuple[np.ndarray]]:
    """Component ``i`` of a block of normals (B, 3), contiguous, into scratch."""
    buf = np.empty(BLOCK_NORMALS)

    def part(block: np.ndarray) -> tuple[np.ndarray]:
        out = buf[: len(block)]
        np.copyto(out, block[:, i])
        return (out,)

    return part


def _slope_ranges(
    normals: np.ndarray, mask: np.ndarray
) -> tuple[tuple[tuple[float, float], tuple[float, float]], int]:
    """((min, max) of p, (min, max) of q) over the terrain normals, block by block, and
    their number."""
    ranges, count = _block_ranges(normals, mask, _slope_parts)
    if not ranges:
        return ((math.inf, -math.inf), (math.inf, -math.inf)), count
    return (ranges[0], ranges[1]), count


def _pair(value: Any) -> tuple[float, float]:
    """A coding range: two finite floats ``lo < hi`` from a JSON list (ValueError otherwise)."""
    lo, hi = (float(v) for v in value)
    return _range(lo, hi)


def _range(lo: float, hi: float, what: str = "range") -> tuple[float, float]:
    """``(lo, hi)`` if both are finite and ``lo < hi`` (a degenerate range decodes to
    garbage); ValueError naming ``what`` otherwise."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"{what} [{lo}, {hi}] is not a finite interval with lo < hi")
    return (lo, hi)


class BankCoding(ABC):
    """The quantisation of one bank (or of a bank pair), with its decoded values."""

    kind: ClassVar[str]  # the manifest's "type" of this coding
    _registry: ClassVar[dict[str, type[BankCoding]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "kind" in cls.__dict__:
            BankCoding._registry[cls.kind] = cls

    @abstractmethod
    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable description (``{"type": ..., ...}``) that decodes the bank."""

    @classmethod
    @abstractmethod
    def from_json(cls, data: dict[str, Any]) -> BankCoding:
        """Rebuild from :meth:`to_json`'s output."""


def coding_from_json(data: dict[str, Any]) -> BankCoding:
    """The coding described by ``data`` (its ``type`` picks the class); SceneError if unknown."""
    kind = data.get("type") if isinstance(data, dict) else None
    try:
        cls = BankCoding._registry[data["type"]]
        return cls.from_json(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f"invalid {kind!r} bank coding in manifest: {exc}") from exc


class OrientationKind(enum.Enum):
    """Which banks hold a scene's normal; the ``value`` is the name reports print."""

    SINGLE = "single"  #: one bank ``orient`` (paper44, palette): a code per normal
    PAIR = "pair"  #: the bank pair ``n_hi``, ``n_lo`` (pair88): one 16-bit address
    LINEAR3 = "linear3"  #: ``nx``, ``ny``, ``nz``: one component per bank

    @property
    def banks(self) -> tuple[str, ...]:
        """The banks of this kind, in the order the coding writes them."""
        return _KIND_BANKS[self]

    @classmethod
    def of_banks(cls, banks: Iterable[str]) -> OrientationKind:
        """The kind a scene's bank names hold (SceneError if none).

        Read from the banks rather than from the manifest, so any bundle ever written
        (whatever its coding's name) is recognised by what it holds.
        """
        names = set(banks)
        for kind in cls:
            if set(kind.banks) <= names:
                return kind
        raise SceneError(f"scene has no orientation banks (banks: {', '.join(sorted(names))})")


_KIND_BANKS = {
    OrientationKind.SINGLE: ("orient",),
    OrientationKind.PAIR: ("n_hi", "n_lo"),
    OrientationKind.LINEAR3: ("nx", "ny", "nz"),
}


class OrientationCoding(BankCoding):
    """A coding of the unit normal onto one or more banks."""

    name: ClassVar[str]
    orientation_kind: ClassVar[OrientationKind]  #: which banks ``encode`` writes

    @classmethod
    @abstractmethod
    def fit(cls, normals: np.ndarray, mask: np.ndarray) -> OrientationCoding:
        """Fit to the normals (H, W, 3) of the terrain pixels (``mask``)."""

    @abstractmethod
    def encode(self, normals: np.ndarray) -> dict[str, np.ndarray]:
        """The banks (uint8, (H, W)) for normals (H, W, 3)."""

    @abstractmethod
    def decode(self, banks: dict[str, np.ndarray]) -> np.ndarray:
        """Decoded normals (H, W, 3) as the device sees them (linear3: not renormalised)."""

    @abstractmethod
    def bank_codings(self) -> dict[str, BankCoding]:
        """Per-bank codings for the bundle (bank name -> coding)."""


# ------------------------------------------------------------------ slope grids (paper44, pair88)


@dataclass(frozen=True)
class SlopeGridCoding(OrientationCoding):
    """N = (p, q, 1) normalised, ``p = -dz/dx`` and ``q = -dz/dy`` each uniform on ``levels``
    codes over the scene's own slope range; a code's normal is its cell centre's.

    The grid is addressed ``levels * i(p) + i(q)``; subclasses say which banks hold it.
    With ``outliers`` (``levels`` unit normals) the grid spans the bulk of the slopes on
    ``levels - 1`` codes of ``p``, and the last row of ``p`` codes holds the outliers' own
    normals (see the module docstring).
    """

    p_range: tuple[float, float]
    q_range: tuple[float, float]
    outliers: tuple[tuple[float, float, float], ...] = ()
    levels: ClassVar[int]

    def __post_init__(self) -> None:
        if self.outliers and len(self.outliers) != self.levels:
            raise ValueError(f"{len(self.outliers)} outlier normals, not {self.levels}")

    @classmethod
    def fit(cls, normals: np.ndarray, mask: np.ndarray) -> SlopeGridCoding:
        ((p_lo, p_hi), (q_lo, q_hi)), count = _slope_ranges(normals, mask)
        plain = cls(_padded(p_lo, p_hi, count), _padded(q_lo, q_hi, count))
        if count < 8:
            return plain
        fences = [_fences(v) for v in _slopes(_terrain_sample(normals, mask, _QUARTILE_SAMPLES))]
        if _no_outliers(count, fences[0], p_lo, p_hi) and _no_outliers(
            count, fences[1], q_lo, q_hi
        ):
            return plain  # found from the ranges: no second pass over the scene
        ((bp_lo, bp_hi), (bq_lo, bq_hi)), inside, odd = _split(
            normals, mask, _slope_parts(), fences
        )
        if inside in (0, count):
            return plain
        centres = _unit(_kmeans(_spread_sample(odd, _OUTLIER_SAMPLES), cls.levels))
        robust = cls(
            padded_bounds(bp_lo, bp_hi),
            padded_bounds(bq_lo, bq_hi),
            tuple((float(x), float(y), float(z)) for x, y, z in centres),
        )
        out = _better(normals, mask, plain, robust)
        assert isinstance(out, SlopeGridCoding)
        return out

    @property
    def _p_levels(self) -> int:
        return self.levels - 1 if self.outliers else self.levels

    def _codes(self, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(i(p), i(q)) uint8 of normals (..., 3), block by block."""

        def make_fill() -> Fill:
            slopes = _slope_parts()

            def fill(block: np.ndarray, outs: list[np.ndarray]) -> None:
                self._block_codes(block, outs[0], outs[1], slopes)

            return fill

        ip, iq = _encode_blocks(normals, 2, make_fill)
        return ip, iq

    def _block_codes(
        self,
        normals: np.ndarray,
        ip: np.ndarray,
        iq: np.ndarray,
        slopes: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """(i(p), i(q)) of a block of normals (B, 3) into ``ip``, ``iq`` (uint8, (B,));
        ``slopes``: :func:`_slope_parts` (its scratch)."""
        p, q = slopes(normals)
        uniform_codes_into(p, *self.p_range, self._p_levels, ip, p)
        uniform_codes_into(q, *self.q_range, self.levels, iq, q)
        if self.outliers:
            p, q = slopes(normals)
            (pl, ph), (ql, qh) = self.p_range, self.q_range
            odd = (p < pl) | (p > ph) | (q < ql) | (q > qh)
            if odd.any():
                n = normals[odd]
                table = self.normals()
                grid = np.sum(n * table[ip[odd].astype(np.intp) * self.levels + iq[odd]], axis=-1)
                own = n @ np.asarray(self.outliers).T
                j = np.argmax(own, axis=-1)
                take = own[np.arange(len(j)), j] > grid
                sel = np.flatnonzero(odd.ravel())[take]
                ip[sel] = self.levels - 1
                iq[sel] = j[take]

    def normals(self) -> np.ndarray:
        """(levels**2, 3) unit normal of each grid address ``levels * i(p) + i(q)``."""
        n, n_p = self.levels, self._p_levels
        pc = uniform_centres(*self.p_range, n_p)
        qc = uniform_centres(*self.q_range, n)
        p, q = np.repeat(pc, n), np.tile(qc, n_p)
        grid = _unit(np.stack([p, q, np.ones(n * n_p)], axis=-1))
        if not self.outliers:
            return grid
        return np.concatenate([grid, np.asarray(self.outliers, dtype=np.float64)])

    def _json(self, layout: str) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": self.kind,
            "p_range": list(self.p_range),
            "q_range": list(self.q_range),
            "layout": layout,
        }
        if self.outliers:
            out["outliers"] = [list(n) for n in self.outliers]
            out["layout"] = f"{layout}; i(p) = {self.levels - 1}: outlier normal i(q)"
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SlopeGridCoding:
        outliers = data.get("outliers") or ()
        if outliers:
            o = np.asarray(outliers, dtype=np.float64)
            if o.shape != (cls.levels, 3) or not (
                np.isfinite(o).all() and np.allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-3)
            ):
                raise ValueError(f"outliers must be {cls.levels} unit normals")
            outliers = tuple((float(x), float(y), float(z)) for x, y, z in o)
        return cls(_pair(data["p_range"]), _pair(data["q_range"]), outliers)


@dataclass(frozen=True)
class Paper44Coding(SlopeGridCoding):
    """The paper's coding (Figure 4): N1 = p and N2 = q on 4 bits each, one bank ``orient``
    holding ``16 i1 + i2``."""

    kind: ClassVar[str] = "paper44"
    name: ClassVar[str] = "paper44"
    orientation_kind: ClassVar[OrientationKind] = OrientationKind.SINGLE
    levels: ClassVar[int] = 16

    def encode(self, normals: np.ndarray) -> dict[str, np.ndarray]:
        def make_fill() -> Fill:
            slopes = _slope_parts()
            low = np.empty(BLOCK_NORMALS, dtype=np.uint8)

            def orient(block: np.ndarray, outs: list[np.ndarray]) -> None:
                i1, i2 = outs[0], low[: len(block)]
                self._block_codes(block, i1, i2, slopes)
                i1 *= 16
                i1 += i2

            return orient

        return {"orient": _encode_blocks(normals, 1, make_fill)[0]}

    def decode(self, banks: dict[str, np.ndarray]) -> np.ndarray:
        out: np.ndarray = self.normals()[banks["orient"]]
        return out

    def bank_codings(self) -> dict[str, BankCoding]:
        return {"orient": self}

    def to_json(self) -> dict[str, Any]:
        return self._json("16*i(p)+i(q), cell centres, p=-dz/dx, q=-dz/dy")


@dataclass(frozen=True)
class Pair88Coding(SlopeGridCoding):
    """The normal on a bank pair for the extended profile: ``n_hi`` holds the 8-bit code of
    p, ``n_lo`` that of q; the pair addresses ``256 hi + lo``."""

    kind: ClassVar[str] = "pair88"
    name: ClassVar[str] = "pair88"
    orientation_kind: ClassVar[OrientationKind] = OrientationKind.PAIR
    levels: ClassVar[int] = 256

    def encode(self, normals: np.ndarray) -> dict[str, np.ndarray]:
        hi, lo = self._codes(normals)
        return {"n_hi": hi, "n_lo": lo}

    def decode(self, banks: dict[str, np.ndarray]) -> np.ndarray:
        idx = banks["n_hi"].astype(np.intp) * 256 + banks["n_lo"]
        out: np.ndarray = self.normals()[idx]
        return out

    def bank_codings(self) -> dict[str, BankCoding]:
        return {"n_hi": self, "n_lo": self}

    def to_json(self) -> dict[str, Any]:
        return self._json("256*hi+lo, hi=i(p), lo=i(q), cell centres")


# ------------------------------------------------------------------ palette


@dataclass(frozen=True, eq=False)
class PaletteCoding(OrientationCoding):
    """A scene-specific codebook of 256 unit normals on one bank ``orient``.

    Chosen to minimise shading error over all sun directions: for a sun uniform on the upper
    hemisphere the mean Lambert error ``|S.(N - N')|`` is proportional to ``|N - N'|``, i.e.
    to the angle between the normals, so the codebook minimises the pixel-weighted angular
    error (spherical k-means), with its worst angle bounded by that of the paper's 4+4
    coding of the same scene (see :mod:`station.scene.palette`). For speed the normals are
    first binned on a fine (nx, ny) histogram (bin sums, so centroids are exact), Lloyd runs
    on the occupied bins, and each pixel is then assigned exactly to its nearest codeword
    (largest dot product).
    """

    codebook: np.ndarray  # (256, 3) unit normals
    kind: ClassVar[str] = "palette"
    name: ClassVar[str] = "palette"
    orientation_kind: ClassVar[OrientationKind] = OrientationKind.SINGLE

    @classmethod
    def fit(
        cls,
        normals: np.ndarray,
        mask: np.ndarray,
        *,
        bins: int = 128,
        max_angle_deg: float | None = None,
        seed: int = 0,
    ) -> PaletteCoding:
        """Fit the codebook to the terrain normals.

        ``max_angle_deg``: the largest angular error aimed at (default: 0.9x the paper44
        coding's maximum on the same scene's normal bins, so the palette is no worse than
        the paper's coding at its worst; the 10% margin covers the bins' own spread).
        """
        # A regular subsample holds the same distribution.
        n = np.ascontiguousarray(_terrain_sample(normals, mask, _FIT_SAMPLES))
        if len(n) == 0:
            return cls(np.tile([0.0, 0.0, 1.0], (256, 1)))
        reps, weights, _ = normal_histogram(n, bins)
        if max_angle_deg is None:  # the paper's own coding over the whole slope range
            ((p_lo, p_hi), (q_lo, q_hi)), count = _slope_ranges(normals, mask)
            p44 = Paper44Coding(_padded(p_lo, p_hi, count), _padded(q_lo, q_hi, count))
            dec = p44.normals()[p44.encode(reps)["orient"]]
            cos = np.clip(np.sum(dec * reps, axis=1), -1.0, 1.0)
            limit = 0.9 * float(np.arccos(cos).max())
        else:
            limit = math.radians(max_angle_deg)
        codebook = fit_codebook(reps, weights, 256, max_angle=limit, seed=seed)
        return cls(np.ascontiguousarray(codebook))

    def encode(self, normals: np.ndarray) -> dict[str, np.ndarray]:
        flat = normals.reshape(-1, 3)
        codes = assign(flat, self.codebook, dtype=np.uint8)
        return {"orient": codes.reshape(normals.shape[:-1])}

    def normals(self) -> np.ndarray:
        """(256, 3) the codebook's unit normals."""
        return self.codebook.copy()

    def decode(self, banks: dict[str, np.ndarray]) -> np.ndarray:
        out: np.ndarray = self.codebook[banks["orient"]]
        return out

    def bank_codings(self) -> dict[str, BankCoding]:
        return {"orient": self}

    def to_json(self) -> dict[str, Any]:
        return {"type": self.kind, "codebook": self.codebook.tolist()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> PaletteCoding:
        cb = np.asarray(data["codebook"], dtype=np.float64)
        if cb.shape != (256, 3):
            raise ValueError(f"palette codebook must be (256, 3), got {cb.shape}")
        if not (np.isfinite(cb).all() and np.allclose(np.linalg.norm(cb, axis=1), 1.0, atol=1e-3)):
            raise ValueError("palette codebook holds non-finite or non-unit normals")
        return cls(cb)


# ------------------------------------------------------------------ linear3


@dataclass(frozen=True)
class ComponentCoding(BankCoding):
    """One component of the unit normal on 8 bits, uniform over the scene's range of it.

    With ``outliers`` (values outside ``lo .. hi``) the uniform part has ``256 - k`` codes
    and the last ``k`` codes decode to the outlier values (see the module docstring).
    """

    component: str  # "x", "y" or "z"
    lo: float
    hi: float
    outliers: tuple[float, ...] = ()
    kind: ClassVar[str] = "component"

    @classmethod
    def fit(cls, component: str, v: np.ndarray) -> tuple[ComponentCoding, ComponentCoding]:
        """(plain, robust) fits of one component's values (the same when no outliers)."""
        plain = cls(component, *padded_range(v))
        bulk = _bulk(v)
        if bulk.all() or not bulk.any():
            return plain, plain
        centres = _kmeans(_spread_sample(v[~bulk], _OUTLIER_SAMPLES)[:, None], OUTLIER_CODES)[:, 0]
        return plain, cls(component, *padded_range(v[bulk]), tuple(float(x) for x in centres))

    @property
    def _uniform(self) -> int:
        return 256 - len(self.outliers)

    def encode(self, v: np.ndarray, scratch: np.ndarray | None = None) -> np.ndarray:
        """The codes (uint8) of values ``v``; ``scratch``: float64 of at least ``v.size``
        for a 1-D ``v`` (a block)."""
        if scratch is not None and v.ndim == 1 and scratch.size >= v.size:
            codes = np.empty(v.shape, dtype=np.uint8)
            uniform_codes_into(v, self.lo, self.hi, self._uniform, codes, scratch[: v.size])
        else:
            codes = uniform_codes(v, self.lo, self.hi, self._uniform)
        if self.outliers:
            odd = (v < self.lo) | (v > self.hi)
            if odd.any():
                x = v[odd]
                own = np.abs(x[:, None] - np.asarray(self.outliers)[None, :])
                j = np.argmin(own, axis=1)
                grid = np.abs(x - self.values()[codes[odd]])
                codes[odd] = np.where(
                    own[np.arange(len(j)), j] < grid, self._uniform + j, codes[odd]
                )
        return codes

    def values(self) -> np.ndarray:
        """(256,) the component value of each code (cell centre = nearest level)."""
        uniform = uniform_centres(self.lo, self.hi, self._uniform)
        return np.concatenate([uniform, np.asarray(self.outliers, dtype=np.float64)])

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": self.kind,
            "component": self.component,
            "lo": self.lo,
            "hi": self.hi,
        }
        if self.outliers:
            out["outliers"] = list(self.outliers)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ComponentCoding:
        if data["component"] not in ("x", "y", "z"):
            raise ValueError(f"bad component {data['component']!r}")
        lo, hi = _range(float(data["lo"]), float(data["hi"]), f"n{data['component']} range")
        outliers = tuple(float(v) for v in data.get("outliers") or ())
        if len(outliers) > 128 or not all(math.isfinite(v) and abs(v) <= 1.0 for v in outliers):
            raise ValueError("outliers must be at most 128 finite values in -1..1")
        return cls(str(data["component"]), lo, hi, outliers)


@dataclass(frozen=True)
class Linear3Coding(OrientationCoding):
    """nx, ny, nz each on 8 bits over the scene's own range: banks ``nx``, ``ny``, ``nz``.

    Lambert shading ``S.N`` is linear in N before its clamp, so the device can sum three
    per-bank LUTs ``S_c * values()`` through the adder: exact up to quantisation.
    """

    x: ComponentCoding
    y: ComponentCoding
    z: ComponentCoding
    kind: ClassVar[str] = "linear3"
    name: ClassVar[str] = "linear3"
    orientation_kind: ClassVar[OrientationKind] = OrientationKind.LINEAR3

    @classmethod
    def fit(cls, normals: np.ndarray, mask: np.ndarray) -> Linear3Coding:
        ranges, count = _block_ranges(normals, mask, _component_parts)
        sample = np.ascontiguousarray(_terrain_sample(normals, mask, _QUARTILE_SAMPLES).T)
        fits: list[tuple[ComponentCoding, ComponentCoding]] = []
        for i, c in enumerate("xyz"):
            lo, hi = ranges[i] if ranges else (math.inf, -math.inf)
            whole = ComponentCoding(c, *_padded(lo, hi, count))
            fence = _fences(sample[i]) if count >= 8 else (np.float64(lo), np.float64(hi))
            if _no_outliers(count, fence, lo, hi):  # found from the range alone
                fits.append((whole, whole))
                continue
            ((b_lo, b_hi),), inside, odd = _split(normals, mask, _component_part(i), (fence,))
            if inside in (0, count):
                fits.append((whole, whole))
                continue
            v = _spread_sample(np.ascontiguousarray(odd[:, i]), _OUTLIER_SAMPLES)[:, None]
            centres = _kmeans(v, OUTLIER_CODES)[:, 0]
            robust = ComponentCoding(
                c, *padded_bounds(b_lo, b_hi), tuple(float(x) for x in centres)
            )
            fits.append((whole, robust))
        plain = cls(*(f[0] for f in fits))
        if all(f[0] is f[1] for f in fits):
            return plain
        out = _better(normals, mask, plain, cls(*(f[1] for f in fits)))
        assert isinstance(out, Linear3Coding)
        return out

    def encode(self, normals: np.ndarray) -> dict[str, np.ndarray]:
        parts = (self.x, self.y, self.z)

        def make_fill() -> Fill:
            components = _component_parts()  # contiguous: strided arithmetic is slower
            scratch = np.empty(BLOCK_NORMALS)

            def fill(block: np.ndarray, outs: list[np.ndarray]) -> None:
                for out, c, v in zip(outs, parts, components(block), strict=True):
                    out[...] = c.encode(v, scratch)

            return fill

        banks = _encode_blocks(normals, 3, make_fill)
        return {f"n{c.component}": bank for c, bank in zip(parts, banks, strict=True)}

    def decode(self, banks: dict[str, np.ndarray]) -> np.ndarray:
        return np.stack(
            [c.values()[banks[f"n{c.component}"]] for c in (self.x, self.y, self.z)], axis=-1
        )

    def bank_codings(self) -> dict[str, BankCoding]:
        return {"nx": self.x, "ny": self.y, "nz": self.z}

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.kind,
            "nx": self.x.to_json(),
            "ny": self.y.to_json(),
            "nz": self.z.to_json(),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Linear3Coding:
        return cls(*(ComponentCoding.from_json(data[b]) for b in ("nx", "ny", "nz")))


ORIENTATION_CODINGS: dict[str, type[OrientationCoding]] = {
    "paper44": Paper44Coding,
    "palette": PaletteCoding,
    "linear3": Linear3Coding,
    "pair88": Pair88Coding,
}


#: The RMS error (DN, a frame against the float64 reference) each coding keeps to on
#: ordinary terrain, whatever the sun, haze and albedo: a render beyond it warns.
ERROR_BOUND_DN: dict[str, float] = {
    "paper44": 8.0,
    "palette": 6.0,
    "linear3": 1.0,
    "pair88": 1.0,
}


def fit_orientation(name: str, normals: np.ndarray, mask: np.ndarray) -> OrientationCoding:
    """Fit the named orientation coding (``paper44``, ``palette``, ``linear3``, ``pair88``)."""
    try:
        cls = ORIENTATION_CODINGS[name]
    except KeyError:
        raise SceneError(
            f"unknown orientation coding {name!r}; known: {', '.join(ORIENTATION_CODINGS)}"
        ) from None
    return cls.fit(normals, mask)


# ------------------------------------------------------------------ albedo and depth


def _log_depth_parts() -> Parts:
    """:func:`_log_depth` of a block of depths (B, 1), into scratch."""
    buf = np.empty(BLOCK_NORMALS)
    return lambda block: (_log_depth(block[:, 0], buf[: len(block)]),)


def _log_depth(depth: np.ndarray, out: np.ndarray) -> np.ndarray:
    """log(max(depth, 1 mm)) into ``out``: what the depth coding is uniform in."""
    np.maximum(depth, 1e-3, out=out)
    np.log(out, out=out)
    return out


@dataclass(frozen=True)
class AlbedoCoding(BankCoding):
    """One albedo channel on 8 bits: code ``k`` is albedo ``k / 255`` (as photographs are)."""

    channel: str  # "r", "g" or "b"
    kind: ClassVar[str] = "albedo"

    def encode(self, albedo: np.ndarray) -> np.ndarray:
        codes: np.ndarray = np.rint(np.clip(albedo, 0.0, 1.0) * 255.0).astype(np.uint8)
        return codes

    def values(self) -> np.ndarray:
        """(256,) albedo of each code, 0..1."""
        return np.arange(256) / 255.0

    def to_json(self) -> dict[str, Any]:
        return {"type": self.kind, "channel": self.channel, "scale": "code/255"}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> AlbedoCoding:
        return cls(str(data["channel"]))


@dataclass(frozen=True)
class DepthCoding(BankCoding):
    """Depth on 8 bits, uniform in log(depth) between the scene's nearest and farthest point.

    The haze term is ``t = exp(-Z D)``. A depth error ``dD`` changes it by ``Z D t dD / D``;
    with a log coding ``dD / D`` is constant, so the transmittance error is bounded by
    ``(x e^-x) * step`` with ``x = Z D``, at most ``step / e`` whatever the visibility: the
    error is uniform over the visibility range (a linear coding errs most at short
    visibilities and near depths, where ``Z`` is large). Each code decodes to the geometric
    centre of its cell (the centre in log depth).

    When the view has sky (pixels without terrain), ``sky_code`` (255) is reserved for them
    and decodes to ``sky_depth`` (a finite stand-in for infinity: ``exp(-Z sky_depth)`` is 0
    for any visibility below 10^5 km); terrain then uses codes 0..254.
    """

    lo: float  # metres, > 0
    hi: float
    sky_code: int | None = None
    sky_depth: float = 1e9
    kind: ClassVar[str] = "depth"

    @classmethod
    def fit(cls, depth: np.ndarray, mask: np.ndarray) -> DepthCoding:
        """Fitted to the depths (H, W) of the terrain pixels (``mask``), block by block."""
        flat = np.asarray(depth).reshape(-1, 1)
        ranges, count = _block_ranges(flat, mask, _log_depth_parts)
        lo, hi = padded_bounds(*ranges[0]) if count else (0.0, 1.0)
        return cls(math.exp(lo), math.exp(hi), sky_code=None if mask.all() else 255)

    @property
    def levels(self) -> int:
        return 256 if self.sky_code is None else 255

    def encode(self, depth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """The codes (uint8, ``depth``'s shape); with ``mask``, sky pixels get the sky code."""
        lo, hi = math.log(self.lo), math.log(self.hi)
        d = np.asarray(depth)
        codes = np.empty(d.shape, dtype=np.uint8)
        flat, out = d.reshape(-1), codes.reshape(-1)
        sky, sky_code = None, self.sky_code
        if sky_code is not None and mask is not None:
            sky = np.asarray(mask, dtype=bool).reshape(-1)

        def blocks(span: tuple[int, int]) -> None:
            buf = np.empty(BLOCK_NORMALS)
            for b in range(*span):
                start, end = b * BLOCK_NORMALS, (b + 1) * BLOCK_NORMALS
                logd = _log_depth(flat[start:end], buf[: len(flat[start:end])])
                uniform_codes_into(logd, lo, hi, self.levels, out[start:end], logd)
                if sky is not None and sky_code is not None:
                    np.putmask(out[start:end], ~sky[start:end], sky_code)

        in_threads(blocks, -(-flat.size // BLOCK_NORMALS), flat.size)
        return codes

    def values(self) -> np.ndarray:
        """(256,) metres per code: geometric cell centre; the sky code gives ``sky_depth``."""
        v = np.full(256, self.hi)
        v[: self.levels] = np.exp(
            uniform_centres(math.log(self.lo), math.log(self.hi), self.levels)
        )
        if self.sky_code is not None:
            v[self.sky_code] = self.sky_depth
        return v

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.kind,
            "scale": "log",
            "lo": self.lo,
            "hi": self.hi,
            "sky_code": self.sky_code,
            "sky_depth": self.sky_depth,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DepthCoding:
        sky = data.get("sky_code")
        lo, hi = _range(float(data["lo"]), float(data["hi"]), "depth range")
        if lo <= 0:
            raise ValueError(f"depth range [{lo}, {hi}] must be positive (log coding)")
        sky_depth = float(data.get("sky_depth", 1e9))
        if not (math.isfinite(sky_depth) and sky_depth > 0):
            raise ValueError(f"sky depth {sky_depth} is not a positive finite number")
        return cls(
            lo,
            hi,
            None if sky is None else int(sky),
            sky_depth,
        )
