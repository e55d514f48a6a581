"""Instruments for measuring the console: a GUI heartbeat and an event-loop wait.

``Heartbeat`` is a 1 ms precise timer on the GUI thread; the longest gap between two of
its beats is the longest time the GUI could not react.  ``spin`` runs the event loop as
``exec`` would until a condition holds, so a benchmark or a screenshot can wait for the
console without blocking it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from PySide6.QtCore import QCoreApplication, QEventLoop, Qt, QTimer

__all__ = ["Heartbeat", "spin"]


class Heartbeat:
    """A 1 ms GUI timer; ``max_gap_ms`` is its longest gap since ``reset``."""

    def __init__(self) -> None:
        self.timer = QTimer()
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(1)
        self.timer.timeout.connect(self._beat)
        self.last = time.perf_counter()
        self.max_gap = 0.0
        self.beats = 0
        self.timer.start()

    def _beat(self) -> None:
        now = time.perf_counter()
        self.max_gap = max(self.max_gap, now - self.last)
        self.last = now
        self.beats += 1

    def reset(self) -> None:
        self.last = time.perf_counter()
        self.max_gap = 0.0
        self.beats = 0

    @property
    def max_gap_ms(self) -> float:
        return self.max_gap * 1e3

    def stop(self) -> None:
        self.timer.stop()


def spin(predicate: Callable[[], bool], timeout: float) -> bool:
    """Run the event loop until ``predicate()`` or ``timeout`` seconds; its last value."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.WaitForMoreEvents, 1)
    return True
