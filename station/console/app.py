"""Run the console: device, scene, model, window, trackball; or one screenshot of it.

``run_console`` is what ``station console`` calls once it knows a display (or the
offscreen platform) is there.  With ``screenshot`` it waits until the model applied the
aspect, the monitor painted that frame (and ``frames`` new pictures in all), and the error
view has its figures, then grabs the whole window into the PNG and returns 0.  With
``video`` (``tcp://HOST:PORT``) the monitor shows that video stream of the device
(``devicesim serve --video-stream``) instead of the connection's shared memory, which a
device at a ``socket://`` or ``rfc2217://`` port does not have.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

from PySide6.QtCore import (
    QCoreApplication,
    QEventLoop,
    QMessageLogContext,
    QTimer,
    QtMsgType,
    qInstallMessageHandler,
)
from PySide6.QtWidgets import QApplication

from station.aspect import Aspect
from station.console.monitor import VideoFeed
from station.console.trackball import Trackball, open_trackball
from station.console.window import ConsoleWindow
from station.errors import StationError
from station.operator.model import OperatorModel
from station.operator.place import scene_place
from station.scene.bundle import SceneBundle, load_scene
from station.transport.connect import DeviceConnection, connect
from station.transport.video_stream import VideoStreamReader, stream_address

__all__ = ["ConsoleOptions", "run_console", "application", "wait_until", "build_window"]

SCREENSHOT_TIMEOUT_S = 60.0
WINDOW_SIZE = (1400, 900)


@dataclass(frozen=True)
class ConsoleOptions:
    """What ``station console`` was asked for."""

    #: How the scene is opened again (a recording names it); None: built from a DEM in
    #: memory, handed to :func:`run_console` (a recording saves it beside the script)
    scene: str | None = "sample:jacksboro"
    coding: str = "paper44"
    view: str = "plan"
    albedo: str = "constant"
    profile: str | None = None
    port: str | None = None
    trackball: str | None = None
    screenshot: Path | None = None
    frames: int = 1
    size: tuple[int, int] = WINDOW_SIZE
    place: tuple[float, float] | None = None  #: None: the scene's centre (geographic DEMs)
    video: str | None = None  #: a video stream URL; None: the connection's shared memory

    def __post_init__(self) -> None:
        if self.video is not None:
            stream_address(self.video)  # a VideoStreamError naming the bad URL


def _qt_message(mode: QtMsgType, context: QMessageLogContext, message: str) -> None:
    """Qt's messages to stderr, less the offscreen platform's note on every window."""
    if "propagateSizeHints" in message:
        return
    print(message, file=sys.stderr)


def application() -> QApplication:
    """The one QApplication of this process."""
    app = QApplication.instance()
    if isinstance(app, QApplication):
        return app
    qInstallMessageHandler(_qt_message)
    return QApplication(sys.argv[:1])


def wait_until(predicate: Callable[[], bool], timeout: float) -> bool:
    """Run the Qt event loop until ``predicate()`` or ``timeout`` seconds; its last value."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 5)
        time.sleep(0.001)
    return True


def at_scene(aspect: Aspect, place: tuple[float, float] | None) -> Aspect:
    """A dated aspect moved to ``place`` at the same local solar time (the default aspect
    names a fixed place before the scene is loaded); others unchanged."""
    if place is None or aspect.time is None or aspect.lat is None or aspect.lon is None:
        return aspect
    when = aspect.time - timedelta(hours=(place[1] - aspect.lon) / 15.0)
    return aspect.with_(time=when, lat=place[0], lon=place[1])


def build_window(
    model: OperatorModel,
    connection: DeviceConnection,
    options: ConsoleOptions,
    video: VideoFeed | None = None,
) -> ConsoleWindow:
    """The sized window; its monitor shows ``video``, else the connection's video output."""
    window = ConsoleWindow(model, connection.video if video is None else video, options.place)
    window.resize(*options.size)
    window.fit_panels()
    return window


def run_console(options: ConsoleOptions, aspect: Aspect, scene: SceneBundle | None = None) -> int:
    """Open everything, run the window (or take the screenshot), close everything.

    ``scene``: the bundle of ``options.scene`` if the caller has it already (else loaded).
    """
    if scene is None:
        if options.scene is None:
            raise ValueError("no scene: ConsoleOptions.scene is None and none was handed over")
        scene = load_scene(options.scene, coding=options.coding, view=options.view,
                           albedo=options.albedo)  # fmt: skip
    if options.place is None:
        aspect = at_scene(aspect, scene_place(scene))
    profile = options.profile or ("extended" if options.coding == "pair88" else "gmr270")
    app = application()
    with connect(options.port, profile=profile) as device:
        model = OperatorModel(device, scene, aspect, scene_name=options.scene,
                              place=options.place)  # fmt: skip
        trackball: Trackball | None = None
        window: ConsoleWindow | None = None
        stream: VideoStreamReader | None = None
        try:
            if options.video is not None:
                stream = VideoStreamReader(options.video)
            window = build_window(model, device, options, stream)
            if options.trackball is not None:
                trackball = open_trackball(options.trackball, window.trackball)
            window.show()
            if options.screenshot is not None:
                return _screenshot(window, options)
            return _exec(app)
        finally:
            if trackball is not None:
                trackball.close()
            model.close()
            if window is not None:
                window.release()
                window.close()
                window.deleteLater()
            if stream is not None:
                stream.close()
            QCoreApplication.processEvents()


def _exec(app: QApplication) -> int:
    """``app.exec()``, with Ctrl-C closing the console (and so the device) cleanly."""
    previous = signal.signal(signal.SIGINT, lambda *_: app.quit())
    wake = QTimer()  # Python runs signal handlers only between bytecodes: let it, 5x a second
    wake.timeout.connect(lambda: None)
    wake.start(200)
    try:
        return int(app.exec())
    finally:
        wake.stop()
        signal.signal(signal.SIGINT, previous)


def _screenshot(window: ConsoleWindow, options: ConsoleOptions) -> int:
    """Wait for the aspect on the monitor (and the error view), grab the window."""
    assert options.screenshot is not None
    painted: list[int] = []
    window.monitor.framePainted.connect(painted.append)

    def shown() -> bool:
        update = window.last_update
        if update is None or window.monitor.painted_frame is None:
            return False
        return window.monitor.painted_frame >= int(update.frame) and len(painted) >= max(
            1, options.frames
        )

    if not wait_until(shown, SCREENSHOT_TIMEOUT_S):
        raise StationError("the monitor never showed the aspect (no frame in the video output)")
    wait_until(lambda: window.error_view.stats is not None, 10.0)
    # Let the last paints land (panels, charts) before grabbing.
    end = time.monotonic() + 0.2
    wait_until(lambda: time.monotonic() > end, 1.0)
    pixmap = window.grab()
    options.screenshot.parent.mkdir(parents=True, exist_ok=True)
    if not pixmap.save(str(options.screenshot), "PNG"):
        raise StationError(f"cannot write the screenshot {options.screenshot}")
    print(f"console screenshot {options.screenshot}: {pixmap.width()}x{pixmap.height()}, "
          f"frame {window.monitor.painted_frame}")  # fmt: skip
    return 0
