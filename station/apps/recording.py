"""What the demo and the figures report: update costs as JSON, error statistics pooled.

Per-frame errors are ``error_stats`` against the station's reference (the same numbers
``Station.error`` gives and a script's ``expect error-...`` checks; ``ErrorStats.to_json``
is their JSON); ``ErrorPool`` adds the aggregate over many frames, whose
99th percentile cannot be had from per-frame percentiles, so it keeps a fine histogram of
the absolute differences instead of every one of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ErrorPool", "update_json"]

_BINS_PER_DN = 256  # histogram resolution of the pooled percentile: 1/256 DN
_TOP_DN = 256.0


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

    def add(self, frame: np.ndarray, reference: np.ndarray) -> None:
        """Pool ``|frame - reference|`` over all pixels (as ``Station.error``)."""
        diff = np.abs(frame.astype(np.float64) - reference).reshape(-1)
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
