"""Uniform quantisation on 8 (or 16) bits: the range a coding spans, codes and cell centres.

Shared by the bank codings (``station.scene.codings``) and the normal palette's histogram
grid (``station.scene.palette``). Uniform codings are cell-centred: code ``k`` covers
``[lo + k step, lo + (k + 1) step)`` and decodes to the cell centre, i.e. the nearest level.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BLOCK_VALUES",
    "padded_bounds",
    "padded_range",
    "uniform_centres",
    "uniform_codes",
    "uniform_codes_into",
]

#: Values quantised per block by :func:`uniform_codes` (a float64 scratch of 512 KiB).
BLOCK_VALUES = 1 << 16


def padded_range(values: np.ndarray) -> tuple[float, float]:
    """(min, max) of ``values`` with a strictly positive width (a flat scene gets a tiny one).

    Examples
    --------
    >>> padded_range(np.array([2.0, 5.0]))
    (2.0, 5.0)
    >>> lo, hi = padded_range(np.array([3.0, 3.0])); hi > lo
    True
    """
    if values.size == 0:
        return (-1.0, 1.0)
    return padded_bounds(float(values.min()), float(values.max()))


def padded_bounds(lo: float, hi: float) -> tuple[float, float]:
    """:func:`padded_range` of values whose min and max are ``lo`` and ``hi`` (found by a
    pass of the caller's, e.g. block by block)."""
    pad = 1e-9 * max(1.0, abs(lo), abs(hi))
    if hi - lo < pad:
        lo, hi = lo - pad, hi + pad
    return lo, hi


def uniform_codes(values: np.ndarray, lo: float, hi: float, levels: int) -> np.ndarray:
    """The code (0 .. levels - 1) of each value: uint8 up to 256 levels, else uint16.

    Computed in float64 over blocks of the leading axis (about :data:`BLOCK_VALUES` values
    each) into the integer result, so no float temporary the size of ``values`` is made.
    """
    v = np.asarray(values)
    codes: np.ndarray = np.empty(v.shape, dtype=np.uint8 if levels <= 256 else np.uint16)
    if v.size == 0:
        return codes
    if v.ndim == 0:
        return uniform_codes(v.reshape(1), lo, hi, levels).reshape(())
    per_row = max(1, v.size // v.shape[0])
    step = max(1, BLOCK_VALUES // per_row)
    buf = np.empty((min(step, v.shape[0]),) + v.shape[1:], dtype=np.float64)
    for r0 in range(0, v.shape[0], step):
        r1 = min(r0 + step, v.shape[0])
        uniform_codes_into(v[r0:r1], lo, hi, levels, codes[r0:r1], buf[: r1 - r0])
    return codes


def uniform_codes_into(
    values: np.ndarray, lo: float, hi: float, levels: int, out: np.ndarray, scratch: np.ndarray
) -> None:
    """:func:`uniform_codes` of one block into ``out`` (integer, the block's shape), with
    ``scratch`` (float64, the same shape; may be ``values`` itself, which is then lost)."""
    np.subtract(values, lo, out=scratch)
    scratch *= levels / (hi - lo)
    np.clip(scratch, 0, levels - 1, out=scratch)  # before the cast: truncation = floor
    out[...] = scratch


def uniform_centres(lo: float, hi: float, levels: int) -> np.ndarray:
    """(levels,) the value each code decodes to: the centre of its cell."""
    centres: np.ndarray = lo + (np.arange(levels) + 0.5) * ((hi - lo) / levels)
    return centres
