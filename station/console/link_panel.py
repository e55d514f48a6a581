"""The link panel: where the device is, its counters, the round trip, what updates cost.

Everything here comes from the model's ``LinkState`` and ``UpdateApplied`` events and its
protocol log snapshots (the panel never touches the link).  Rates are differences of
successive snapshots.  The update log shows the updates (change, bytes, LUT slices, banks,
passes, time), the protocol log the last frames each way (time, direction, opcode, seq,
payload size, error code); one filter box keeps the lines of both that contain its text.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Sequence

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

from station.transport.stats import LogEntry

__all__ = ["LinkPanel", "protocol_line", "skipped_text"]

LOG_LINES = 500
PROTOCOL_LINES = 512  #: as many as the link keeps


def protocol_line(entry: LogEntry) -> str:
    """One protocol log line: ``12:00:01.234 > LOAD_BANK seq 17 4101 B`` (``<`` received)."""
    stamp = time.strftime("%H:%M:%S", time.localtime(entry.time))
    ms = int((entry.time % 1.0) * 1000)
    arrow = ">" if entry.direction == "sent" else "<"
    seq = "-" if entry.seq is None else str(entry.seq)
    code = "" if entry.code is None else f" {entry.code}"
    return f"{stamp}.{ms:03d} {arrow} {entry.opcode} seq {seq} {entry.size} B{code}"


def _field(event: object, name: str, default: object = None) -> object:
    return getattr(event, name, default)


def _int(event: object, name: str) -> int:
    value = _field(event, name, 0)
    return int(value) if isinstance(value, (int, float)) else 0


def _count(value: object) -> int:
    return len(value) if isinstance(value, (tuple, list, dict)) else 0


def skipped_text(report: object) -> str:
    """What the planner and the incremental update left out of an ``UpdateReport``, and why.

    Passes planned but not run had unchanged inputs (their banks' signatures matched), scene
    banks not loaded were already on the device, cascade edges are evaluated by PREVIOUS
    without a pass of their own; the plan's notes say why it is not atomic, what went over
    budget and which codes were merged.
    """
    if _field(report, "change") == "none":
        return "skipped: everything (the aspect is unchanged, nothing sent)"
    wire, plan = _field(report, "wire"), _field(report, "plan")
    parts: list[str] = []
    planned, ran = _count(_field(plan, "passes", ())), _int(wire, "passes")
    if planned > ran:
        parts.append(f"{planned - ran} of {planned} passes (inputs unchanged)")
    scene_banks, loaded = _count(_field(plan, "scene_banks", {})), _int(wire, "banks")
    if scene_banks > loaded:
        parts.append(f"{scene_banks - loaded} of {scene_banks} scene banks (already loaded)")
    cascade = _field(plan, "cascade", ()) or ()
    if isinstance(cascade, tuple) and cascade:
        parts.append(f"no pass for {', '.join(map(str, cascade))} (evaluated by PREVIOUS)")
    notes_of = _field(plan, "notes")
    notes = notes_of() if callable(notes_of) else []
    text = "skipped: " + ("; ".join(parts) if parts else "nothing")
    if isinstance(notes, list) and notes:
        text += ". " + "; ".join(str(n) for n in notes)
    return text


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
        self.skipped = QLabel("-")
        self.skipped.setWordWrap(True)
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
        self.protocol = QPlainTextEdit()
        self.protocol.setReadOnly(True)
        self.protocol.setMaximumBlockCount(PROTOCOL_LINES)
        self.protocol_lines: deque[str] = deque(maxlen=PROTOCOL_LINES)
        self._last_entry: LogEntry | None = None
        self.reconnect = QPushButton("reconnect")
        box = QVBoxLayout(self)
        box.addLayout(form)
        box.addWidget(QLabel("last update"))
        box.addWidget(self.wire)
        box.addWidget(self.skipped)
        box.addWidget(self.rtt)
        box.addWidget(self.filter)
        box.addWidget(self.log, 1)
        box.addWidget(QLabel("protocol log"))
        box.addWidget(self.protocol, 1)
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
        skipped = skipped_text(report)
        self.skipped.setText(skipped)
        self.skipped.setToolTip(skipped)
        ms = _field(report, "update_ms", 0.0)
        ms_f = float(ms) if isinstance(ms, (int, float)) else 0.0
        self.append(
            f"{time.strftime('%H:%M:%S')} frame {_field(event, 'frame')} {text} {ms_f:.1f} ms"
        )

    def append(self, line: str) -> None:
        self.lines.append(line)
        if self.filter.text() in line:
            self.log.appendPlainText(line)

    def show_protocol(self, entries: Sequence[LogEntry]) -> None:
        """Add the frames of a protocol log snapshot not shown yet (oldest first)."""
        start = 0
        if self._last_entry is not None:
            for i in range(len(entries) - 1, -1, -1):
                if entries[i] == self._last_entry:
                    start = i + 1
                    break
        if start >= len(entries):
            return
        self._last_entry = entries[-1]
        text = self.filter.text()
        fresh = [protocol_line(e) for e in entries[start:]]
        self.protocol_lines.extend(fresh)
        shown = [line for line in fresh if text in line]
        if shown:
            self.protocol.appendPlainText("\n".join(shown))

    def _refilter(self, text: str) -> None:
        self.log.setPlainText("\n".join(line for line in self.lines if text in line))
        self.protocol.setPlainText("\n".join(line for line in self.protocol_lines if text in line))
