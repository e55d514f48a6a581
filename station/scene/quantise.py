"""Uniform quantisation on 8 (or 16) bits: the range a coding spans, codes and cell centres.

Shared by the bank codings (``station.scene.codings``) and the normal palette's histogram
grid (``station.scene.palette``). Uniform codings are cell-centred: code ``k`` covers
``[lo + k step, lo + (k + 1) step)`` and decodes to the cell centre, i.e. the nearest level.
"""

from __future__ import annotations

import numpy as np

__all__ = ["padded_range", "uniform_centres", "uniform_codes"]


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
    lo, hi = float(values.min()), float(values.max())
    pad = 1e-9 * max(1.0, abs(lo), abs(hi))
    if hi - lo < pad:
        lo, hi = lo - pad, hi + pad
    return lo, hi


def uniform_codes(values: np.ndarray, lo: float, hi: float, levels: int) -> np.ndarray:
    """The code (0 .. levels - 1) of each value: uint8 up to 256 levels, else uint16."""
    k = np.subtract(values, lo)
    k *= levels / (hi - lo)
    np.clip(k, 0, levels - 1, out=k)  # before the cast: truncation = floor for k >= 0
    codes: np.ndarray = k.astype(np.uint8 if levels <= 256 else np.uint16)
    return codes


def uniform_centres(lo: float, hi: float, levels: int) -> np.ndarray:
    """(levels,) the value each code decodes to: the centre of its cell."""
    centres: np.ndarray = lo + (np.arange(levels) + 0.5) * ((hi - lo) / levels)
    return centres
