"""The monitor shows the video segment's frame as it is: north up, square pixels, no copy."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from PySide6.QtCore import QPoint
from pytestqt.qtbot import QtBot

from station.apps.bench.console import _SegmentWriter
from station.console.aspect_panel import slider_from_visibility, visibility_from_slider
from station.console.monitor import Monitor
from station.transport.video import VideoReader


def _frame(n: int, seed: int) -> np.ndarray:
    rgbx = np.random.default_rng(seed).integers(0, 256, (n, n, 4), dtype=np.uint8)
    rgbx[..., 3] = 0
    return rgbx


@pytest.fixture
def segment() -> Iterator[_SegmentWriter]:
    writer = _SegmentWriter(64)
    yield writer
    writer.close()


def test_monitor_lays_the_image_over_the_frame_and_paints_it_north_up(
    qtbot: QtBot, segment: _SegmentWriter
) -> None:
    with VideoReader(segment.name) as video:
        monitor = Monitor(video, threaded=False)
        qtbot.addWidget(monitor)
        monitor.setMinimumSize(64, 64)
        monitor.resize(64, 64)
        monitor.show()
        qtbot.waitExposed(monitor)
        assert not monitor.poll()  # nothing published yet
        picture = _frame(64, 1)
        segment.publish(7, picture)
        assert monitor.poll()
        assert monitor.frame_number == 7
        assert monitor.image is not None and monitor.frame is not None
        # The QImage lies over the reader's copy: same pixels, no conversion.
        assert np.array_equal(monitor.frame[..., :3], picture[..., :3])
        c = monitor.image.pixelColor(5, 0)
        assert (c.red(), c.green(), c.blue()) == tuple(picture[0, 5, :3])
        qtbot.waitUntil(lambda: monitor.painted_frame == 7, timeout=5000)
        shot = monitor.grab().toImage()
        rect = monitor.image_rect()
        assert (rect.width(), rect.height()) == (64.0, 64.0)  # square pixels, 1:1 here
        for y, x in ((0, 0), (0, 63), (40, 3), (63, 63)):  # row 0 at the top
            c = shot.pixelColor(QPoint(x, y))
            got = (c.red(), c.green(), c.blue())
            assert got == tuple(int(v) for v in picture[y, x, :3])
        assert not monitor.poll()  # no new frame: nothing to do


def test_monitor_thread_delivers_the_newest_frame(qtbot: QtBot, segment: _SegmentWriter) -> None:
    with VideoReader(segment.name) as video:
        monitor = Monitor(video)
        qtbot.addWidget(monitor)
        monitor.show()
        try:
            segment.publish(1, _frame(64, 2))
            qtbot.waitUntil(lambda: monitor.painted_frame == 1, timeout=5000)
            segment.publish(2, _frame(64, 3))
            qtbot.waitUntil(lambda: monitor.painted_frame == 2, timeout=5000)
        finally:
            monitor.stop()


def test_drag_is_the_trackball_and_shift_drag_pans(qtbot: QtBot) -> None:
    moves: list[tuple[int, int, bool, bool, bool]] = []
    monitor = Monitor(None, lambda *m: moves.append(m))
    qtbot.addWidget(monitor)
    monitor.show()
    from PySide6.QtCore import QPointF, Qt
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication

    def send(kind: QMouseEvent.Type, x: int, y: int, mods: Qt.KeyboardModifier) -> None:
        event = QMouseEvent(kind, QPointF(x, y), QPointF(x, y), Qt.MouseButton.LeftButton,
                            Qt.MouseButton.LeftButton, mods)  # fmt: skip
        QApplication.sendEvent(monitor, event)

    none = Qt.KeyboardModifier.NoModifier
    send(QMouseEvent.Type.MouseButtonPress, 100, 100, none)
    send(QMouseEvent.Type.MouseMove, 110, 95, none)
    send(QMouseEvent.Type.MouseButtonRelease, 110, 95, none)
    assert moves == [(10, 5, False, False, False)]  # dy positive up
    shift = Qt.KeyboardModifier.ShiftModifier
    send(QMouseEvent.Type.MouseButtonPress, 100, 100, shift)
    send(QMouseEvent.Type.MouseMove, 120, 130, shift)
    assert len(moves) == 1
    assert (monitor.pan.x(), monitor.pan.y()) == (20.0, 30.0)


def test_visibility_slider_is_logarithmic_with_no_haze_on_top() -> None:
    assert visibility_from_slider(100) == float("inf")
    assert slider_from_visibility(float("inf")) == 100
    assert visibility_from_slider(0) == pytest.approx(0.3)
    for notch in (0, 10, 50, 99):
        assert slider_from_visibility(visibility_from_slider(notch)) == notch
