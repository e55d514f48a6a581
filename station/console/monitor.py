"""The monitor: the device's video output, as the device shows it, never re-rendered here.

The picture comes from a ``VideoFeed``: the shared memory of a local device
(``VideoReader``) or the video stream of a remote one (``VideoStreamReader``).  A reader
thread polls the feed's sequence counter every millisecond; when it moved, the feed gives
one whole frame (its own RGBX copy: a 4096^2 frame is 64 MB, so the copy stays off the GUI
thread), and the GUI thread lays a ``QImage`` in RGBX8888 over that copy without converting
or copying again.  Only
the newest frame is kept: a slow paint drops frames, never queues them.  (``poll`` does
the same read on the calling thread, for benchmarks and tests.)
``paintEvent`` draws it north up (row 0 at the top) with square pixels, fitted to the
widget, then zoomed (wheel) and panned (middle drag or shift/ctrl + drag).  A plain drag is
the trackball: it becomes a ``MouseEvent`` (dy positive up) for the operator model; a drag
with the right button is the trackball moved with its left button held.  The overlay gives
the frame number, the paint rate and the input-to-photon latency (from the last operator
input to the first new picture painted after it).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from PySide6.QtCore import QPoint, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import (
    QColor,
    QFont,
    QImage,
    QMouseEvent,
    QPainter,
    QPaintEvent,
    QWheelEvent,
)
from PySide6.QtWidgets import QSizePolicy, QWidget

from station.errors import LinkError

__all__ = ["Monitor", "MouseSink", "FrameSource", "VideoFeed", "POLL_S"]

POLL_S = 0.001  #: video poll period (the device publishes only when the picture changed)
MouseSink = Callable[[int, int, bool, bool, bool], None]


class VideoFeed(Protocol):
    """What the monitor reads a device's video output through (``VideoReader``,
    ``VideoStreamReader``); a feed that fails raises a ``LinkError``."""

    def sequence(self) -> int:
        """A counter that changes whenever a new frame arrived: the cheap "anything new?"."""
        ...

    def read_rgbx(self) -> tuple[int, NDArray[np.uint8]] | None:
        """``(frame_number, rgbx)``, a consistent (H, W, 4) uint8 RGBX frame that is the
        caller's to keep, if one arrived since the last call; else ``None``."""
        ...

    def close(self) -> None: ...


class FrameSource:
    """A thread that takes each new frame out of ``video`` and keeps the newest.

    ``notify()`` is called (from the thread) when a frame is waiting; ``take()`` hands it
    over once.  ``error`` is the message of the ``LinkError`` that ended the thread.
    """

    def __init__(self, video: VideoFeed, notify: Callable[[], None]) -> None:
        self.video = video
        self._notify = notify
        self._lock = threading.Lock()
        self._latest: tuple[int, NDArray[np.uint8]] | None = None
        self._stop = threading.Event()
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="monitor-video", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seen: int | None = None
        while not self._stop.wait(POLL_S):
            try:
                sequence = self.video.sequence()
                if sequence == seen:
                    continue
                got = self.video.read_rgbx()
            except LinkError as exc:
                self.error = str(exc)
                self._notify()
                return
            seen = sequence  # a frame of a later sequence can come with this one: read again
            if got is None:
                continue
            with self._lock:
                fresh = self._latest is None
                self._latest = got
            if fresh:
                self._notify()

    def take(self) -> tuple[int, NDArray[np.uint8]] | None:
        with self._lock:
            got, self._latest = self._latest, None
        return got

    def stop(self) -> None:
        """Stop and join the thread (idempotent)."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)


class Monitor(QWidget):
    """Shows the newest frame of ``video``; ``mouse`` receives trackball-like drags."""

    framePainted = Signal(int)  #: frame number, after a new frame was painted
    latencyMeasured = Signal(float)  #: ms from an operator input to its picture
    _frameWaiting = Signal()  # from the FrameSource thread, delivered queued

    def __init__(
        self,
        video: VideoFeed | None,
        mouse: MouseSink | None = None,
        parent: QWidget | None = None,
        *,
        threaded: bool = True,
    ) -> None:
        super().__init__(parent)
        self.video = video
        self.mouse = mouse
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setMouseTracking(False)
        self.frame_number: int | None = None
        self.frame: NDArray[np.uint8] | None = None  #: (H, W, 4) RGBX the image lies over
        self.image: QImage | None = None
        self.zoom = 1.0
        self.pan = QPointF(0.0, 0.0)
        self.painted_frame: int | None = None  #: the frame the last paint showed
        self.paint_times: deque[float] = deque(maxlen=120)
        self.latency_ms: float | None = None
        self.latencies: deque[float] = deque(maxlen=1000)
        self._input_at: float | None = None
        self._new = False
        self._drag: QPoint | None = None
        self._drag_mode = ""
        self.error: str | None = None
        self._frameWaiting.connect(self._take, Qt.ConnectionType.QueuedConnection)
        self.source: FrameSource | None = None
        if video is not None and threaded:
            self.source = FrameSource(video, self._frameWaiting.emit)

    def stop(self) -> None:
        """Stop reading the video output (the reader thread); the last frame stays shown."""
        source, self.source = self.source, None
        if source is not None:
            source.stop()

    def _take(self) -> None:
        source = self.source
        if source is None:
            return
        if source.error is not None:
            self.error = source.error
            self.update()
        got = source.take()
        if got is not None:
            self.show_frame(*got)

    # ------------------------------------------------------------------ frames
    def poll(self) -> bool:
        """Take a new frame from the video output, if one was published; True if so."""
        if self.video is None:
            return False
        try:
            got = self.video.read_rgbx()
        except LinkError as exc:
            self.error = str(exc)
            self.update()
            return False
        if got is None:
            return False
        self.show_frame(*got)
        return True

    def show_frame(self, number: int, rgbx: NDArray[np.uint8]) -> None:
        """Lay a QImage over ``rgbx`` (kept alive with it) and schedule a paint."""
        h, w, _ = rgbx.shape
        self.frame = rgbx
        self.image = QImage(rgbx.data, w, h, rgbx.strides[0], QImage.Format.Format_RGBX8888)
        self.frame_number = number
        self._new = True
        self.update()

    def note_input(self, at: float | None = None) -> None:
        """An operator input was forwarded at ``at`` (perf_counter): time its picture."""
        if self._input_at is None:
            self._input_at = time.perf_counter() if at is None else at

    def paint_rate(self) -> float | None:
        """New frames painted per second over the last ones (None below two)."""
        if len(self.paint_times) < 2:
            return None
        span = self.paint_times[-1] - self.paint_times[0]
        return (len(self.paint_times) - 1) / span if span > 0 else None

    # ------------------------------------------------------------------ geometry
    def image_rect(self) -> QRectF:
        """Where the frame is drawn, in widget coordinates (square pixels)."""
        if self.image is None:
            return QRectF()
        iw, ih = self.image.width(), self.image.height()
        scale = min(self.width() / iw, self.height() / ih) * self.zoom
        w, h = iw * scale, ih * scale
        x = (self.width() - w) / 2 + self.pan.x()
        y = (self.height() - h) / 2 + self.pan.y()
        return QRectF(x, y, w, h)

    def reset_view(self) -> None:
        self.zoom = 1.0
        self.pan = QPointF(0.0, 0.0)
        self.update()

    # ------------------------------------------------------------------ painting
    def paintEvent(self, event: QPaintEvent) -> None:  # noqa: N802 - Qt's name
        p = QPainter(self)
        if self.image is None:
            p.fillRect(self.rect(), QColor(16, 16, 16))
        else:
            # Nearest pixels (what the device shows, also the fastest when shrinking), and
            # only the margins cleared: the picture covers the rest.
            target = self.image_rect()
            dark = QColor(16, 16, 16)
            w, h = float(self.width()), float(self.height())
            top, bottom = max(0.0, target.top()), min(h, target.bottom())
            for margin in (
                QRectF(0, 0, w, top),
                QRectF(0, bottom, w, h - bottom),
                QRectF(0, top, max(0.0, target.left()), bottom - top),
                QRectF(target.right(), top, w - target.right(), bottom - top),
            ):
                if margin.width() > 0 and margin.height() > 0:
                    p.fillRect(margin, dark)
            p.drawImage(target, self.image)
        self._overlay(p)
        p.end()
        if self._new:
            self._new = False
            now = time.perf_counter()
            self.paint_times.append(now)
            self.painted_frame = self.frame_number
            if self._input_at is not None:
                self.latency_ms = (now - self._input_at) * 1e3
                self.latencies.append(self.latency_ms)
                self._input_at = None
                self.latencyMeasured.emit(self.latency_ms)
            self.framePainted.emit(-1 if self.frame_number is None else self.frame_number)

    def _overlay(self, p: QPainter) -> None:
        rate = self.paint_rate()
        parts = [
            "frame " + ("-" if self.frame_number is None else str(self.frame_number)),
            "paint " + ("-" if rate is None else f"{rate:.0f}/s"),
            "latency " + ("-" if self.latency_ms is None else f"{self.latency_ms:.1f} ms"),
        ]
        if self.zoom != 1.0:
            parts.append(f"zoom {self.zoom:.2f}x")
        text = "   ".join(parts)
        if self.error is not None:
            text = f"video: {self.error}"
        elif self.video is None:
            text = "no video output (device at a port): " + text
        font = QFont(p.font())
        font.setPointSizeF(9.0)
        p.setFont(font)
        box = p.fontMetrics().boundingRect(text).adjusted(-6, -3, 6, 3)
        box.moveTopLeft(QPoint(6, 6))
        p.fillRect(box, QColor(0, 0, 0, 160))
        p.setPen(QColor(230, 230, 120))
        p.drawText(box, Qt.AlignmentFlag.AlignCenter, text)

    # ------------------------------------------------------------------ input
    def wheelEvent(self, event: QWheelEvent) -> None:  # noqa: N802
        steps = event.angleDelta().y() / 120.0
        if steps == 0:
            return
        old = self.image_rect()
        factor = 1.25**steps
        self.zoom = min(32.0, max(0.25, self.zoom * factor))
        if not old.isEmpty():  # zoom about the cursor
            pos = event.position()
            fx = (pos.x() - old.x()) / old.width()
            fy = (pos.y() - old.y()) / old.height()
            new = self.image_rect()
            self.pan += QPointF(
                pos.x() - (new.x() + fx * new.width()), pos.y() - (new.y() + fy * new.height())
            )
        self.update()

    def mousePressEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        self._drag = event.position().toPoint()
        mods = event.modifiers()
        panning = mods & (Qt.KeyboardModifier.ShiftModifier | Qt.KeyboardModifier.ControlModifier)
        if event.button() == Qt.MouseButton.MiddleButton or panning:
            self._drag_mode = "pan"
        elif event.button() == Qt.MouseButton.RightButton:
            self._drag_mode = "held"
        else:
            self._drag_mode = "ball"

    def mouseMoveEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        if self._drag is None:
            return
        pos = event.position().toPoint()
        delta = pos - self._drag
        self._drag = pos
        if self._drag_mode == "pan":
            self.pan += QPointF(delta)
            self.update()
        elif self.mouse is not None and (delta.x() or delta.y()):
            self.note_input()
            self.mouse(delta.x(), -delta.y(), self._drag_mode == "held", False, False)

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        self._drag = None
        self._drag_mode = ""

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        self.reset_view()
