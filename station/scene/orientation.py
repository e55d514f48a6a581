"""Surface orientation by Horn's 3x3 method, and the gdaldem-style hillshade built on it.

Conventions (CONTRACTS): x east, y north, z up; row 0 of a grid is north, so the north
derivative takes the rows in reverse. Horn (1981) weights the centre row/column twice:

    dz/dx = ((z3 + 2 z6 + z9) - (z1 + 2 z4 + z7)) / (8 cell_x)
    dz/dy = ((z1 + 2 z2 + z3) - (z7 + 2 z8 + z9)) / (8 cell_y)     (z1 z2 z3 = north row)

and the unit normal is (-dz/dx, -dz/dy, 1) normalised. Edges: the grid is padded by linear
extrapolation (``2 a - b``), which is what ``gdaldem -compute_edges`` does and which keeps
a plane exact up to the border; ``edges="replicate"`` repeats the border instead.

Speed and memory: the grid is processed in blocks of rows small enough for the processor's
cache (:data:`BLOCK_CELLS` cells), each padded into a scratch buffer with its two halo rows,
so every NumPy pass runs at cache speed and the only arrays the size of the DEM are the
results. Large grids are split between two threads (``station.scene.parallel``):
:func:`horn_normals` by halves, :func:`hillshade_rows` by alternate strips, the results
bit for bit those of one thread. Precision: the normals (stored float64 attributes, the
renderer's reference) and :func:`hillshade`'s default are float64;
``hillshade(..., dtype=np.float32)`` is for an 8-bit result, where float32's 1e-7 relative
error (about 3e-5 DN) only matters for a value within that of a rounding boundary (x.5 DN).
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Literal

import numpy as np

from station.physics.sun import sun_vector
from station.scene.parallel import in_threads, ordered_strips

__all__ = [
    "BLOCK_CELLS",
    "horn_gradients",
    "horn_normals",
    "hillshade",
    "hillshade_rows",
]

Edges = Literal["extrapolate", "replicate"]

#: Cells per row block: 64 Ki cells of scratch per buffer (256 KiB in float32, 512 KiB in
#: float64) stays in the L2 cache with the few buffers a block needs.
BLOCK_CELLS = 1 << 16
_STRIP_CELLS = 1 << 20  # cells per strip :func:`hillshade_rows` yields (shaded by a thread)


def _check(elevation: np.ndarray, edges: Edges) -> np.ndarray:
    z = np.asarray(elevation)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"elevation must be 2-D with both sides >= 2, got {z.shape}")
    if edges not in ("extrapolate", "replicate"):
        raise ValueError(f"edges must be 'extrapolate' or 'replicate', not {edges!r}")
    return z


def _horn_blocks(
    z: np.ndarray,
    cell_x: float,
    cell_y: float,
    z_factor: float,
    edges: Edges,
    dtype: type[np.floating],
    rows: int | None = None,
    spans: Sequence[tuple[int, int]] | None = None,
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """Horn's (dz/dx, dz/dy) of the row blocks ``[r0, r1)`` of ``z`` (of its row ranges
    ``spans`` in turn, default all its rows), in ``dtype``.

    Yields ``(r0, r1, dzdx, dzdy)``; the two arrays are scratch buffers reused for the
    next block, so the caller uses them (in place if it likes) before asking for it.
    """
    h, w = z.shape
    step = max(1, min(h, rows if rows is not None else BLOCK_CELLS // (w + 2)))
    s_buf = np.empty((step + 2, w + 2), dtype=dtype)  # the block with its halo, padded
    c_buf = np.empty((step + 2, w), dtype=dtype)  # east - west, per padded row
    r_buf = np.empty((step, w + 2), dtype=dtype)  # north - south, per padded column
    gx_buf = np.empty((step, w), dtype=dtype)
    gy_buf = np.empty((step, w), dtype=dtype)
    kx, ky = 1.0 / (8.0 * cell_x), 1.0 / (8.0 * cell_y)
    extrapolate = edges == "extrapolate"
    starts = [(r0, last) for first, last in (spans or [(0, h)]) for r0 in range(first, last, step)]
    for r0, last in starts:
        r1 = min(r0 + step, last)
        n = r1 - r0
        s = s_buf[: n + 2]
        # Padded row a holds grid row a - 1 of the block's rows r0 - 1 .. r1 (the halo).
        lo, hi = max(r0 - 1, 0), min(r1 + 1, h)
        inner = s[lo - (r0 - 1) : hi - (r0 - 1), 1:-1]
        if z_factor != 1.0:
            np.multiply(z[lo:hi], z_factor, out=inner)
        else:
            inner[...] = z[lo:hi]
        if r0 == 0:
            if extrapolate:
                np.subtract(2.0 * s[1, 1:-1], s[2, 1:-1], out=s[0, 1:-1])
            else:
                s[0, 1:-1] = s[1, 1:-1]
        if r1 == h:
            if extrapolate:
                np.subtract(2.0 * s[-2, 1:-1], s[-3, 1:-1], out=s[-1, 1:-1])
            else:
                s[-1, 1:-1] = s[-2, 1:-1]
        if extrapolate:
            np.subtract(2.0 * s[:, 1], s[:, 2], out=s[:, 0])
            np.subtract(2.0 * s[:, -2], s[:, -3], out=s[:, -1])
        else:
            s[:, 0] = s[:, 1]
            s[:, -1] = s[:, -2]
        # Separable: a [1, 2, 1] smoothing across, a central difference along.
        cols = c_buf[: n + 2]
        np.subtract(s[:, 2:], s[:, :-2], out=cols)
        gx = gx_buf[:n]
        np.add(cols[0:n], cols[1 : n + 1], out=gx)
        gx += cols[1 : n + 1]
        gx += cols[2 : n + 2]
        gx *= kx
        rws = r_buf[:n]
        np.subtract(s[0:n], s[2 : n + 2], out=rws)
        gy = gy_buf[:n]
        np.add(rws[:, 0:w], rws[:, 1 : w + 1], out=gy)
        gy += rws[:, 1 : w + 1]
        gy += rws[:, 2 : w + 2]
        gy *= ky
        yield r0, r1, gx, gy


def horn_gradients(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    z_factor: float = 1.0,
    *,
    edges: Edges = "extrapolate",
) -> tuple[np.ndarray, np.ndarray]:
    """Horn's 3x3 estimate of (dz/dx, dz/dy), x east and y north, in metres per metre.

    Parameters
    ----------
    elevation : (H, W) array
        North-up grid (row 0 north), H, W >= 2.
    cell_x, cell_y : float
        East-west and north-south spacing in the elevation's horizontal unit (metres).
    z_factor : float
        Vertical exaggeration (elevations are multiplied by it).
    edges : {"extrapolate", "replicate"}
        How the border cells get their missing neighbours.

    Returns
    -------
    dzdx, dzdy : (H, W) float64
    """
    z = _check(elevation, edges)
    dzdx = np.empty(z.shape, dtype=np.float64)
    dzdy = np.empty(z.shape, dtype=np.float64)
    for r0, r1, gx, gy in _horn_blocks(z, cell_x, cell_y, z_factor, edges, np.float64):
        dzdx[r0:r1] = gx
        dzdy[r0:r1] = gy
    return dzdx, dzdy


def horn_normals(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    z_factor: float = 1.0,
    *,
    edges: Edges = "extrapolate",
) -> np.ndarray:
    """Unit surface normals (H, W, 3) float64 in the world frame (x east, y north, z up).

    ``N = (-dz/dx, -dz/dy, 1) / |.|`` with Horn's gradients; ``nz > 0`` everywhere. Float64:
    the normals are the scene's stored reference attributes, and the finest coding
    (pair88, 256 levels of each slope) must be judged against something finer than it.

    Examples
    --------
    >>> z = np.add.outer(np.zeros(4), np.arange(5.0))  # rises to the east, 1 m per cell
    >>> horn_normals(z, 1.0, 1.0)[2, 2].round(4)
    array([-0.7071, -0.    ,  0.7071])
    """
    z = _check(elevation, edges)
    n = np.empty(z.shape + (3,), dtype=np.float64)

    def rows(span: tuple[int, int]) -> None:
        inv: np.ndarray | None = None
        blocks = _horn_blocks(z, cell_x, cell_y, z_factor, edges, np.float64, spans=[span])
        for r0, r1, gx, gy in blocks:
            if inv is None or inv.shape != gx.shape:
                inv, tmp = np.empty_like(gx), np.empty_like(gx)
            np.multiply(gx, gx, out=inv)
            np.multiply(gy, gy, out=tmp)
            inv += tmp
            inv += 1.0
            np.sqrt(inv, out=inv)
            np.divide(-1.0, inv, out=inv)  # -1 / |(-p, -q, 1)|
            block = n[r0:r1]
            np.multiply(gx, inv, out=block[..., 0])
            np.multiply(gy, inv, out=block[..., 1])
            np.negative(inv, out=block[..., 2])

    in_threads(rows, z.shape[0], z.size)
    return n


def hillshade_rows(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
    z_factor: float = 1.0,
    *,
    compute_edges: bool = False,
    dtype: type[np.floating] = np.float64,
) -> Generator[tuple[int, int, np.ndarray], None, None]:
    """:func:`hillshade` a block of rows at a time: yields ``(r0, r1, rows)``.

    ``rows`` is ``hillshade(...)[r0:r1]`` in a buffer reused for the next block (copy or
    write it out before asking for that), so a picture can be written as it is shaded,
    with no array of its size in memory.
    """
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 or float64, not {dtype!r}")
    z = _check(elevation, "extrapolate")
    h, w = z.shape
    sun = tuple(float(v) for v in sun_vector(azimuth_deg, altitude_deg))

    def shader(spans: Sequence[tuple[int, int]]) -> Callable[[int, int, np.ndarray], None]:
        """Shades ``[r0, r1)`` (the next of ``spans``) into ``out``; its own scratch."""
        blocks = _horn_blocks(z, cell_x, cell_y, z_factor, "extrapolate", dtype, spans=spans)
        den = np.empty((max(1, BLOCK_CELLS // (w + 2)), w), dtype=dtype)
        tmp = np.empty_like(den)

        def shade(r0: int, r1: int, out: np.ndarray) -> None:
            done = r0
            while done < r1:
                b0, b1, gx, gy = next(blocks)
                _shade(gx, gy, den[: b1 - b0], tmp[: b1 - b0], sun, out[b0 - r0 : b1 - r0])
                done = b1

        return shade

    step = max(1, min(h, _STRIP_CELLS // w))
    strips = [(r0, min(r0 + step, h)) for r0 in range(0, h, step)]
    for r0, r1, out in ordered_strips(strips, (step, w), dtype, shader, z.size):
        if not compute_edges:  # the outer ring is nodata, as gdaldem leaves it
            out[:, 0] = out[:, -1] = 0.0
            if r0 == 0:
                out[0] = 0.0
            if r1 == h:
                out[r1 - r0 - 1] = 0.0
        yield r0, r1, out


def _shade(
    gx: np.ndarray,
    gy: np.ndarray,
    den: np.ndarray,
    tmp: np.ndarray,
    sun: tuple[float, ...],
    out: np.ndarray,
) -> None:
    """``1 + 254 max(0, S.N)`` of Horn's gradients (consumed) into ``out``."""
    sx, sy, sz = sun
    np.multiply(gx, gx, out=den)
    np.multiply(gy, gy, out=tmp)
    den += tmp
    den += 1.0
    np.sqrt(den, out=den)
    gx *= sx
    gy *= sy
    gx += gy
    np.subtract(sz, gx, out=gx)  # Sz - Sx dz/dx - Sy dz/dy
    gx /= den
    np.maximum(gx, 0.0, out=gx)
    np.multiply(gx, 254.0, out=out)
    out += 1.0


def hillshade(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
    z_factor: float = 1.0,
    *,
    compute_edges: bool = False,
    dtype: type[np.floating] = np.float64,
) -> np.ndarray:
    """gdaldem-style hillshade: ``1 + 254 max(0, S.N)`` on Horn's normal, unrounded.

    As ``gdaldem hillshade`` (DESIGN section 8): values 1..255 on the terrain and the outer
    ring of cells 0 (nodata) unless ``compute_edges``, in which case the border uses the
    linearly extrapolated neighbours as ``-compute_edges`` does. ``S.N`` is computed as
    ``(Sz - Sx dz/dx - Sy dz/dy) / sqrt(1 + dz/dx^2 + dz/dy^2)`` in row blocks, never
    forming the normals. ``dtype``: float64 (the reference, default) or float32 (for an
    8-bit picture: half the memory traffic).
    """
    z = _check(elevation, "extrapolate")
    result = np.empty(z.shape, dtype=dtype)
    for r0, r1, rows in hillshade_rows(
        z,
        cell_x,
        cell_y,
        azimuth_deg,
        altitude_deg,
        z_factor,
        compute_edges=compute_edges,
        dtype=dtype,
    ):
        result[r0:r1] = rows
    return result
