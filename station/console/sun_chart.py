"""The sun chart: the sun's path for the day at the place, the sun now, the horizon.

An alt-az plot (pyqtgraph): azimuth 0..360 degrees along x (north at both ends, south in
the middle), apparent elevation up.  The path is recomputed only when the day or the place
changes (145 positions, under a millisecond).  A click (or drag) on the chart puts the sun
there: the operator points at the sky.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime, timedelta

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QWidget

from station.physics.sun import sun_position

__all__ = ["SunChart", "day_path"]


def day_path(day: datetime, lat: float, lon: float, step_min: int = 10) -> np.ndarray:
    """(N, 2) azimuth, elevation every ``step_min`` of the UTC day of ``day``."""
    start = datetime(day.year, day.month, day.day, tzinfo=UTC)
    pts = [
        sun_position(start + timedelta(minutes=m), lat, lon)
        for m in range(0, 24 * 60 + 1, step_min)
    ]
    return np.array([(p.azimuth, p.elevation) for p in pts], dtype=np.float64)


class SunChart(pg.PlotWidget):  # type: ignore[misc]  # pyqtgraph has no type hints
    """Alt-az chart; ``point(az, el)`` is called when the operator clicks the sky."""

    def __init__(
        self, point: Callable[[float, float], None] | None = None, parent: QWidget | None = None
    ) -> None:
        super().__init__(parent=parent, background="#101010")
        self._point = point
        self._key: tuple[object, ...] | None = None
        item = self.getPlotItem()
        item.setLabel("bottom", "azimuth (deg, N=0 E=90)")
        item.setLabel("left", "elevation (deg)")
        item.setXRange(0, 360, padding=0)
        item.setYRange(-30, 90, padding=0)
        item.showGrid(x=True, y=True, alpha=0.25)
        item.setMouseEnabled(x=False, y=False)
        item.hideButtons()
        item.addLine(y=0, pen=pg.mkPen("#7a5c2e", width=2))  # the horizon
        self.path = item.plot([], [], pen=pg.mkPen("#d0a040", width=1.5))
        self.sun = item.plot(
            [], [], pen=None, symbol="o", symbolSize=12, symbolBrush="#ffd040", symbolPen="w"
        )
        self.setMinimumHeight(160)

    def show_sun(
        self, az: float, el: float, day: datetime | None, place: tuple[float, float]
    ) -> None:
        """The sun now; the day's path when ``day`` is given (recomputed if it changed)."""
        self.sun.setData([az % 360.0], [el])
        key = None if day is None else (day.date(), round(place[0], 3), round(place[1], 3))
        if key != self._key:
            self._key = key
            if day is None:
                self.path.setData([], [])
            else:
                p = day_path(day, *place)
                az_ = p[:, 0].copy()
                jumps = np.abs(np.diff(az_)) > 180  # break the line where it wraps at north
                el_ = p[:, 1].copy()
                connect = np.ones(len(az_), dtype=bool)
                connect[:-1][jumps] = False
                self.path.setData(az_, el_, connect=connect)

    def mousePressEvent(self, ev: QMouseEvent) -> None:  # noqa: N802
        if ev.button() == Qt.MouseButton.LeftButton:
            self._point_at(ev.position())
        super().mousePressEvent(ev)

    def mouseMoveEvent(self, ev: QMouseEvent) -> None:  # noqa: N802
        if ev.buttons() & Qt.MouseButton.LeftButton:
            self._point_at(ev.position())
        super().mouseMoveEvent(ev)

    def _point_at(self, pos: QPointF) -> None:
        if self._point is None:
            return
        vb = self.getPlotItem().getViewBox()
        scene_pos = self.mapToScene(pos.toPoint())
        if not vb.sceneBoundingRect().contains(scene_pos):
            return
        p = vb.mapSceneToView(scene_pos)
        self._point(float(p.x()) % 360.0, float(max(-90.0, min(90.0, p.y()))))
