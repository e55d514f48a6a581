"""What the demo and the figures share: apply-and-record each aspect, pool errors, draw sheets.

Both sweep a session through a list of aspects; for each, ``Recording.record`` applies the
pending edits, reads the frame back from the device and measures it against the station's
float64 reference (``error_stats``, the same numbers ``Station.error`` gives and a script's
``expect error-...`` checks), so the two programs cannot drift apart in how a frame is
judged. ``ErrorPool`` adds the aggregate over many frames, whose 99th percentile cannot be
had from per-frame percentiles, so it keeps a fine histogram of the absolute differences
instead of every one of them. ``contact_sheet`` draws a grid of frames with matplotlib's
object API on the Agg canvas (no pyplot, no display needed); ``SheetLayout`` is all that
differs between the demo's sheet and the figures'.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from station.compiler.metrics import ErrorStats, error_stats
from station.controller import UpdateReport
from station.files.atomic import atomic_write
from station.sessions.api import Session

__all__ = [
    "ErrorPool",
    "Recording",
    "SheetLayout",
    "Take",
    "contact_sheet",
    "plan_json",
    "update_json",
]

_BINS_PER_DN = 256  # histogram resolution of the pooled percentile: 1/256 DN
_TOP_DN = 256.0


def update_json(report: UpdateReport) -> dict[str, Any]:
    """An ``UpdateReport`` as ``{"change", "wire": {bytes, luts, banks, passes}, "update_ms"}``."""
    wire = report.wire
    return {
        "change": str(report.change),
        "wire": {
            "bytes": wire.bytes,
            "luts": wire.luts,
            "banks": wire.banks,
            "passes": wire.passes,
        },
        "update_ms": round(float(report.update_ms), 3),
    }


def plan_json(plan: dict[str, Any]) -> dict[str, Any]:
    """The compiler's plan summary as plain JSON (values JSON cannot hold become strings)."""
    try:
        json.dumps(plan)
        return plan
    except TypeError:
        loaded: dict[str, Any] = json.loads(json.dumps(plan, default=str))
        return loaded


@dataclass
class ErrorPool:
    """Aggregate error statistics (DN) over many frames against their references."""

    squares: float = 0.0
    count: int = 0
    peak: float = 0.0
    histogram: np.ndarray = field(
        default_factory=lambda: np.zeros(int(_TOP_DN * _BINS_PER_DN) + 1, dtype=np.int64)
    )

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
        return {
            "rmse": round(math.sqrt(self.squares / self.count), 4),
            "p99": round(p99, 4),
            "max": round(self.peak, 4),
        }


@dataclass(frozen=True)
class Take:
    """One recorded aspect: the frame read back, its error and what the update cost."""

    frame: np.ndarray
    error: ErrorStats
    report: UpdateReport

    def update(self) -> dict[str, Any]:
        """The update's JSON record (``update_json``)."""
        return update_json(self.report)


@dataclass
class Recording:
    """A sweep through a session's aspects: ``record`` after editing each one.

    ``pool`` holds the error over every frame recorded so far.
    """

    session: Session
    pool: ErrorPool = field(default_factory=ErrorPool)

    def record(self) -> Take:
        """Apply the pending aspect, read its frame back and measure it (all pixels)."""
        report = self.session.apply()
        station = self.session.station
        frame = np.asarray(station.frame())
        reference = station.reference()  # once per frame: the error and the pool share it
        self.pool.add(frame, reference)
        return Take(frame, error_stats(frame, reference), report)


@dataclass(frozen=True)
class SheetLayout:
    """The geometry of a contact sheet (inches, points, dots per inch)."""

    columns: int
    panel_width: float
    panel_height: float
    title_height: float  #: added to the figure's height for the sheet's title
    dpi: int
    title_size: float = 10.0
    panel_title_size: float = 8.0
    top: float = 0.95  #: the panels' grid ends here (figure fraction), under the title


def contact_sheet(
    path: Path, images: Sequence[np.ndarray], titles: Sequence[str], title: str, layout: SheetLayout
) -> Path:
    """Draw ``images`` in a grid, each under its title, and save the sheet as ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not images or len(images) != len(titles):
        raise ValueError("a sheet needs at least one image and one title per image")
    cols = layout.columns
    rows = math.ceil(len(images) / cols)
    fig = Figure(
        figsize=(cols * layout.panel_width, rows * layout.panel_height + layout.title_height),
        dpi=layout.dpi,
    )
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=layout.title_size)
    for i, (image, text) in enumerate(zip(images, titles, strict=True)):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.imshow(image, interpolation="nearest")
        ax.set_title(text, fontsize=layout.panel_title_size)
        ax.set_axis_off()
    fig.tight_layout(rect=(0, 0, 1, layout.top))
    with atomic_write(path) as f:
        fig.savefig(f, format="png")
    return path
