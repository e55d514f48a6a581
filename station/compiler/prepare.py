"""From a scene bundle to the contents of the device's banks, once per scene and frame size.

The scene sits at the frame's top-left; the rest of the frame and the scene's sky pixels
(mask False) must show what the reference gives there.  So every bank the program reads
gets one code reserved for "sky": a code no terrain pixel uses (the coding's own sky code
when it has one), or, when a coding uses all 256 codes on terrain, the least harmful merge
(the code whose pixels move least, weighted by their count, onto its nearest neighbour).
A bank pair reserves one unused (hi, lo) address.

The compiler also needs what the banks *can* produce: the set of distinct code tuples over
the banks a program reads (with terrain pixel counts).  Evaluating the datapath on those
tuples gives every reachable input code and ALU result, so LUT scales fill the 13-bit range
and unreachable LUT entries need never be sent.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from station.errors import PlanError, SceneError
from station.scene.bundle import SceneBundle
from station.scene.codings import OrientationKind, Paper44Coding

__all__ = ["PreparedScene", "forget_prepared", "prepare_scene", "Tuples"]


@runtime_checkable
class _Codebook(Protocol):
    """An orientation coding that gives the normal of each code (slope grids, palette)."""

    def normals(self) -> npt.NDArray[np.float64]: ...


@runtime_checkable
class _Values(Protocol):
    """A bank coding that gives the value of each code (components, albedo, depth)."""

    def values(self) -> npt.NDArray[np.float64]: ...


def _codebook(scene: SceneBundle, name: str) -> npt.NDArray[np.float64]:
    coding = scene.codings.get(name)
    if not isinstance(coding, _Codebook):
        raise SceneError(f"bank {name!r} has no orientation codebook ({coding!r})")
    return np.asarray(coding.normals(), dtype=np.float64)


def _values(scene: SceneBundle, name: str) -> npt.NDArray[np.float64]:
    coding = scene.codings.get(name)
    if not isinstance(coding, _Values):
        raise SceneError(f"bank {name!r} has no per-code values ({coding!r})")
    return np.asarray(coding.values(), dtype=np.float64)


@dataclass
class Tuples:
    """Distinct code tuples of some banks: ``codes[name]`` (n,) and terrain ``weight`` (n,)."""

    codes: dict[str, np.ndarray]
    weight: np.ndarray
    sky: np.ndarray  # (n,) bool: the tuple of sky / off-scene pixels


@dataclass
class PreparedScene:
    """The frame-size banks of one scene and what the compiler derives from them."""

    height: int  #: scene rows
    width: int  #: scene columns
    frame: tuple[int, int]  #: device frame (height, width)
    kind: OrientationKind  #: which banks hold the normal
    banks: dict[str, np.ndarray]  #: frame-size uint8 banks, sky code outside the terrain
    sky_code: dict[str, int]  #: reserved code per bank
    values: dict[str, np.ndarray]  #: decoded value per code (normals for orientation banks)
    digest: dict[str, str]  #: content hash per bank
    merged: dict[str, int] = field(default_factory=dict)  #: pixels re-coded to free a code
    _tuples: dict[tuple[str, ...], Tuples] = field(default_factory=dict)

    def tuples(self, names: tuple[str, ...]) -> Tuples:
        """Distinct tuples of the named banks (cached)."""
        key = tuple(sorted(names))
        hit = self._tuples.get(key)
        if hit is not None:
            return hit
        pixels = self.frame[0] * self.frame[1]
        columns, inverse = _distinct_tuples([self.banks[name].reshape(-1) for name in key], pixels)
        codes = dict(reversed(list(zip(key, columns, strict=True))))
        terrain = inverse.reshape(self.frame)[: self.height, : self.width][self.mask]
        count = len(columns[0]) if columns else 1
        weight = _bincount(terrain, count).astype(np.float64)
        del inverse, terrain
        sky = np.zeros(count, dtype=bool)
        for name in key:
            sky |= codes[name] == self.sky_code[name]
        out = Tuples(codes, weight, sky)
        self._tuples[key] = out
        return out

    mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    spread: CodeSpread | None = None  #: per-code true normals (finer single/pair codings)
    reach_cache: dict[Any, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


#: Values counted at a time: ``np.bincount`` first widens its input to intp, and a block
#: keeps that copy small (8 bytes a pixel of fresh memory, whose page faults would cost
#: more than the counting at 4096^2).
_COUNT_BLOCK = 1 << 20


def _bincount(values: np.ndarray, length: int) -> np.ndarray:
    """``np.bincount(values, minlength=length)`` of non-negative integers below ``length``,
    counted a block at a time."""
    counts = np.zeros(length, dtype=np.intp)
    for start in range(0, len(values), _COUNT_BLOCK):
        counts += np.bincount(values[start : start + _COUNT_BLOCK], minlength=length)
    return counts


#: Distinct tuples are found in a table of presence flags up to this many entries per pixel
#: (beyond it, by a radix sort: also linear, but more passes over more memory).
_TABLE_PER_PIXEL = 2


def _distinct_tuples(banks: list[np.ndarray], pixels: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The distinct code tuples of ``pixels``-long uint8 ``banks``, in lexicographic order
    (one intp column per bank), and each pixel's tuple index (int32): what ``np.unique`` of
    the packed codes gives (no banks: one empty tuple).

    One bank at a time: the tuples so far (a dense index, in order) times 256 plus the next
    bank's code is again in lexicographic order, so a table of which values occur, and its
    running count, give the next dense index in linear time (``np.unique`` sorts every
    pixel's packed tuple: n log n, and five 8-byte arrays per pixel).
    """
    if not banks:
        return [], np.zeros(pixels, dtype=np.int32)
    first = banks[0]
    present = _bincount(first, 256) > 0
    codes = [np.flatnonzero(present)]
    index = (np.cumsum(present, dtype=np.int32) - 1)[first]
    for bank in banks[1:]:
        span = len(codes[0]) * 256
        wide = np.int32 if span <= 2**31 else np.int64
        value = index.astype(wide)
        value <<= 8
        value |= bank
        del index
        if span <= max(_TABLE_PER_PIXEL * len(value), 1 << 16):
            present = np.zeros(span, dtype=bool)
            present[value] = True
            uniq = np.flatnonzero(present)
            index = (np.cumsum(present, dtype=np.int32) - 1)[value]
            del present
        elif span <= 2**32:
            uniq, index = _unique_u32(value)
        else:  # pragma: no cover - more than 2**24 pixels, beyond every profile's frame
            uniq, inverse = np.unique(value, return_inverse=True)
            index = inverse.astype(np.int32).reshape(-1)
        del value
        codes = [c[uniq >> 8] for c in codes] + [uniq & 0xFF]
    return [c.astype(np.intp) for c in codes], index


def _unique_u32(value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(value, return_inverse=True)`` of values below 2**32, the inverse as int32,
    in linear time: a stable radix sort by the low, then the high 16 bits (NumPy sorts
    16-bit keys by radix) instead of a comparison sort."""
    order = np.argsort((value & 0xFFFF).astype(np.uint16), kind="stable")
    high = (value >> 16).astype(np.uint16)[order]
    order = order[np.argsort(high, kind="stable")]
    del high
    ordered = value[order]
    first = np.empty(len(ordered), dtype=bool)
    first[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    uniq = ordered[first]
    index = np.empty(len(ordered), dtype=np.int32)
    index[order] = np.cumsum(first, dtype=np.int32) - 1
    return uniq, index


def _free_code(
    codes: np.ndarray, mask: np.ndarray, distance: np.ndarray, preferred: int | None
) -> tuple[int, np.ndarray, int]:
    """A code no terrain pixel uses, re-coding the least harmful one if needed.

    Returns (code, terrain codes after re-coding, number of re-coded pixels).
    ``distance[i, j]``: the cost of decoding code i as code j.
    """
    counts = _bincount(codes[mask].reshape(-1), 256)
    if preferred is not None and counts[preferred] == 0:
        return preferred, codes, 0
    unused = np.flatnonzero(counts == 0)
    if unused.size:
        return int(unused[-1]), codes, 0
    d = distance.copy()
    np.fill_diagonal(d, np.inf)
    nearest = np.argmin(d, axis=1)
    cost = counts * d[np.arange(256), nearest]
    victim = int(np.argmin(cost))
    out = codes.copy()
    out[out == victim] = nearest[victim]
    return victim, out, int(counts[victim])


#: Scene pixels sorted at a time when ordering the normals by code (bounds the temporaries).
_SORT_BLOCK = 1 << 18

_NORMAL = np.dtype((np.void, 12))  #: a float32 normal's bytes, as one item

#: Codewords nearest to each one searched for its pixels' best other codeword.
_FREE_CODE_NEIGHBOURS = 24


def _by_code(flat: np.ndarray, normals: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The terrain pixels' normals as float32 (n, 3), stably sorted by their codes ``flat``
    (``codes[mask]``, non-negative integers: uint8 or uint16 bank-pair addresses).

    A counting sort, a block of rows at a time: each block's pixels are sorted by code
    (a radix sort, 8 or 16 bits) and written after the pixels of the same codes in earlier
    blocks.  The reads stay within the block and the writes go on from where each code's
    run stopped, which keeps a 4096^2 scene in the caches that a sort of the whole scene
    (gathers all over 400 MB of normals) misses at every pixel; and no per-pixel index or
    float64 copy of the whole scene is ever made.
    """
    length = int(flat.max(initial=0)) + 1
    counts = _bincount(flat, length)
    cursor = np.cumsum(counts) - counts  # where each code's next pixel goes
    out = np.empty((len(flat), 3), dtype=np.float32)
    whole = out.view(_NORMAL).reshape(-1)  # a normal as one 12-byte item: moved at once
    rows = max(1, _SORT_BLOCK // max(mask.shape[1], 1))
    done = 0
    for top in range(0, mask.shape[0], rows):
        part = np.ascontiguousarray(normals[top : top + rows], dtype=np.float32)
        block = part.view(_NORMAL)[..., 0][mask[top : top + rows]]
        codes = flat[done : done + len(block)]
        done += len(block)
        order = np.argsort(codes, kind="stable")
        ordered = codes[order]
        here = np.bincount(codes, minlength=length)
        first = np.cumsum(here) - here  # each code's first place in ``ordered``
        place = cursor[ordered] + (np.arange(len(ordered)) - first[ordered])
        np.put(whole, place, np.take(block, order))
        cursor += here
    return out


def _free_orientation_code(
    codes: np.ndarray, mask: np.ndarray, codebook: np.ndarray, normals: np.ndarray
) -> tuple[int, np.ndarray, int]:
    """Free an orientation code with the least worst-case harm.

    For every code, the worst angle any of its pixels would get from its best *other*
    codeword; the code with the smallest such angle is freed and its pixels take their own
    best other codeword, so the freed code costs the least maximum shading error.

    A pixel's best other codeword lies next to its own, so the choice of the code to free
    looks only at each codeword's nearest neighbours, component by component (a few
    multiply-adds per pixel and neighbour instead of every pixel against all 256 codewords);
    the freed code's own pixels are then moved against every codeword, exactly.
    """
    victim, out, moved, _ = _orientation_bank(codes, mask, codebook, normals, spread=False)
    return victim, out, moved


def _orientation_bank(
    codes: np.ndarray, mask: np.ndarray, codebook: np.ndarray, normals: np.ndarray, spread: bool
) -> tuple[int, np.ndarray, int, CodeSpread | None]:
    """``_free_orientation_code``, and with ``spread`` the ``CodeSpread`` of the bank it
    returns, from the same sort of the terrain normals by code (the sort and its gathers
    are most of the time either takes)."""
    flat_codes = codes[mask]
    counts = _bincount(flat_codes, 256)
    unused = np.flatnonzero(counts == 0)
    if unused.size:
        keep = CodeSpread.build(codes, normals, mask) if spread else None
        return int(unused[-1]), codes, 0, keep
    cb = np.asarray(codebook, dtype=np.float32)
    near = cb @ cb.T
    np.fill_diagonal(near, -np.inf)
    neighbours = np.argsort(-near, axis=1)[:, :_FREE_CODE_NEIGHBOURS]
    sorted_normals = _by_code(flat_codes, normals, mask)
    ends = np.cumsum(counts)
    worst = np.empty(256, dtype=np.float32)
    for code, (count, end) in enumerate(zip(counts, ends, strict=True)):
        x, y, z = np.ascontiguousarray(sorted_normals[end - count : end].T)
        best = np.full(count, -np.inf, dtype=np.float32)
        dot, term = np.empty(count, dtype=np.float32), np.empty(count, dtype=np.float32)
        for cx, cy, cz in cb[neighbours[code]]:
            np.multiply(x, cx, out=dot)
            dot += np.multiply(y, cy, out=term)
            dot += np.multiply(z, cz, out=term)
            np.maximum(best, dot, out=best)
        worst[code] = best.min()
    victim = int(np.argmax(worst))  # largest worst-case cosine = smallest worst angle
    own = sorted_normals[ends[victim] - counts[victim] : ends[victim]]  # in raster order
    dots = own @ cb.T
    dots[:, victim] = -np.inf
    moved_to = np.argmax(dots, axis=1)
    sel = flat_codes == victim
    new_flat = flat_codes.copy()
    new_flat[sel] = moved_to
    out = codes.copy()
    out[mask] = new_flat
    keep = None
    if spread:  # each code's run, then the freed code's pixels that moved to it, in place
        moved = np.bincount(moved_to, minlength=256)
        arrivals = own[np.argsort(moved_to, kind="stable")]  # a copy: ``own`` is overwritten
        lower = np.cumsum(moved) - moved  # pixels that moved to lower codes

        def regroup(code: int) -> None:
            count, end = int(counts[code]), int(ends[code])
            to = end - count + int(lower[code]) - (int(counts[victim]) if code > victim else 0)
            sorted_normals[to : to + count] = sorted_normals[end - count : end]
            first, last = int(lower[code]), int(lower[code] + moved[code])
            sorted_normals[to + count : to + count + last - first] = arrivals[first:last]

        # codes below the freed one move up, those above it down: in that order, no run is
        # overwritten before it has moved
        for code in [*range(victim - 1, -1, -1), *range(victim + 1, 256)]:
            regroup(code)
        new_counts = counts + moved
        new_counts[victim] = 0
        present = np.flatnonzero(new_counts)
        starts = (np.cumsum(new_counts) - new_counts)[present]
        keep = CodeSpread(sorted_normals, present, starts)
    return victim, out, int(sel.sum()), keep


@dataclass
class CodeSpread:
    """The true normals of the terrain pixels of each orientation code, sorted by code.

    With them the compiler gives each code, for the current sun, the *minimax* shading of
    its pixels (the middle of their range of ``max(0, S.N)``) instead of its cell centre's:
    the worst pixel of a code errs by half the code's spread, which is what keeps the
    maximum error of the finer codings near the rounding floor.
    """

    normals: np.ndarray  #: (n, 3) float32, terrain pixels sorted by code
    codes: np.ndarray  #: distinct codes present
    starts: np.ndarray  #: index of each code's first pixel in ``normals``

    @classmethod
    def build(cls, codes: np.ndarray, normals: np.ndarray, mask: np.ndarray) -> CodeSpread:
        """From a scene's codes (h, w: uint8, or uint16 bank-pair addresses), its normals
        (h, w, 3) and terrain ``mask``; linear in the pixels (a radix sort, no ``unique``)."""
        flat = codes[mask]
        counts = _bincount(flat, int(flat.max(initial=0)) + 1)
        uniq = np.flatnonzero(counts)
        starts = (np.cumsum(counts) - counts)[uniq]
        return cls(_by_code(flat, normals, mask), uniq, starts)

    def minimax(self, sun: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """Per code, the middle of its pixels' ``clip(S.N, 0, 1)``; ``fallback`` elsewhere."""
        s = np.clip(self.normals @ np.asarray(sun, dtype=np.float32), 0.0, 1.0)
        lo = np.minimum.reduceat(s, self.starts)
        hi = np.maximum.reduceat(s, self.starts)
        out = np.clip(np.array(fallback, dtype=np.float64), 0.0, 1.0)
        out[self.codes] = 0.5 * (lo.astype(np.float64) + hi)
        return out


def _digest(a: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(a).data, digest_size=12).hexdigest()


def _prepare(scene: SceneBundle, frame: tuple[int, int]) -> PreparedScene:
    kind = scene.orientation_kind
    # The paper's own coding (paper44) shades its cell centres, as in 1982; the finer
    # codings shade the minimax of their pixels (CodeSpread).
    refine = not isinstance(scene.codings.get("orient"), Paper44Coding)
    attrs = scene.attributes
    mask = np.asarray(attrs.mask, dtype=bool)
    h, w = mask.shape
    fh, fw = frame
    if h > fh or w > fw:
        raise PlanError(f"scene of {w}x{h} pixels does not fit the {fw}x{fh} frame")
    banks: dict[str, np.ndarray] = {}
    sky_code: dict[str, int] = {}
    values: dict[str, np.ndarray] = {}
    merged: dict[str, int] = {}
    spread: CodeSpread | None = None

    def place(name: str, codes: np.ndarray, sky: int) -> None:
        frame_bank = np.full(frame, sky, dtype=np.uint8)
        scene_codes = np.where(mask, codes, sky).astype(np.uint8)
        frame_bank[:h, :w] = scene_codes
        banks[name] = frame_bank
        sky_code[name] = sky

    for name, raw in scene.banks.items():
        coding = scene.codings.get(name)
        codes = np.asarray(raw, dtype=np.uint8)
        if name in ("n_hi", "n_lo"):
            continue
        if name == "orient":
            values[name] = _codebook(scene, name)
            code, codes2, n, spread = _orientation_bank(
                codes, mask, values[name], np.asarray(attrs.normals), refine
            )
        else:
            vals = _values(scene, name)
            values[name] = vals
            if name == "depth":  # relative depth error matters for the transmittance
                lv = np.log(np.maximum(vals, 1e-3))
                dist = np.abs(lv[:, None] - lv[None, :])
            else:
                dist = np.abs(vals[:, None] - vals[None, :])
            code, codes2, n = _free_code(codes, mask, dist, getattr(coding, "sky_code", None))
        if n:
            merged[name] = n
        place(name, codes2, code)
    if kind == OrientationKind.PAIR:
        hi = np.asarray(scene.banks["n_hi"], dtype=np.uint8)
        lo = np.asarray(scene.banks["n_lo"], dtype=np.uint8)
        used = np.zeros(65536, dtype=bool)
        used[(hi.astype(np.uint16) << 8 | lo)[mask]] = True
        free = np.flatnonzero(~used)
        if free.size == 0:  # pragma: no cover - 65536 distinct normals on one scene
            raise PlanError("bank pair has no free address for the sky")
        addr = int(free[-1])
        place("n_hi", hi.astype(np.uint8), addr >> 8)
        place("n_lo", lo.astype(np.uint8), addr & 0xFF)
        values["pair"] = _codebook(scene, "n_hi")

        sky_code["pair"] = addr
    if not refine or kind not in (OrientationKind.SINGLE, OrientationKind.PAIR):
        spread = None
    elif kind == OrientationKind.PAIR:
        grid = banks["n_hi"][:h, :w].astype(np.uint16) << 8 | banks["n_lo"][:h, :w]
        spread = CodeSpread.build(grid, np.asarray(attrs.normals), mask)
    digest = {name: _digest(b) for name, b in banks.items()}
    return PreparedScene(
        h, w, frame, kind, banks, sky_code, values, digest, merged, mask=mask, spread=spread
    )


_CACHE: dict[int, tuple[Any, frozenset[str], dict[tuple[int, int], PreparedScene]]] = {}
_LOCK = threading.Lock()
_CACHE_SIZE = 8


def forget_prepared() -> None:
    """Forget every prepared scene, so that the next compile of a scene prepares it again
    (a benchmark's first load is then a first load)."""
    with _LOCK:
        _CACHE.clear()


def prepare_scene(scene: SceneBundle, frame: tuple[int, int]) -> PreparedScene:
    """The prepared banks of ``scene`` for a ``frame`` = (height, width) (cached per scene).

    Keyed by identity (bundles are mutable dataclasses, not hashable); the entry holds a
    weak reference when the bundle allows one, so a new bundle at a recycled id is not
    mistaken for the old one, and the bank names it was prepared with, so a bundle that
    gained banks since (``station.scene.horizon.add_horizon``) is prepared again.
    """
    key, names = id(scene), frozenset(scene.banks)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None and _alive(hit[0]) is scene and hit[1] == names and frame in hit[2]:
            return hit[2][frame]
    prepared = _prepare(scene, frame)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is None or _alive(hit[0]) is not scene or hit[1] != names:
            if len(_CACHE) >= _CACHE_SIZE and key not in _CACHE:
                _CACHE.pop(next(iter(_CACHE)))
            try:
                ref: Any = weakref.ref(scene)
            except TypeError:
                ref = scene
            hit = (ref, names, {})
            _CACHE[key] = hit
        hit[2][frame] = prepared
    return prepared


def _alive(ref: Any) -> Any:
    return ref() if isinstance(ref, weakref.ref) else ref
