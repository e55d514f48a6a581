"""Compiled loops of the horizon sweep (:mod:`station.scene.horizon` describes the method).

The sweep as loops over rows that keep each row's work in the cache: a 4096^2 grid in 64
sectors is about 10^9 cell-sectors, and each whole-array NumPy step over a 4096^2 float32
grid is a memory round trip (the NumPy formulation these loops replaced took 5-6 times
longer there). The arithmetic is that formulation's, in the same float32 order (the angles agree
within 1e-5 degree: the arctan here is a polynomial). The loops release the interpreter
(``nogil``), so the sectors run side by side in threads, and the compiled code is cached
on disk (``cache=True``: compiled once, in about 7 s, then loaded in a fraction of a
second).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: A grid or row the loops take (any dtype; the compiled code is typed by its arguments).
Grid = np.ndarray
_HALF_PI = 0.5 * math.pi
_TAN_3PI_8 = 2.414213562373095
_TAN_PI_8 = 0.4142135623730950


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _atan(x: float) -> float:  # pragma: no cover - compiled
    """arctan in float64 arithmetic with Cephes' single-precision polynomial (relative
    error about 1e-7: far below the 8-bit codes), branch-free enough to vectorise."""
    sign = 1.0
    if x < 0.0:
        x = -x
        sign = -1.0
    y0 = 0.0
    if x > _TAN_3PI_8:
        y0 = _HALF_PI
        x = -1.0 / x
    elif x > _TAN_PI_8:
        y0 = 0.25 * math.pi
        x = (x - 1.0) / (x + 1.0)
    z = x * x
    p = (
        ((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1
    ) * z * x + x
    return sign * (y0 + p)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _line_height(row: Grid, x: float, drop: float) -> np.float32:  # pragma: no cover
    """The height of a line where it crosses a row of the grid, at column ``x`` (linear
    along the row), less the curvature drop; -inf off the grid."""
    last = row.shape[0] - 1
    if x < 0.0 or x > last:
        return np.float32(-np.inf)
    j = int(x)
    if j >= last:
        v = float(row[last])
    else:
        a = float(row[j])
        v = (float(row[j + 1]) - a) * (x - j) + a
    return np.float32(v - drop)


@njit(cache=True, nogil=True, error_model="numpy")
def _row_lines(  # pragma: no cover
    row: Grid, sh: float, drop: float, base: int, count: int, out: Grid
) -> None:
    """``out[q]`` = :func:`_line_height` of line ``base + q`` on a row that the lines cross
    ``sh`` columns left of their number: the same values, in a loop that vectorises (the
    column of line ``base + q`` is ``j + q`` plus a fraction unless ``sh`` is nearly whole)."""
    last = row.shape[0] - 1
    neg = np.float32(-np.inf)
    x0 = base - sh
    f0 = x0 - math.floor(x0)
    if sh == math.floor(sh):  # whole columns: the row's own heights
        jb = int(x0)
        lo_q, hi_q = max(0, -jb), min(count - 1, last - jb)
        for q in range(count):
            out[q] = neg
        for q in range(lo_q, hi_q + 1):
            out[q] = np.float32(float(row[jb + q]) - drop)
    elif 1e-6 < f0 < 1.0 - 1e-6:  # the same whole part for every line
        jb = int(math.floor(x0))
        lo_q, hi_q = max(0, -jb), min(count - 1, last - 1 - jb)
        for q in range(count):
            out[q] = neg
        for q in range(lo_q, hi_q + 1):
            j = jb + q
            a = float(row[j])
            v = (float(row[j + 1]) - a) * (((base + q) - sh) - j) + a
            out[q] = np.float32(v - drop)
    else:
        for q in range(count):
            out[q] = _line_height(row, (base + q) - sh, drop)


@njit(cache=True, nogil=True, error_model="numpy")
def far(  # pragma: no cover
    g: Grid, s: float, step: float, curv: float, offsets: int, chunk: int, hz: Grid, hr: Grid
) -> None:
    """Into ``hz``, ``hr`` (``(n + 1) // 2`` rows, ``wc`` lines): the far horizon point
    (height, row) of every pair of rows of each line, a chunk of lines at a time with the
    lines innermost: line ``l`` crosses row ``i`` at column ``l - i s``
    (:func:`_line_height`; ``curv u^2`` the curvature drop at ``u`` metres along it).

    Level ``L`` of the pyramid pools blocks of ``2^L`` rows: the highest point of each
    block (its height and row: a real terrain point, so the horizon is never raised by the
    pooling) and the middle height of the block's cells as its viewer. From the top level
    down, each block takes its parent's far point and keeps the steepest, seen from its
    viewer, of that and of the blocks ``offsets - 1 .. 2 offsets - 1`` up the line (an
    octave of distance per level, the block at most a seventh of its distance).
    """
    n = g.shape[0]
    wc = hz.shape[1]
    sizes = []
    m = n
    size = 1
    while True:
        m = (m + 1) // 2
        size *= 2
        sizes.append(m)
        if m <= offsets or size >= n:
            break
    nlev = len(sizes)
    starts = np.zeros(nlev + 1, np.int64)
    for lev in range(nlev):
        starts[lev + 1] = starts[lev] + sizes[lev]
    total = starts[nlev]
    c_max = min(chunk, wc)
    pz_all = np.empty((total, c_max), np.float32)
    pr_all = np.empty((total, c_max), np.float32)
    vw_all = np.empty((total, c_max), np.float32)
    lo = np.empty((n, c_max), np.float32)
    hi = np.empty((n, c_max), np.float32)
    zs = np.empty((n, c_max), np.float32)  # the chunk's line heights
    nb0 = sizes[0]
    bz = np.empty((nb0, c_max), np.float32)
    br = np.empty((nb0, c_max), np.float32)
    sl = np.empty((nb0, c_max), np.float32)
    pbz = np.empty((nb0, c_max), np.float32)
    pbr = np.empty((nb0, c_max), np.float32)
    u = np.empty(nb0, np.float32)
    half = np.float32(0.5)
    neg = np.float32(-np.inf)
    top_rows = 2**nlev
    for a in range(0, wc, chunk):
        c = min(chunk, wc - a)
        for i in range(n):
            u_i = i * step
            drop = curv * u_i * u_i
            sh = i * s
            _row_lines(g[i], sh, drop, a, c, zs[i])
        for b in range(nb0):
            for q in range(c):
                hz[b, a + q] = neg
                hr[b, a + q] = np.float32(0.0)
        # the rows where these lines are on the grid, from a top-level block boundary:
        # the blocks above hold no terrain and no cell lies below (the same result)
        first, last = n, -1
        for i in range(n):
            if first == n:
                for q in range(c):
                    if np.isfinite(zs[i, q]):
                        first = i
                        break
            if last == -1:
                for q in range(c):
                    if np.isfinite(zs[n - 1 - i, q]):
                        last = n - 1 - i
                        break
            if first < n and last >= 0:
                break
        if last < first:
            continue
        r_0 = (first // top_rows) * top_rows
        nn = last + 1 - r_0
        m = nn
        for lev in range(nlev):
            m = (m + 1) // 2
            starts[lev + 1] = starts[lev] + m
        # level 1 from the lines themselves (rows 2b, 2b + 1; a missing odd row is -inf)
        for i in range(nn):
            for q in range(c):
                v = zs[r_0 + i, q]
                lo[i, q] = v if np.isfinite(v) else np.nan
                hi[i, q] = lo[i, q]
        prev_n = nn
        for lev in range(nlev):
            base = starts[lev]
            mb = starts[lev + 1] - starts[lev]
            pbase = starts[lev - 1] if lev > 0 else 0
            for b in range(mb):
                r0 = 2 * b
                r1 = r0 + 1
                for q in range(c):
                    if lev == 0:
                        z0 = zs[r_0 + r0, q]
                        p0 = np.float32(r_0 + r0)
                    else:
                        z0 = pz_all[pbase + r0, q]
                        p0 = pr_all[pbase + r0, q]
                    if r1 < prev_n:
                        if lev == 0:
                            z1 = zs[r_0 + r1, q]
                            p1 = np.float32(r_0 + r1)
                        else:
                            z1 = pz_all[pbase + r1, q]
                            p1 = pr_all[pbase + r1, q]
                        if z1 > z0:
                            z0 = z1
                            p0 = p1
                        l0, l1 = lo[r0, q], lo[r1, q]
                        h0, h1 = hi[r0, q], hi[r1, q]
                        lv = l1 if np.isnan(l0) else (l0 if np.isnan(l1) else min(l0, l1))
                        hv = h1 if np.isnan(h0) else (h0 if np.isnan(h1) else max(h0, h1))
                    else:
                        lv = lo[r0, q]
                        hv = hi[r0, q]
                    pz_all[base + b, q] = z0
                    pr_all[base + b, q] = p0
                    lo[b, q] = lv
                    hi[b, q] = hv
                    mid = (lv + hv) * half
                    vw_all[base + b, q] = mid if np.isfinite(mid) else np.float32(0.0)
            prev_n = mb
        # from the top level down: the parent's far point, then the blocks an octave up
        for lev in range(nlev - 1, -1, -1):
            base = starts[lev]
            nb = starts[lev + 1] - starts[lev]
            scale = np.float32(2.0 ** (lev + 1))
            b_0 = r_0 // 2 ** (lev + 1)
            for b in range(nb):
                u[b] = (np.float32(b + b_0) + half) * scale - half
            if lev == nlev - 1:
                for b in range(nb):
                    for q in range(c):
                        bz[b, q] = neg
                        br[b, q] = np.float32(0.0)
                        sl[b, q] = neg
            else:
                for b in range(nb):
                    for q in range(c):
                        z = pbz[b // 2, q]
                        r = pbr[b // 2, q]
                        bz[b, q] = z
                        br[b, q] = r
                        sl[b, q] = (z - vw_all[base + b, q]) / (u[b] - r)
            k_end = min(2 * offsets, nb)
            for b in range(nb):
                ub = u[b]
                vb = base + b
                for k in range(offsets - 1, k_end):
                    if b < k:
                        break
                    src = vb - k
                    for q in range(c):
                        pz = pz_all[src, q]
                        pr = pr_all[src, q]
                        cs = (pz - vw_all[vb, q]) / (ub - pr)
                        up = cs > sl[b, q]
                        sl[b, q] = cs if up else sl[b, q]
                        bz[b, q] = pz if up else bz[b, q]
                        br[b, q] = pr if up else br[b, q]
            for b in range(nb):
                for q in range(c):
                    pbz[b, q] = bz[b, q]
                    pbr[b, q] = br[b, q]
        for b in range(starts[1]):
            for q in range(c):
                hz[r_0 // 2 + b, a + q] = bz[b, q]
                hr[r_0 // 2 + b, a + q] = br[b, q]
    return


@njit(cache=True, nogil=True, error_model="numpy")
def _near_row(  # pragma: no cover
    top: Grid,
    low: Grid,
    me: Grid,
    best: Grid,
    b: int,
    fr: float,
    fc: float,
    inv: float,
    dd: float,
    cols: int,
) -> None:
    """One crossing of the near field for a row of cells: heights at row ``-a + fr``,
    column ``+ b + fc`` (bilinear between the rows ``top`` and ``low``)."""
    zero = np.float32(0.0)
    if fc > zero and fr > zero:
        for j in range(cols):
            t0 = top[b + j]
            t0 = t0 + (top[b + j + 1] - t0) * fc
            l0 = low[b + j]
            l0 = l0 + (low[b + j + 1] - l0) * fc
            t0 = t0 + (l0 - t0) * fr
            x = (t0 - me[j]) * inv - dd
            best[j] = x if x > best[j] else best[j]
    elif fc > zero:
        for j in range(cols):
            t0 = top[b + j]
            t0 = t0 + (top[b + j + 1] - t0) * fc
            x = (t0 - me[j]) * inv - dd
            best[j] = x if x > best[j] else best[j]
    elif fr > zero:
        for j in range(cols):
            t0 = top[b + j]
            t0 = t0 + (low[b + j] - t0) * fr
            x = (t0 - me[j]) * inv - dd
            best[j] = x if x > best[j] else best[j]
    else:
        for j in range(cols):
            x = (top[b + j] - me[j]) * inv - dd
            best[j] = x if x > best[j] else best[j]


@njit(cache=True, nogil=True, error_model="numpy")
def sweep_rows(  # pragma: no cover
    g: Grid,
    hz: Grid,
    hr: Grid,
    s: float,
    step: float,
    r_eff: float,
    curv: float,
    cr_a: Grid,
    cr_b: Grid,
    cr_fr: Grid,
    cr_fc: Grid,
    cr_inv: Grid,
    cr_drop: Grid,
    px: Grid,
    py: Grid,
    nz: Grid,
    sin_a: float,
    cos_a: float,
    sky: Grid,
    mask: Grid,
    deg: Grid,
) -> tuple[float, float]:
    """The near field, the far field's combine and the angle of every cell (``_sweep``),
    row by row; with ``sky`` (a float64 grid, or a 0x0 one for none) each cell's term of
    the sky-view integral in this azimuth is added to it (``px``, ``py``: the cell's
    gradients ``n_x / n_z``, ``n_y / n_z``; ``nz`` its normal's z). Returns the lowest and
    highest angle of the cells in ``mask`` (+inf, -inf: none)."""
    n, w = g.shape
    ncr = cr_a.shape[0]
    acc = np.empty(w, np.float32)
    dsum = np.empty(w, np.float32)
    wsum = np.empty(w, np.float32)
    zsum = np.empty(w, np.float32)
    zw = np.empty(w, np.float32)
    best = np.empty(w, np.float32)
    zrow = np.empty(w + 1, np.float32)  # the row's line heights, from line ``off``
    one = np.float32(1.0)
    zero = np.float32(0.0)
    tiny = np.float32(1e-3)
    nstep = np.float32(-step)
    to_deg = 180.0 / math.pi
    do_sky = sky.shape[0] > 0
    lows = np.full(w, np.inf, np.float32)
    highs = np.full(w, -np.inf, np.float32)
    for i in range(n):
        u_row = i * step
        zdrop = np.float32(u_row * u_row / (2.0 * r_eff))
        ucell = np.float32(u_row)
        cdrop = np.float32(u_row / r_eff)
        off = int(math.floor(i * s + 1e-9))
        frac = np.float32(i * s - off)
        hb = i >> 1
        _row_lines(g[i], i * s, curv * u_row * u_row, off, w + 1, zrow)
        for j in range(w):
            acc[j] = zero
            dsum[j] = zero
            wsum[j] = zero
            zsum[j] = zero
            zw[j] = zero
            best[j] = -np.inf
        for shift in range(2):
            weight = one - frac if shift == 0 else frac
            if not weight > zero:
                continue
            base = off + shift
            for j in range(w):
                lam = base + j
                zl = zrow[shift + j]
                pz = hz[hb, lam]
                on = np.isfinite(zl)
                ok = on and np.isfinite(pz)
                if not on:
                    zl = zero
                zsum[j] += weight * zl
                if on:
                    zw[j] += weight
                if not ok:
                    pz = zl
                du = max(hr[hb, lam] * nstep + ucell, tiny)
                if ok:
                    acc[j] += weight * ((pz - zl) / du)
                    dsum[j] += weight * du
                    wsum[j] += weight
        # the near field: the cell's own line at its crossings of the rows and columns
        for k in range(ncr):
            a = cr_a[k]
            if i < a:
                continue
            b = cr_b[k]
            fr = cr_fr[k]
            fc = cr_fc[k]
            cols = w - b - (1 if fc > zero else 0)
            low = g[i - a + 1] if fr > zero else g[i - a]
            _near_row(g[i - a], low, g[i], best, b, fr, fc, cr_inv[k], cr_drop[k], cols)
        for j in range(w):
            zc = g[i, j] - zdrop
            has = wsum[j] > zero
            ws = wsum[j] if has else one
            ds = dsum[j] if has else one
            zwj = zw[j] if zw[j] > zero else one
            f = (acc[j] + (zsum[j] / zwj - zc) * (ws * ws / ds)) / ws - cdrop
            f = f if has else -np.inf
            best[j] = f if f > best[j] else best[j]
        for j in range(w):
            t = float(best[j])
            d = np.float32(_atan(t) * to_deg)
            deg[i, j] = d
            inside = mask[i, j]
            lows[j] = d if inside and d < lows[j] else lows[j]
            highs[j] = d if inside and d > highs[j] else highs[j]
        if do_sky:
            # the sky starts at the highest of the horizon, the cell's plane and 0
            for j in range(w):
                dn_z = float(px[i, j]) * sin_a + float(py[i, j]) * cos_a  # (N . d) / n_z
                tt = max(float(best[j]), -dn_z, 0.0)
                hh = _atan(tt)
                c2 = 1.0 / (1.0 + tt * tt)
                sky[i, j] += float(nz[i, j]) * (
                    0.5 * c2 + dn_z * (0.25 * math.pi - 0.5 * hh - 0.5 * tt * c2)
                )
    vmin = np.inf
    vmax = -np.inf
    for j in range(w):
        vmin = min(vmin, lows[j])
        vmax = max(vmax, highs[j])
    return vmin, vmax


@njit(cache=True, nogil=True, error_model="numpy")
def add_view(dst: Grid, src: Grid) -> None:  # pragma: no cover
    """``dst += src`` for a turned view ``src`` (tiles, so a transposed read stays cached)."""
    n, w = dst.shape
    for i0 in range(0, n, 64):
        for j0 in range(0, w, 64):
            for i in range(i0, min(i0 + 64, n)):
                for j in range(j0, min(j0 + 64, w)):
                    dst[i, j] += src[i, j]


@njit(cache=True, nogil=True, error_model="numpy")
def copy_view(dst: Grid, src: Grid) -> None:  # pragma: no cover
    """``dst[...] = src`` for a turned view ``src``, in tiles."""
    n, w = dst.shape
    for i0 in range(0, n, 64):
        for j0 in range(0, w, 64):
            for i in range(i0, min(i0 + 64, n)):
                for j in range(j0, min(j0 + 64, w)):
                    dst[i, j] = src[i, j]


@njit(cache=True, nogil=True, error_model="numpy")
def encode(  # pragma: no cover
    values: Grid, lo: float, scale: float, levels: int, out: Grid
) -> None:
    """``uniform_codes(np.maximum(values, lo), lo, hi, levels)`` of float32 ``values`` into
    ``out``, in NumPy's arithmetic (the difference in float32, then float64 times
    ``scale = levels / (hi - lo)``); ``out`` may be a turned view (tiles, as
    :func:`copy_view`)."""
    n, w = values.shape
    lo32 = np.float32(lo)
    top = levels - 1.0
    for i0 in range(0, n, 64):
        for j0 in range(0, w, 64):
            for i in range(i0, min(i0 + 64, n)):
                for j in range(j0, min(j0 + 64, w)):
                    v = float(max(values[i, j], lo32) - lo32) * scale  # float32, as NumPy
                    out[i, j] = int(min(max(v, 0.0), top))
