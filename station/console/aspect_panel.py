"""The aspect panel: date, time, place or the sun directly, haze, albedo, light, method.

The panel mirrors the model's desired aspect (``show``, with the widgets' signals blocked
so mirroring never echoes back) and turns every operator edit into one ``model.change``.
Visibility is a logarithmic slider from 0.3 km to 100 km; its top notch is "no haze".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QButtonGroup,
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QRadioButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from station.aspect import ALBEDO_MODES, METHODS, Aspect

__all__ = ["AspectPanel", "visibility_from_slider", "slider_from_visibility"]

VIS_STEPS = 100
VIS_LOG_MIN, VIS_LOG_MAX = math.log10(0.3), 2.0
YEAR = 2026  #: the year of the day-of-year slider when the aspect has no date


def visibility_from_slider(value: int) -> float:
    """Slider notch -> km (the top notch is no haze, ``inf``)."""
    if value >= VIS_STEPS:
        return math.inf
    return float(10 ** (VIS_LOG_MIN + (VIS_LOG_MAX - VIS_LOG_MIN) * value / VIS_STEPS))


def slider_from_visibility(km: float) -> int:
    if math.isinf(km):
        return VIS_STEPS
    f = (math.log10(max(km, 1e-3)) - VIS_LOG_MIN) / (VIS_LOG_MAX - VIS_LOG_MIN)
    return max(0, min(VIS_STEPS - 1, round(f * VIS_STEPS)))


def _slider(lo: int, hi: int) -> QSlider:
    s = QSlider(Qt.Orientation.Horizontal)
    s.setRange(lo, hi)
    return s


def _spin(lo: float, hi: float, step: float, decimals: int = 2) -> QDoubleSpinBox:
    s = QDoubleSpinBox()
    s.setRange(lo, hi)
    s.setSingleStep(step)
    s.setDecimals(decimals)
    s.setKeyboardTracking(False)
    return s


class AspectPanel(QGroupBox):
    """Edits the aspect through ``change(**fields)`` (the model's)."""

    def __init__(
        self,
        change: Callable[..., None],
        place: tuple[float, float] = (36.7, -84.4),
        parent: QWidget | None = None,
    ) -> None:
        super().__init__("Aspect", parent)
        self._change = change
        self._place = place
        self._aspect: Aspect | None = None
        form = QFormLayout()
        self.by_time = QRadioButton("date and time")
        self.by_sun = QRadioButton("sun direct")
        group = QButtonGroup(self)
        group.addButton(self.by_time)
        group.addButton(self.by_sun)
        row = QHBoxLayout()
        row.addWidget(self.by_time)
        row.addWidget(self.by_sun)
        form.addRow("sun by", row)
        self.day = _slider(1, 365)
        self.day_label = QLabel()
        form.addRow(self.day_label, self.day)
        self.minute = _slider(0, 24 * 60 - 1)
        self.time_label = QLabel()
        form.addRow(self.time_label, self.minute)
        self.lat = _spin(-90, 90, 0.1, 3)
        self.lon = _spin(-180, 360, 0.1, 3)
        place_row = QHBoxLayout()
        place_row.addWidget(self.lat)
        place_row.addWidget(self.lon)
        form.addRow("lat / lon", place_row)
        self.az = _spin(0, 360, 1.0, 1)
        self.az.setWrapping(True)
        self.el = _spin(-90, 90, 0.5, 1)
        sun_row = QHBoxLayout()
        sun_row.addWidget(self.az)
        sun_row.addWidget(self.el)
        form.addRow("sun az / el", sun_row)
        self.visibility = _slider(0, VIS_STEPS)
        self.vis_label = QLabel()
        form.addRow(self.vis_label, self.visibility)
        self.albedo = QComboBox()
        self.albedo.addItems(list(ALBEDO_MODES))
        self.monochrome = QCheckBox("monochrome")
        alb_row = QHBoxLayout()
        alb_row.addWidget(self.albedo)
        alb_row.addWidget(self.monochrome)
        form.addRow("albedo", alb_row)
        self.shadows = QCheckBox("cast shadows")
        self.skylight = QCheckBox("sky light")
        light_row = QHBoxLayout()
        light_row.addWidget(self.shadows)
        light_row.addWidget(self.skylight)
        form.addRow("light", light_row)
        self.method = QComboBox()
        self.method.addItems(list(METHODS))
        form.addRow("method", self.method)
        box = QVBoxLayout(self)
        box.addLayout(form)
        self._inputs: list[QWidget] = [
            self.by_time, self.by_sun, self.day, self.minute, self.lat, self.lon, self.az,
            self.el, self.visibility, self.albedo, self.monochrome, self.shadows,
            self.skylight, self.method,
        ]  # fmt: skip
        self.by_time.toggled.connect(self._mode_changed)
        self.day.valueChanged.connect(self._time_changed)
        self.minute.valueChanged.connect(self._time_changed)
        self.lat.valueChanged.connect(self._time_changed)
        self.lon.valueChanged.connect(self._time_changed)
        self.az.valueChanged.connect(self._sun_changed)
        self.el.valueChanged.connect(self._sun_changed)
        self.visibility.valueChanged.connect(
            lambda v: self._send(visibility_km=visibility_from_slider(v))
        )
        self.albedo.currentTextChanged.connect(lambda t: self._send(albedo=t))
        self.monochrome.toggled.connect(lambda b: self._send(monochrome=bool(b)))
        self.shadows.toggled.connect(lambda b: self._send(shadows=bool(b)))
        self.skylight.toggled.connect(lambda b: self._send(skylight=bool(b)))
        self.method.currentTextChanged.connect(lambda t: self._send(method=t))

    # ------------------------------------------------------------------ model -> widgets
    def show_aspect(self, aspect: Aspect) -> None:
        """Mirror ``aspect`` in the widgets without sending anything back."""
        self._aspect = aspect
        for w in self._inputs:
            w.blockSignals(True)
        try:
            dated = aspect.time is not None
            self.by_time.setChecked(dated)
            self.by_sun.setChecked(not dated)
            if aspect.time is not None and aspect.lat is not None and aspect.lon is not None:
                t = aspect.time.astimezone(UTC)
                self.day.setValue(t.timetuple().tm_yday)
                self.minute.setValue(t.hour * 60 + t.minute)
                self.lat.setValue(aspect.lat)
                self.lon.setValue(aspect.lon)
            else:
                self.lat.setValue(self._place[0])
                self.lon.setValue(self._place[1])
            az, el = aspect.sun()
            self.az.setValue(az)
            self.el.setValue(el)
            self.visibility.setValue(slider_from_visibility(aspect.visibility_km))
            self.albedo.setCurrentText(aspect.albedo)
            self.monochrome.setChecked(aspect.monochrome)
            self.shadows.setChecked(aspect.shadows)
            self.skylight.setChecked(aspect.skylight)
            self.method.setCurrentText(aspect.method)
            for w in (self.day, self.minute):
                w.setEnabled(dated)
        finally:
            for w in self._inputs:
                w.blockSignals(False)
        self._labels()

    def _labels(self) -> None:
        when = self.when()
        self.day_label.setText(f"day {self.day.value()} ({when:%d %b})")
        self.time_label.setText(f"time {when:%H:%M} UTC")
        km = visibility_from_slider(self.visibility.value())
        self.vis_label.setText("visibility " + ("no haze" if math.isinf(km) else f"{km:.1f} km"))

    def when(self) -> datetime:
        """The date and time the sliders give (UTC)."""
        start = datetime(YEAR, 1, 1, tzinfo=UTC)
        return start + timedelta(days=self.day.value() - 1, minutes=self.minute.value())

    def place(self) -> tuple[float, float]:
        return self.lat.value(), self.lon.value()

    def set_place(self, place: tuple[float, float]) -> None:
        """Where a direct sun's lat/lon boxes point (a new scene's centre); a dated aspect
        keeps its own place."""
        self._place = place
        if not self.by_time.isChecked():
            for w in (self.lat, self.lon):
                w.blockSignals(True)
            try:
                self.lat.setValue(place[0])
                self.lon.setValue(place[1])
            finally:
                for w in (self.lat, self.lon):
                    w.blockSignals(False)

    # ------------------------------------------------------------------ widgets -> model
    def _send(self, **fields: Any) -> None:
        self._labels()
        self._change(**fields)

    def _mode_changed(self, dated: bool) -> None:
        if dated:
            self._time_changed()
        else:
            self._sun_changed()
        for w in (self.day, self.minute):
            w.setEnabled(dated)

    def _time_changed(self, *_: object) -> None:
        if not self.by_time.isChecked():
            self._labels()
            return
        lat, lon = self.place()
        self._send(time=self.when(), lat=lat, lon=lon)

    def _sun_changed(self, *_: object) -> None:
        self.by_sun.blockSignals(True)
        self.by_sun.setChecked(True)
        self.by_sun.blockSignals(False)
        self._send(sun_azimuth=self.az.value(), sun_elevation=self.el.value())
