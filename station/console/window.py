"""The console's main window: the monitor beside the aspect, link and error panels.

The window owns no state of its own: it binds the widgets to the model through the
``ModelBridge`` (model -> widgets, on the GUI thread) and forwards every operator action
to the model, whose calls return at once (the link work runs on the model's threads).
"""

from __future__ import annotations

import time
from typing import Any

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QAction, QCloseEvent, QKeyEvent
from PySide6.QtWidgets import (
    QFileDialog,
    QLabel,
    QMainWindow,
    QProgressBar,
    QSplitter,
    QToolBar,
    QVBoxLayout,
    QWidget,
)

from protocol.trackball import MouseEvent
from station.aspect import Aspect
from station.console.aspect_panel import AspectPanel
from station.console.bridge import ModelBridge
from station.console.error_view import ErrorView
from station.console.link_panel import LinkPanel
from station.console.monitor import Monitor, VideoFeed
from station.console.sun_chart import SunChart
from station.operator.events import LinkState, UpdateApplied
from station.operator.model import OperatorModel
from station.transport.video import VideoReader

__all__ = ["ConsoleWindow", "mouse_event"]

LINK_POLL_MS = 500  #: the link panel's refresh (counters and rates) between updates
MIRROR_MS = 100  #: panels and charts follow the model at most 10 times a second

_KEYS = {
    Qt.Key.Key_Left: "left",
    Qt.Key.Key_Right: "right",
    Qt.Key.Key_Up: "up",
    Qt.Key.Key_Down: "down",
}


def mouse_event(dx: int, dy: int, left: bool, middle: bool, right: bool) -> MouseEvent:
    """A drag on the monitor as the trackball event it stands for (dy positive up)."""
    return MouseEvent(dx=dx, dy=dy, left=left, middle=middle, right=right)


class ConsoleWindow(QMainWindow):
    """Monitor; aspect panel, sun chart and error view; link panel; scene and record actions."""

    def __init__(
        self,
        model: OperatorModel,
        video: VideoFeed | None,
        place: tuple[float, float] | None = None,
        title: str = "station console",
    ) -> None:
        super().__init__()
        self.model = model
        self.setWindowTitle(title)
        self.bridge = ModelBridge(model, self)
        # The monitor's own shared-memory reader: a reader remembers the last sequence it
        # returned, and the model's controller waits on the connection's reader from its
        # thread.  Any other feed (a remote device's video stream) is the monitor's alone,
        # used as given and closed by the caller after ``release``.
        self._video = VideoReader(video.name) if isinstance(video, VideoReader) else None
        self.monitor = Monitor(video if self._video is None else self._video, self._drag)
        # The place of a direct sun: the caller's, else the model's (the scene's centre).
        self.aspect_panel = AspectPanel(self._change, place or model.state.place)
        self.sun_chart = SunChart(self._point_sun)
        self.link_panel = LinkPanel()
        self.error_view = ErrorView()
        self.last_update: UpdateApplied | None = None

        side = QWidget()
        col = QVBoxLayout(side)
        col.setContentsMargins(0, 0, 0, 0)
        col.addWidget(self.aspect_panel)
        col.addWidget(self.sun_chart, 1)
        col.addWidget(self.error_view, 1)
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(self.monitor)
        split.addWidget(side)
        split.addWidget(self.link_panel)
        split.setStretchFactor(0, 5)
        split.setStretchFactor(1, 2)
        split.setStretchFactor(2, 2)
        self.split = split
        self.setCentralWidget(split)
        profile = model.connection.link.profile
        if profile is not None:
            self.link_panel.profile.setText(profile.name)
        self.link_timer = QTimer(self)
        self.link_timer.setInterval(LINK_POLL_MS)
        self.link_timer.timeout.connect(self._poll_link)
        self.link_timer.start()

        bar = QToolBar("session")
        bar.setMovable(False)
        self.addToolBar(bar)
        self.open_action = QAction("Open scene...", self)
        self.record_action = QAction("Record", self)
        self.record_action.setCheckable(True)
        self.replay_action = QAction("Replay...", self)
        self.view_action = QAction("Reset view", self)
        for a in (self.open_action, self.record_action, self.replay_action, self.view_action):
            bar.addAction(a)
        self.open_action.triggered.connect(self._open_scene)
        self.record_action.toggled.connect(self._record)
        self.replay_action.triggered.connect(self._replay)
        self.view_action.triggered.connect(self.monitor.reset_view)
        self.link_panel.reconnect.clicked.connect(self._reconnect)

        self.progress = QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setMaximumWidth(180)
        self.progress.hide()
        self.status_text = QLabel("ready")
        self.statusBar().addWidget(self.status_text, 1)
        self.statusBar().addPermanentWidget(self.progress)

        b = self.bridge
        # The model may publish hundreds of aspects a second (a fast trackball): the panels
        # show the newest at most ``MIRROR_MS`` apart, so charts never flood the GUI thread.
        self._due_aspect: Aspect | None = None
        self._due_update: UpdateApplied | None = None
        self._due_state: LinkState | None = None
        self.mirror_timer = QTimer(self)
        self.mirror_timer.setSingleShot(True)
        self.mirror_timer.setInterval(MIRROR_MS)
        self.mirror_timer.timeout.connect(self._mirror)
        b.aspectRequested.connect(self._aspect_requested)
        b.updateApplied.connect(self._applied)
        b.updateFailed.connect(self.say)
        b.errorComputed.connect(self.error_view.show_error)
        b.linkState.connect(self._link_state)
        b.sceneProgress.connect(self._progress)
        b.sceneLoaded.connect(self._scene_loaded)
        b.sceneFailed.connect(self._scene_failed)
        b.replayFinished.connect(lambda path, n: self.say(f"replayed {path}: {n} commands"))
        self.show_aspect(model.aspect)

    def fit_panels(self) -> None:
        """Give the monitor the room of a square picture, the panels the rest."""
        w, h = self.width(), self.height()
        monitor = max(320, min(w - 600, h - 60))
        rest = w - monitor
        self.split.setSizes([monitor, rest * 11 // 20, rest - rest * 11 // 20])

    # ------------------------------------------------------------------ model -> widgets
    def show_aspect(self, aspect: Aspect) -> None:
        self.aspect_panel.show_aspect(aspect)
        az, el = aspect.sun()
        day = aspect.time if aspect.time is not None else self.aspect_panel.when()
        self.sun_chart.show_sun(az, el, day, self.aspect_panel.place())

    def _poll_link(self) -> None:
        self.link_panel.show_state(self.model.link_state())
        self.link_panel.show_protocol(self.model.protocol_log())

    def _aspect_requested(self, aspect: Aspect) -> None:
        self._due_aspect = aspect
        self._mirror_soon()

    def _applied(self, event: UpdateApplied) -> None:
        self.last_update = event
        self._due_update = event
        self._mirror_soon()

    def _link_state(self, state: LinkState) -> None:
        self._due_state = state
        self._mirror_soon()

    def _mirror_soon(self) -> None:
        if not self.mirror_timer.isActive():
            self.mirror_timer.start()

    def _mirror(self) -> None:
        """Show the newest aspect, update and link state that arrived since the last time."""
        aspect, self._due_aspect = self._due_aspect, None
        update, self._due_update = self._due_update, None
        state, self._due_state = self._due_state, None
        if aspect is not None:
            self.show_aspect(aspect)
        if update is not None:
            self.link_panel.show_update(update)
            self.link_panel.show_protocol(self.model.protocol_log())
        if state is not None:
            self.link_panel.show_state(state)

    def say(self, message: str) -> None:
        """One line in the status bar (failures and notes)."""
        self.status_text.setText(message.splitlines()[0] if message else "")

    def _progress(self, stage: str, fraction: float) -> None:
        self.progress.show()
        self.progress.setValue(round(fraction * 100))
        self.say(f"scene: {stage}")

    def _scene_loaded(self, name: str) -> None:
        self.progress.hide()
        self.aspect_panel.set_place(self.model.state.place)
        self.say(f"scene {name} loaded")

    def _scene_failed(self, message: str) -> None:
        self.progress.hide()
        self.say(f"scene not loaded (previous scene kept): {message}")

    # ------------------------------------------------------------------ operator -> model
    def _change(self, **fields: Any) -> None:
        self.monitor.note_input()
        try:
            self.model.change(**fields)
        except ValueError as exc:  # the model's OperatorError: a field out of range
            self.say(str(exc))

    def _drag(self, dx: int, dy: int, left: bool, middle: bool, right: bool) -> None:
        self.model.on_mouse(mouse_event(dx, dy, left, middle, right))

    def trackball(self, event: MouseEvent) -> None:
        """A trackball event from the reader thread: time it and hand it to the model."""
        self.monitor.note_input(time.perf_counter())
        self.model.on_mouse(event)

    def _point_sun(self, az: float, el: float) -> None:
        self._change(sun_azimuth=az, sun_elevation=el)

    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802
        name = _KEYS.get(Qt.Key(event.key()))
        if name is None and event.text():
            name = event.text().lower()
        if name:
            try:
                self.model.on_key(name)
            except ValueError:  # not a key of the mapping
                super().keyPressEvent(event)
                return
            self.monitor.note_input()
        else:
            super().keyPressEvent(event)

    def _open_scene(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Open a DEM or scene bundle", "",
            "Scenes (*.npz *.tif *.tiff *.asc *.npy);;All files (*)",
        )  # fmt: skip
        if path:
            self.model.open_scene(path)

    def _record(self, on: bool) -> None:
        if on:
            path, _ = QFileDialog.getSaveFileName(
                self, "Record a session script", "session.script", "Session (*.script)"
            )
            if not path:
                self.record_action.setChecked(False)
                return
            self.model.start_recording(path)
            self.say(f"recording to {path}")
        else:
            self.model.stop_recording()
            self.say("recording stopped")

    def _replay(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Replay a session script", "", "*.script")
        if path:
            self.model.replay(path)

    def _reconnect(self) -> None:
        self.model.reconnect()
        self.say("reconnecting")

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        self.release()
        super().closeEvent(event)

    def release(self) -> None:
        """Stop polling and unmap the monitor's own video reader (idempotent)."""
        self.monitor.stop()
        self.link_timer.stop()
        self.mirror_timer.stop()
        self.bridge.detach()
        self.monitor.video = None
        video, self._video = self._video, None
        if video is not None:
            video.close()
