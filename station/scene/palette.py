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
for its bin (triangle inequality on angles), not all 256.
"""

from __future__ import annotations

import numpy as np

from station.scene.quantise import padded_range

__all__ = ["normal_histogram", "fit_codebook", "assign"]

_CHUNK = 1 << 19  # normals per block of the exact test in ``assign``
_BLOCK = 1 << 16  # normals per block of the binning


def _ranges(normals: np.ndarray) -> tuple[float, float, float, float]:
    """(xl, xh, yl, yh): the padded range of the normals' x and y components."""
    (xl, xh), (yl, yh) = padded_range(normals[:, 0]), padded_range(normals[:, 1])
    return xl, xh, yl, yh


def _flat_bins(
    normals: np.ndarray, bins: int, grid: tuple[float, float, float, float]
) -> np.ndarray:
    """The flat (nx, ny) bin ``ix * bins + iy`` of every normal (M,), int32, computed in
    blocks of :data:`_BLOCK` normals (no float or intp temporary the size of the input)."""
    xl, yl, sx, sy = grid
    m = len(normals)
    flat = np.empty(m, dtype=np.int32)
    fx = np.empty(min(m, _BLOCK))
    fy = np.empty(min(m, _BLOCK))
    iy = np.empty(min(m, _BLOCK), dtype=np.int32)
    for start in range(0, m, _BLOCK):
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


def _lloyd(
    points: np.ndarray, weights: np.ndarray, centres: np.ndarray, fixed: np.ndarray, iterations: int
) -> np.ndarray:
    """Weighted spherical Lloyd iterations; ``fixed`` codewords do not move."""
    k = len(centres)
    wp = points * weights[:, None]
    p32 = points.astype(np.float32)
    for _ in range(iterations):
        label = np.argmax(p32 @ np.ascontiguousarray(centres.T, dtype=np.float32), axis=1)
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
        sim = (p32 @ np.ascontiguousarray(centres.T, dtype=np.float32)).max(axis=1)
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


def assign(normals: np.ndarray, codebook: np.ndarray, bins: int = 384) -> np.ndarray:
    """Exact nearest codeword (largest dot product) of each unit normal (M, 3), fast.

    For a bin of centre ``c`` whose normals lie within angle ``r`` of it, the nearest
    codeword of any of them is within ``theta_best(c) + 2 r`` of ``c``. A bin with a single
    such candidate (most bins: they are much smaller than a codeword's cell) gives its code
    to all its normals at once, through a table indexed by bin; only the normals of the
    other bins are tested, against their bin's candidates alone. Pixels are handled in
    blocks, so the only arrays the size of the input are the bins (int32) and the codes.
    """
    m = len(normals)
    if m == 0:
        return np.zeros(0, dtype=np.intp)
    flat, _, occupied, _, grid = _grid(normals, bins)
    reps, radius = _bin_centres(bins, occupied, grid)
    sim = reps @ codebook.T
    best = np.argmax(sim, axis=1)
    theta_best = np.arccos(np.clip(sim[np.arange(len(reps)), best], -1.0, 1.0))
    bound = np.cos(np.minimum(theta_best + 2.0 * radius + 1e-6, np.pi))
    ncand = (sim >= bound[:, None]).sum(axis=1)
    code_of_bin = np.zeros(bins * bins, dtype=np.intp)
    code_of_bin[occupied] = best
    out: np.ndarray = code_of_bin[flat]
    ambiguous = np.flatnonzero(ncand > 1)
    if ambiguous.size == 0:
        return out
    kmax = int(min(ncand[ambiguous].max(), len(codebook)))
    slot_of_bin = np.full(bins * bins, -1, dtype=np.int32)
    slot_of_bin[occupied[ambiguous]] = np.arange(ambiguous.size)
    sub = -sim[ambiguous]
    cand = (
        np.argpartition(sub, kmax - 1, axis=1)[:, :kmax]
        if kmax < sub.shape[1]
        else (np.broadcast_to(np.arange(sub.shape[1]), sub.shape))
    )
    cand_t = [np.ascontiguousarray(cand[:, k]) for k in range(kmax)]  # candidate k per slot
    columns = [np.ascontiguousarray(codebook[:, j]) for j in range(3)]
    for start in range(0, m, _CHUNK):
        slots = slot_of_bin[flat[start : start + _CHUNK]]
        px = np.flatnonzero(slots >= 0)
        if px.size == 0:
            continue
        slots = slots[px]
        px += start
        v = [normals[px, j] for j in range(3)]
        # Candidate by candidate, one component at a time: 1-D gathers only.
        winner = cand_t[0][slots]
        top = columns[0][winner] * v[0] + columns[1][winner] * v[1] + columns[2][winner] * v[2]
        for k in range(1, kmax):
            ck = cand_t[k][slots]
            dot = columns[0][ck] * v[0] + columns[1][ck] * v[1] + columns[2][ck] * v[2]
            better = dot > top
            np.copyto(winner, ck, where=better)
            np.maximum(top, dot, out=top)
        out[px] = winner
    return out
