"""Error of a device frame against the float64 reference, in 8-bit levels (DN)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ErrorStats", "error_stats", "wrong_side_share"]


@dataclass(frozen=True)
class ErrorStats:
    """RMS, 99th percentile and maximum of ``|frame - reference|`` in DN (unrounded reference,
    so a perfect device still shows the rounding floor of 0.29 DN RMS)."""

    rmse: float
    p99: float
    max: float

    def to_json(self) -> dict[str, float]:
        return {"rmse": round(self.rmse, 4), "p99": round(self.p99, 4), "max": round(self.max, 4)}

    def __str__(self) -> str:
        return f"rmse {self.rmse:.3f} DN, p99 {self.p99:.2f}, max {self.max:.2f}"


def error_stats(
    frame: np.ndarray, reference: np.ndarray, mask: np.ndarray | None = None
) -> ErrorStats:
    """Error statistics of a frame (uint8, (H, W, 3)) against a reference (float DN).

    Parameters
    ----------
    frame : ndarray uint8
        The device's picture, same shape as ``reference``.
    reference : ndarray float
        Unrounded DN from :func:`station.physics.reference.render_reference`.
    mask : ndarray bool (H, W), optional
        Pixels to include (default: all).

    Examples
    --------
    >>> error_stats(np.full((1, 1, 3), 10, np.uint8), np.full((1, 1, 3), 10.5)).max
    0.5
    """
    f = np.asarray(frame)
    r = np.asarray(reference)
    if f.shape != r.shape:
        raise ValueError(f"frame {f.shape} and reference {r.shape} differ in shape")
    # One float64 array of the differences, made in place (no float64 copy of the frame,
    # no second one for the absolute value, none for the percentile, which may reorder it
    # once the mean is taken): about a third of the memory on a 4096^2 frame.
    d = np.subtract(f, r, dtype=np.float64)
    np.abs(d, out=d)
    if mask is not None:
        d = d[np.asarray(mask, dtype=bool)]
    d = d.reshape(-1)
    if d.size == 0:
        return ErrorStats(0.0, 0.0, 0.0)
    rmse = float(np.sqrt(np.mean(d * d)))
    return ErrorStats(rmse, float(np.percentile(d, 99, overwrite_input=True)), float(d.max()))


def wrong_side_share(device: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> float:
    """Share of the picture's pixels whose shadow test lands on the other side: terrain
    pixels where the device lets through half the sun or more and the reference less, or
    the other way round (``device``, ``reference``: the visible share of the sun, (H, W)).

    Examples
    --------
    >>> wrong_side_share(np.array([[1.0, 0.0]]), np.array([[0.9, 0.6]]), np.ones((1, 2), bool))
    0.5
    """
    d = np.asarray(device, dtype=np.float64) >= 0.5
    r = np.asarray(reference, dtype=np.float64) >= 0.5
    m = np.asarray(mask, dtype=bool)
    return float(np.count_nonzero((d != r) & m) / max(m.size, 1))
