"""The link panel: where the device is, its counters, the round trip, what updates cost.

Everything here comes from the model's ``LinkState`` and ``UpdateApplied`` events (the
panel never touches the link).  Rates are differences of successive snapshots.  The log
shows the updates (change, bytes, LUT slices, banks, passes, time); a filter box keeps the
lines that contain its text.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import (
    QFormLayout,
    QGroupBox,
    QLabel,
    QLineEdit,
    QPlainTextEdit,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

__all__ = ["LinkPanel"]

LOG_LINES = 500


def _field(event: object, name: str, default: object = None) -> object:
    return getattr(event, name, default)


def _int(event: object, name: str) -> int:
    value = _field(event, name, 0)
    return int(value) if isinstance(value, (int, float)) else 0


class LinkPanel(QGroupBox):
    """Counters, rtt strip chart, last update's wire cost and a filtered log."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Link", parent)
        form = QFormLayout()
        self.port = QLabel("-")
        self.profile = QLabel("-")
        self.session = QLabel("-")
        self.rates = QLabel("-")
        self.counts = QLabel("-")
        self.wire = QLabel("-")
        self.queue = QLabel("-")
        self.wire.setWordWrap(True)
        for name, w in (
            ("port", self.port),
            ("profile", self.profile),
            ("session", self.session),
            ("bytes/s out / in", self.rates),
            ("frames / retries / errors", self.counts),
            ("aspects", self.queue),
        ):
            form.addRow(name, w)
        self.rtt = pg.PlotWidget(background="#101010")
        self.rtt.setMaximumHeight(110)
        self.rtt.getPlotItem().setLabel("left", "rtt ms")
        self.rtt.getPlotItem().hideButtons()
        self.rtt_curve = self.rtt.getPlotItem().plot([], [], pen=pg.mkPen("#60c0ff"))
        self.rtt_samples: deque[float] = deque(maxlen=240)
        self.filter = QLineEdit()
        self.filter.setPlaceholderText("filter the log")
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(LOG_LINES)
        self.lines: deque[str] = deque(maxlen=LOG_LINES)
        self.reconnect = QPushButton("reconnect")
        box = QVBoxLayout(self)
        box.addLayout(form)
        box.addWidget(QLabel("last update"))
        box.addWidget(self.wire)
        box.addWidget(self.rtt)
        box.addWidget(self.filter)
        box.addWidget(self.log, 1)
        box.addWidget(self.reconnect)
        self.filter.textChanged.connect(self._refilter)
        self._last: tuple[float, int, int] | None = None

    def show_state(self, state: object) -> None:
        """Mirror a ``LinkState`` snapshot."""
        self.port.setText(str(_field(state, "port", "-")))
        profile = _field(state, "profile")
        if profile is not None:
            self.profile.setText(str(profile))
        self.session.setText(str(_field(state, "session", "-")))
        sent, got = _int(state, "bytes_sent"), _int(state, "bytes_received")
        now = time.monotonic()
        if self._last is not None and now > self._last[0]:
            dt = now - self._last[0]
            out_rate = (sent - self._last[1]) / dt
            in_rate = (got - self._last[2]) / dt
            self.rates.setText(f"{out_rate:,.0f} / {in_rate:,.0f}")
        self._last = (now, sent, got)
        frames = _int(state, "frames_sent") + _int(state, "frames_received")
        self.counts.setText(f"{frames} / {_int(state, 'retries')} / {_int(state, 'errors')}")
        rtt = _field(state, "rtt_ms")
        if isinstance(rtt, (int, float)):
            self.rtt_samples.append(float(rtt))
        elif isinstance(rtt, tuple):  # the model's last round trips
            self.rtt_samples.clear()
            self.rtt_samples.extend(float(r) for r in rtt)
        if self.rtt_samples:
            y = np.fromiter(self.rtt_samples, dtype=np.float64)
            self.rtt_curve.setData(np.arange(len(y)), y)
        depth = _field(state, "max_queue_depth")
        if isinstance(depth, int):
            self.queue.setText(
                f"{_int(state, 'requests')} requested, {_int(state, 'updates')} sent, "
                f"max depth {depth}"
            )

    def show_update(self, event: object) -> None:
        """Mirror an ``UpdateApplied``: wire cost, plan, and one log line."""
        report = _field(event, "report")
        wire = _field(report, "wire")
        plan = _field(report, "plan")
        passes = _field(plan, "passes", ()) or ()
        text = (
            f"{_field(report, 'change', '?')}: {_int(wire, 'bytes'):,} B, "
            f"{_int(wire, 'luts')} LUT slices, {_int(wire, 'banks')} banks, "
            f"{_int(wire, 'passes')} passes run"
            f" ({_field(plan, 'method', '?')}, {len(passes) if isinstance(passes, tuple) else 0}"
            " planned)"
        )
        self.wire.setText(text)
        ms = _field(report, "update_ms", 0.0)
        ms_f = float(ms) if isinstance(ms, (int, float)) else 0.0
        self.append(
            f"{time.strftime('%H:%M:%S')} frame {_field(event, 'frame')} {text} {ms_f:.1f} ms"
        )

    def append(self, line: str) -> None:
        self.lines.append(line)
        if self.filter.text() in line:
            self.log.appendPlainText(line)

    def _refilter(self, text: str) -> None:
        self.log.setPlainText("\n".join(line for line in self.lines if text in line))
