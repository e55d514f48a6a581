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

__all__ = ["PreparedScene", "prepare_scene", "Tuples"]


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
        terrain = self._terrain_frame()
        packed = np.zeros(self.frame[0] * self.frame[1], dtype=np.int64)
        for name in key:
            packed = (packed << 8) | self.banks[name].reshape(-1).astype(np.int64)
        uniq, inverse = np.unique(packed, return_inverse=True)
        weight = np.bincount(
            inverse, weights=terrain.reshape(-1).astype(np.float64), minlength=len(uniq)
        )
        codes: dict[str, np.ndarray] = {}
        rest = uniq.copy()
        for name in reversed(key):
            codes[name] = (rest & 0xFF).astype(np.intp)
            rest >>= 8
        sky = np.zeros(len(uniq), dtype=bool)
        for name in key:
            sky |= codes[name] == self.sky_code[name]
        out = Tuples(codes, weight, sky)
        self._tuples[key] = out
        return out

    def _terrain_frame(self) -> np.ndarray:
        t = np.zeros(self.frame, dtype=bool)
        t[: self.height, : self.width] = self.mask
        return t

    mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    spread: CodeSpread | None = None  #: per-code true normals (finer single/pair codings)
    reach_cache: dict[Any, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _free_code(
    codes: np.ndarray, mask: np.ndarray, distance: np.ndarray, preferred: int | None
) -> tuple[int, np.ndarray, int]:
    """A code no terrain pixel uses, re-coding the least harmful one if needed.

    Returns (code, terrain codes after re-coding, number of re-coded pixels).
    ``distance[i, j]``: the cost of decoding code i as code j.
    """
    counts = np.bincount(codes[mask].reshape(-1), minlength=256)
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


def _free_orientation_code(
    codes: np.ndarray, mask: np.ndarray, codebook: np.ndarray, normals: np.ndarray
) -> tuple[int, np.ndarray, int]:
    """Free an orientation code with the least worst-case harm.

    For every code, the worst angle any of its pixels would get from its best *other*
    codeword; the code with the smallest such angle is freed and its pixels take their own
    best other codeword, so the freed code costs the least maximum shading error.
    """
    flat_codes = codes[mask].astype(np.intp)
    counts = np.bincount(flat_codes, minlength=256)
    unused = np.flatnonzero(counts == 0)
    if unused.size:
        return int(unused[-1]), codes, 0
    n = np.asarray(normals, dtype=np.float32)[mask]
    cb = np.ascontiguousarray(codebook.T, dtype=np.float32)
    worst = np.full(256, np.inf, dtype=np.float32)
    best_other = np.empty(len(n), dtype=np.intp)
    rows = np.arange(min(len(n), 1 << 15))
    for start in range(0, len(n), 1 << 15):
        dots = n[start : start + (1 << 15)] @ cb
        own = flat_codes[start : start + len(dots)]
        dots[rows[: len(dots)], own] = -np.inf
        other = np.argmax(dots, axis=1)
        best_other[start : start + len(dots)] = other
        np.minimum.at(worst, own, dots[rows[: len(dots)], other])
    victim = int(np.argmax(worst))  # largest worst-case cosine = smallest worst angle
    out = codes.copy()
    sel = flat_codes == victim
    new_flat = flat_codes.copy()
    new_flat[sel] = best_other[sel]
    out[mask] = new_flat.astype(codes.dtype)
    return victim, out, int(sel.sum())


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
    def build(cls, codes: np.ndarray, normals: np.ndarray) -> CodeSpread:
        order = np.argsort(codes, kind="stable")
        sc = codes[order]
        uniq, starts = np.unique(sc, return_index=True)
        return cls(np.ascontiguousarray(normals[order], dtype=np.float32), uniq, starts)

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
            code, codes2, n = _free_orientation_code(
                codes, mask, values[name], np.asarray(attrs.normals)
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
        hi = np.asarray(scene.banks["n_hi"], dtype=np.int64)
        lo = np.asarray(scene.banks["n_lo"], dtype=np.int64)
        used = np.zeros(65536, dtype=bool)
        used[(hi * 256 + lo)[mask]] = True
        free = np.flatnonzero(~used)
        if free.size == 0:  # pragma: no cover - 65536 distinct normals on one scene
            raise PlanError("bank pair has no free address for the sky")
        addr = int(free[-1])
        place("n_hi", hi.astype(np.uint8), addr >> 8)
        place("n_lo", lo.astype(np.uint8), addr & 0xFF)
        values["pair"] = _codebook(scene, "n_hi")

        sky_code["pair"] = addr
    spread = None
    if refine and kind in (OrientationKind.SINGLE, OrientationKind.PAIR):
        flat = (
            banks["orient"][:h, :w]
            if kind == OrientationKind.SINGLE
            else banks["n_hi"][:h, :w].astype(np.intp) * 256 + banks["n_lo"][:h, :w]
        )[mask]
        spread = CodeSpread.build(flat.astype(np.intp), np.asarray(attrs.normals)[mask])
    digest = {name: _digest(b) for name, b in banks.items()}
    return PreparedScene(
        h, w, frame, kind, banks, sky_code, values, digest, merged, mask=mask, spread=spread
    )


_CACHE: dict[int, tuple[Any, dict[tuple[int, int], PreparedScene]]] = {}
_LOCK = threading.Lock()
_CACHE_SIZE = 8


def prepare_scene(scene: SceneBundle, frame: tuple[int, int]) -> PreparedScene:
    """The prepared banks of ``scene`` for a ``frame`` = (height, width) (cached per scene).

    Keyed by identity (bundles are mutable dataclasses, not hashable); the entry holds a
    weak reference when the bundle allows one, so a new bundle at a recycled id is not
    mistaken for the old one.
    """
    key = id(scene)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None and _alive(hit[0]) is scene and frame in hit[1]:
            return hit[1][frame]
    prepared = _prepare(scene, frame)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is None or _alive(hit[0]) is not scene:
            if len(_CACHE) >= _CACHE_SIZE:
                _CACHE.pop(next(iter(_CACHE)))
            try:
                ref: Any = weakref.ref(scene)
            except TypeError:
                ref = scene
            hit = (ref, {})
            _CACHE[key] = hit
        hit[1][frame] = prepared
    return prepared


def _alive(ref: Any) -> Any:
    return ref() if isinstance(ref, weakref.ref) else ref
