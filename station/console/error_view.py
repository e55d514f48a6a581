"""The error view: |device - float64 reference| as a heat map, with RMS, p99 and max.

The model computes it on its own worker once the aspect has settled (``ErrorComputed``);
this widget only shows the array it was given, so it never slows the monitor.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QGroupBox, QLabel, QVBoxLayout, QWidget

__all__ = ["ErrorView"]


class ErrorView(QGroupBox):
    """Heat map (DN, 0 to the maximum) and the error figures."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Error vs float64 reference", parent)
        self.figures = QLabel("waiting for the aspect to settle")
        self.plot = pg.PlotWidget(background="#101010")
        self.plot.getPlotItem().hideAxis("bottom")
        self.plot.getPlotItem().hideAxis("left")
        self.plot.getPlotItem().hideButtons()
        self.plot.getPlotItem().getViewBox().setAspectLocked(True)
        self.plot.getPlotItem().getViewBox().invertY(True)  # north up, row 0 at the top
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setColorMap(pg.colormap.get("inferno"))
        self.plot.addItem(self.image)
        box = QVBoxLayout(self)
        box.addWidget(self.figures)
        box.addWidget(self.plot, 1)
        self.stats: object = None

    def show_error(self, event: object) -> None:
        stats = getattr(event, "stats", None)
        heat = np.asarray(getattr(event, "heatmap", np.zeros((1, 1), np.float32)))
        self.stats = stats
        rms = float(getattr(stats, "rmse", float("nan")))
        p99 = float(getattr(stats, "p99", float("nan")))
        mx = float(getattr(stats, "max", float("nan")))
        top = max(1.0, mx) if mx == mx else 1.0  # NaN-safe
        self.image.setImage(heat, levels=(0.0, top), autoLevels=False)
        self.figures.setText(f"RMS {rms:.2f}  p99 {p99:.2f}  max {mx:.2f} DN (black 0, white max)")
