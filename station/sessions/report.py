"""What the demo and the figures report: update costs and error statistics as JSON, pooled.

Per-frame errors come from the station (``Station.error``, the same numbers a script's
``expect error-...`` checks); ``ErrorPool`` adds the aggregate over many frames, whose
99th percentile cannot be had from per-frame percentiles, so it keeps a fine histogram of
the absolute differences instead of every one of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ErrorPool", "update_json", "stats_json"]

_BINS_PER_DN = 256  # histogram resolution of the pooled percentile: 1/256 DN
_TOP_DN = 256.0


def stats_json(stats: Any) -> dict[str, float]:
    """An ``ErrorStats`` (rmse, p99, max in DN) as a JSON object."""
    return {name: round(float(getattr(stats, name)), 4) for name in ("rmse", "p99", "max")}


def update_json(report: Any) -> dict[str, Any]:
    """An ``UpdateReport`` as ``{"change", "wire": {bytes, luts, banks, passes}, "update_ms"}``."""
    wire = report.wire
    return {
        "change": str(report.change),
        "wire": {name: int(getattr(wire, name)) for name in ("bytes", "luts", "banks", "passes")},
        "update_ms": round(float(report.update_ms), 3),
    }


@dataclass
class ErrorPool:
    """Aggregate error statistics (DN) over many frames against their references."""

    squares: float = 0.0
    count: int = 0
    peak: float = 0.0
    histogram: np.ndarray = field(
        default_factory=lambda: np.zeros(int(_TOP_DN * _BINS_PER_DN) + 1, dtype=np.int64))

    def add(self, frame: np.ndarray, reference: np.ndarray,
            mask: np.ndarray | None = None) -> None:
        """Pool ``|frame - reference|`` (over ``mask`` pixels when given)."""
        diff = np.abs(frame.astype(np.float64) - reference)
        if mask is not None:
            diff = diff[mask]
        diff = diff.reshape(-1)
        if diff.size == 0:
            return
        self.squares += float(np.dot(diff, diff))
        self.count += diff.size
        self.peak = max(self.peak, float(diff.max()))
        bins = np.minimum((diff * _BINS_PER_DN).astype(np.int64), self.histogram.size - 1)
        self.histogram += np.bincount(bins, minlength=self.histogram.size)

    def stats(self) -> dict[str, float]:
        """Pooled ``rmse``, ``p99`` (to 1/256 DN, rounded up) and ``max``."""
        if self.count == 0:
            return {"rmse": math.nan, "p99": math.nan, "max": math.nan}
        cumulative = np.cumsum(self.histogram)
        index = int(np.searchsorted(cumulative, 0.99 * self.count))
        p99 = min((index + 1) / _BINS_PER_DN, self.peak)
        return {"rmse": round(math.sqrt(self.squares / self.count), 4),
                "p99": round(p99, 4), "max": round(self.peak, 4)}
