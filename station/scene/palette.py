"""A scene-specific palette of unit normals: weighted spherical k-means with a bounded maximum.

Why this objective: for a sun uniform on the upper hemisphere the mean Lambert error
``|S.(N - N')|`` is proportional to ``|N - N'|``, i.e. to the angle between the normals, so
the palette minimises the pixel-weighted squared angle (spherical k-means). Plain k-means
leaves rare, steep normals far from any codeword (on Jacksboro: 8 degrees, 35 DN), so the
fit then bounds the worst angle by dual ascent on per-normal weights (``fit_codebook``);
the bound defaults to 0.9x the paper's 4+4 coding's own maximum on the scene, so the
palette is no worse than it at its worst.

Speed (a 4096^2 DEM in a few seconds): the normals are binned on an (nx, ny) histogram whose
bin sums make the centroids exact; Lloyd runs on the occupied bins; each pixel is then
assigned exactly to its nearest codeword by testing only the codewords that can be nearest
for its bin (triangle inequality on angles), not all 256, and only as many of them as the
bin has. Lloyd's nearest-codeword search runs a cache-sized block of bins at a time, and
the passes over the pixels (range, bins, codes) are split between two threads
(``station.scene.parallel``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from station.scene.parallel import in_threads
from station.scene.quantise import padded_bounds

__all__ = ["normal_histogram", "fit_codebook", "assign"]

_CHUNK = 1 << 19  # normals per block of the exact test in ``assign``
_BLOCK = 1 << 16  # normals per block of the binning
_NEAREST_ROWS = 1024  # points per block of the codeword search (a 1 MiB similarity block)


def _ranges(normals: np.ndarray) -> tuple[float, float, float, float]:
    """(xl, xh, yl, yh): the padded range of the normals' x and y components, found in
    one pass over blocks of :data:`_BLOCK` normals."""
    m = len(normals)
    if m == 0:
        return -1.0, 1.0, -1.0, 1.0
    found: list[tuple[float, float, float, float]] = []

    def blocks(span: tuple[int, int]) -> None:
        lo, hi = [math.inf, math.inf], [-math.inf, -math.inf]
        buf = np.empty(min(m, _BLOCK))
        for b in range(*span):
            block = normals[b * _BLOCK : (b + 1) * _BLOCK]
            values = buf[: len(block)]
            for c in (0, 1):  # contiguous: a reduction over a strided column is slow
                np.copyto(values, block[:, c])
                lo[c] = min(lo[c], float(values.min()))
                hi[c] = max(hi[c], float(values.max()))
        found.append((lo[0], hi[0], lo[1], hi[1]))

    in_threads(blocks, -(-m // _BLOCK), normals.size)
    x = padded_bounds(min(f[0] for f in found), max(f[1] for f in found))
    y = padded_bounds(min(f[2] for f in found), max(f[3] for f in found))
    return x[0], x[1], y[0], y[1]


def _flat_bins(
    normals: np.ndarray, bins: int, grid: tuple[float, float, float, float]
) -> np.ndarray:
    """The flat (nx, ny) bin ``ix * bins + iy`` of every normal (M,), int32, computed in
    blocks of :data:`_BLOCK` normals (no float or intp temporary the size of the input)."""
    xl, yl, sx, sy = grid
    m = len(normals)
    flat = np.empty(m, dtype=np.int32)

    def blocks(span: tuple[int, int]) -> None:
        fx = np.empty(min(m, _BLOCK))
        fy = np.empty(min(m, _BLOCK))
        iy = np.empty(min(m, _BLOCK), dtype=np.int32)
        for b in range(*span):
            start = b * _BLOCK
            block = normals[start : start + _BLOCK]
            k = len(block)
            x, y, out = fx[:k], fy[:k], flat[start : start + k]
            np.subtract(block[:, 0], xl, out=x)
            x *= sx
            np.clip(x, 0, bins - 1, out=x)  # before the cast: truncation = floor for x >= 0
            np.subtract(block[:, 1], yl, out=y)
            y *= sy
            np.clip(y, 0, bins - 1, out=y)
            out[...] = x  # the casts truncate
            iy[:k] = y
            out *= bins
            out += iy[:k]

    in_threads(blocks, -(-m // _BLOCK), normals.size)
    return flat


def _grid(
    normals: np.ndarray, bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """The bins x bins (nx, ny) grid over the normals' range: each normal's flat bin, the
    count per bin, the occupied bins, their compact index per bin, and (xl, yl, sx, sy)."""
    xl, xh, yl, yh = _ranges(normals)
    grid = (xl, yl, bins / (xh - xl), bins / (yh - yl))
    flat = _flat_bins(normals, bins, grid)
    counts = np.bincount(flat, minlength=bins * bins)
    occupied = np.flatnonzero(counts)
    compact = np.full(bins * bins, -1, dtype=np.intp)
    compact[occupied] = np.arange(occupied.size)
    return flat, counts, occupied, compact, grid


def normal_histogram(normals: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bin unit normals (M, 3) on a bins x bins (nx, ny) grid over their range.

    Returns ``reps`` (B, 3) the unit mean normal of each occupied bin, ``weights`` (B,) its
    pixel count and ``index`` (M,) the occupied-bin index of every normal.
    """
    flat, counts, occupied, compact, _ = _grid(normals, bins)
    sums = np.stack(
        [
            np.bincount(flat, weights=normals[:, c], minlength=bins * bins)[occupied]
            for c in range(3)
        ],
        axis=1,
    )
    reps = sums / np.linalg.norm(sums, axis=1, keepdims=True)
    return reps, counts[occupied].astype(np.float64), compact[flat]


def _unit_from_xy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    z = np.sqrt(np.maximum(1.0 - x * x - y * y, 0.0))
    v = np.stack([x, y, z], axis=-1)
    unit: np.ndarray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return unit


def _bin_centres(
    bins: int, occupied: np.ndarray, grid: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors at the centres of the ``occupied`` (nx, ny) bins and their angular
    radius.

    The radius is the largest angle from the centre to the bin's corners: on the upper
    hemisphere a spherical cap projects to a convex region of the (nx, ny) plane, so the
    angle to the centre is largest at a corner of the rectangular bin.
    """
    xl, yl, sx, sy = grid
    bx, by = occupied // bins, occupied % bins
    reps = _unit_from_xy(xl + (bx + 0.5) / sx, yl + (by + 0.5) / sy)
    radius = np.zeros(occupied.size)
    for cx in (0, 1):
        for cy in (0, 1):
            corner = _unit_from_xy(xl + (bx + cx) / sx, yl + (by + cy) / sy)
            cos = np.clip(np.sum(corner * reps, axis=1), -1.0, 1.0)
            np.maximum(radius, np.arccos(cos), out=radius)
    return reps, radius


def _kmeans_pp(
    points: np.ndarray, weights: np.ndarray, k: int, rng: np.random.Generator
) -> np.ndarray:
    n = len(points)
    centres = np.empty((k, 3))
    centres[0] = points[int(np.argmax(weights))]
    best = points @ centres[0]
    for i in range(1, k):
        d = weights * np.maximum(1.0 - best, 0.0)
        total = d.sum()
        j = int(rng.choice(n, p=d / total)) if total > 0 else int(rng.integers(n))
        centres[i] = points[j]
        np.maximum(best, points @ centres[i], out=best)
    return centres


def _nearest(points32: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The most similar centre of each point (float32 dot products) and that similarity,
    found a block of points at a time so the (points x centres) block stays in the cache."""
    ct = np.ascontiguousarray(centres.T, dtype=np.float32)
    n = len(points32)
    label = np.empty(n, dtype=np.intp)
    sim = np.empty(n, dtype=np.float32)
    block = np.empty((min(n, _NEAREST_ROWS), ct.shape[1]), dtype=np.float32)
    for start in range(0, n, _NEAREST_ROWS):
        rows = points32[start : start + _NEAREST_ROWS]
        b = block[: len(rows)]
        np.matmul(rows, ct, out=b)
        best = np.argmax(b, axis=1)
        label[start : start + len(rows)] = best
        sim[start : start + len(rows)] = b[np.arange(len(rows)), best]
    return label, sim


def _lloyd(
    points: np.ndarray, weights: np.ndarray, centres: np.ndarray, fixed: np.ndarray, iterations: int
) -> np.ndarray:
    """Weighted spherical Lloyd iterations; ``fixed`` codewords do not move."""
    k = len(centres)
    wp = points * weights[:, None]
    p32 = points.astype(np.float32)
    for _ in range(iterations):
        label = _nearest(p32, centres)[0]
        sums = np.stack([np.bincount(label, weights=wp[:, c], minlength=k) for c in range(3)], 1)
        norm = np.linalg.norm(sums, axis=1)
        move = (norm > 0) & ~fixed
        new = centres.copy()
        new[move] = sums[move] / norm[move, None]
        shift = float(np.max(1.0 - np.sum(new * centres, axis=1)))
        centres = new
        if shift < 1e-9:
            break
    return centres


def fit_codebook(
    reps: np.ndarray,
    weights: np.ndarray,
    k: int = 256,
    *,
    max_angle: float | None = None,
    iterations: int = 15,
    rounds: int = 40,
    seed: int = 0,
) -> np.ndarray:
    """A (k, 3) codebook of unit normals for weighted unit points (bins).

    ``max_angle`` (radians) bounds the worst angular error by dual ascent: after k-means, the
    weight of every point served worse than the bound is multiplied by
    ``min((angle / bound) ** 8, 10)`` and a few Lloyd iterations follow, until no point
    violates it (a Lagrange multiplier per point, so codewords drift to the rare normals
    only as much as needed; on Jacksboro this costs far less RMS than pinning codewords on
    them). If the bound is not met within ``rounds``, the codebook with the smallest
    maximum is returned.
    """
    n = len(reps)
    if n <= k:
        return np.concatenate([reps, np.repeat(reps[:1], k - n, axis=0)])
    rng = np.random.default_rng(seed)
    centres = _kmeans_pp(reps, weights, k, rng)
    fixed = np.zeros(k, dtype=bool)
    centres = _lloyd(reps, weights, centres, fixed, iterations)
    if max_angle is None:
        return centres
    p32 = reps.astype(np.float32)
    mu = np.ones(n)
    best: tuple[float, np.ndarray] | None = None
    for _ in range(rounds):
        sim = _nearest(p32, centres)[1]
        angle = np.arccos(np.clip(sim.astype(np.float64), -1.0, 1.0))
        worst = float(angle.max())
        if best is None or worst < best[0]:
            best = (worst, centres)
        if worst <= max_angle:
            return centres
        mu *= np.where(angle > max_angle, np.minimum((angle / max_angle) ** 8, 10.0), 1.0)
        centres = _lloyd(reps, weights * mu, centres, fixed, 4)
    assert best is not None
    return best[1]


def _bin_candidates(
    reps: np.ndarray, radius: np.ndarray, codebook: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per bin (centre ``reps``, angular ``radius``): the nearest codeword to its centre,
    the cosine bound its normals' nearest codewords lie within, how many codewords do
    (its candidates) and, for the bins with more than one, ``-similarity`` to every
    codeword (rows of the ambiguous bins, in order). A block of bins at a time: no
    (bins x codewords) array but the ambiguous bins' rows."""
    n = len(reps)
    best = np.empty(n, dtype=np.intp)
    bound = np.empty(n)
    ncand = np.empty(n, dtype=np.intp)
    rows: list[np.ndarray] = []
    for s0 in range(0, n, _NEAREST_ROWS):
        sim = reps[s0 : s0 + _NEAREST_ROWS] @ codebook.T
        b = np.argmax(sim, axis=1)
        theta_best = np.arccos(np.clip(sim[np.arange(len(b)), b], -1.0, 1.0))
        bd = np.cos(np.minimum(theta_best + 2.0 * radius[s0 : s0 + len(b)] + 1e-6, np.pi))
        nc = (sim >= bd[:, None]).sum(axis=1)
        best[s0 : s0 + len(b)], bound[s0 : s0 + len(b)], ncand[s0 : s0 + len(b)] = b, bd, nc
        rows.append(-sim[nc > 1])
    sub = np.concatenate(rows) if rows else np.zeros((0, len(codebook)))
    return best, bound, ncand, sub


def assign(
    normals: np.ndarray,
    codebook: np.ndarray,
    bins: int = 384,
    *,
    dtype: type[np.integer[Any]] = np.intp,
) -> np.ndarray:
    """Exact nearest codeword (largest dot product) of each unit normal (M, 3), fast.

    For a bin of centre ``c`` whose normals lie within angle ``r`` of it, the nearest
    codeword of any of them is within ``theta_best(c) + 2 r`` of ``c``. A bin with a single
    such candidate (most bins: they are much smaller than a codeword's cell) gives its code
    to all its normals at once, through a table indexed by bin; only the normals of the
    other bins are tested, against their bin's candidates alone. Pixels are handled in
    blocks, so the only arrays the size of the input are the bins (int32) and the codes
    (``dtype``, which must hold ``len(codebook) - 1``: uint8 for a bank).
    """
    m = len(normals)
    if len(codebook) - 1 > np.iinfo(dtype).max:
        raise ValueError(f"{len(codebook)} codewords do not fit in {np.dtype(dtype)}")
    if m == 0:
        return np.zeros(0, dtype=dtype)
    flat, _, occupied, _, grid = _grid(normals, bins)
    reps, radius = _bin_centres(bins, occupied, grid)
    best, bound, ncand, sub = _bin_candidates(reps, radius, codebook)
    code_of_bin = np.zeros(bins * bins, dtype=dtype)
    code_of_bin[occupied] = best
    out: np.ndarray = np.empty(m, dtype=dtype)
    ambiguous = np.flatnonzero(ncand > 1)
    if ambiguous.size == 0:

        def codes(span: tuple[int, int]) -> None:
            for c in range(*span):  # np.take in chunks: no intp index the input's size
                chunk = slice(c * _CHUNK, (c + 1) * _CHUNK)
                np.take(code_of_bin, flat[chunk], out=out[chunk])

        in_threads(codes, -(-m // _CHUNK), normals.size)
        return out
    kmax = int(min(ncand[ambiguous].max(), len(codebook)))
    slot_of_bin = np.full(bins * bins, -1, dtype=np.int32)
    slot_of_bin[occupied[ambiguous]] = np.arange(ambiguous.size)
    cand = (
        np.argpartition(sub, kmax - 1, axis=1)[:, :kmax]
        if kmax < sub.shape[1]
        else (np.broadcast_to(np.arange(sub.shape[1]), sub.shape))
    )
    # A slot's own candidates first (in the order found): its other entries can be no
    # pixel's nearest codeword, so a pixel is tested against its bin's ncand alone.
    own = np.take_along_axis(sub, cand, axis=1) <= -bound[ambiguous, None]
    cand = np.take_along_axis(cand, np.argsort(~own, axis=1, kind="stable"), axis=1)
    ncand_of_slot = ncand[ambiguous]
    cand_t = [np.ascontiguousarray(cand[:, k]) for k in range(kmax)]  # candidate k per slot
    columns = [np.ascontiguousarray(codebook[:, j]) for j in range(3)]

    def chunks(span: tuple[int, int]) -> None:
        for c in range(*span):
            assign_chunk(c * _CHUNK)

    def assign_chunk(start: int) -> None:
        chunk = slice(start, start + _CHUNK)
        np.take(code_of_bin, flat[chunk], out=out[chunk])  # no intp index the input's size
        slots = slot_of_bin[flat[chunk]]
        px = np.flatnonzero(slots >= 0)
        if px.size == 0:
            return
        slots = slots[px]
        px += start
        rows = normals[px]  # one gather of whole normals, then their components
        v = [rows[:, j] for j in range(3)]
        # Candidate by candidate, one component at a time: 1-D gathers only.
        winner = cand_t[0][slots]
        top = columns[0][winner] * v[0] + columns[1][winner] * v[1] + columns[2][winner] * v[2]
        where: np.ndarray | None = None  # the pixels still tested (None: all of them)
        for k in range(1, kmax):
            if k >= 2:  # from the third candidate on, only the bins that have one
                keep = np.flatnonzero(ncand_of_slot[slots] > k)
                if keep.size == 0:
                    break
                slots, v = slots[keep], [x[keep] for x in v]
                where = keep if where is None else where[keep]
            ck = cand_t[k][slots]
            dot = columns[0][ck] * v[0] + columns[1][ck] * v[1] + columns[2][ck] * v[2]
            if where is None:
                better = dot > top
                np.copyto(winner, ck, where=better)
                np.maximum(top, dot, out=top)
            else:
                better = dot > top[where]
                winner[where[better]] = ck[better]
                top[where[better]] = dot[better]
        out[px] = winner

    in_threads(chunks, -(-m // _CHUNK), normals.size)
    return out
