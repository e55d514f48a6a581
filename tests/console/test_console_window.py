"""The console on a real (simulated) device: bound to the model, never blocked, end to end.

Each test starts a ``devicesim serve`` through ``station.transport.connect``, the operator
model and the window (offscreen), and closes them all, so no thread, process or mapping
outlives it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt, QTimer
from pytestqt.qtbot import QtBot

from protocol.trackball import MouseEvent, MouseProtocol, encode
from station.aspect import Aspect
from station.console.window import ConsoleWindow
from station.operator.events import UpdateApplied
from station.operator.model import OperatorModel
from station.scene.bundle import load_scene
from station.transport.connect import DeviceConnection, connect
from station.transport.trackball import TrackballReader

pytestmark = pytest.mark.integration

ASPECT = Aspect(sun_azimuth=135.0, sun_elevation=35.0)


@pytest.fixture
def console(qtbot: QtBot) -> Iterator[tuple[DeviceConnection, OperatorModel, ConsoleWindow]]:
    scene = load_scene("sample:jacksboro")
    with connect() as device:
        model = OperatorModel(device, scene, ASPECT)
        window = ConsoleWindow(model, device.video)
        try:
            window.resize(1400, 900)
            window.show()
            qtbot.waitExposed(window)
            qtbot.waitUntil(lambda: _shown(window), timeout=30000)
            yield device, model, window
        finally:
            model.close()
            window.release()
            window.close()


def _shown(window: ConsoleWindow) -> bool:
    """The last update the model applied is the picture the monitor painted."""
    update = window.last_update
    painted = window.monitor.painted_frame
    return isinstance(update, UpdateApplied) and painted is not None and painted >= update.frame


def _settled(model: OperatorModel, window: ConsoleWindow) -> bool:
    """The model is idle, the window has heard of the update of its latest aspect (the
    signal is queued: an idle model may still have it on its way) and painted it."""
    update = window.last_update
    return (
        model.wait_idle(0.0)
        and isinstance(update, UpdateApplied)
        and update.aspect == model.aspect
        and _shown(window)
    )


def test_panels_mirror_the_model_and_forward_edits(
    qtbot: QtBot, console: tuple[DeviceConnection, OperatorModel, ConsoleWindow]
) -> None:
    _, model, window = console
    panel = window.aspect_panel
    assert panel.az.value() == pytest.approx(135.0)
    assert panel.by_sun.isChecked()
    model.change(sun_azimuth=200.0, sun_elevation=20.0)  # model -> widgets
    qtbot.waitUntil(lambda: panel.az.value() == pytest.approx(200.0), timeout=5000)
    assert panel.el.value() == pytest.approx(20.0)
    panel.visibility.setValue(50)  # widgets -> model
    assert model.aspect.visibility_km == pytest.approx(
        10 ** (np.log10(0.3) + 0.5 * (2 - np.log10(0.3)))
    )
    panel.monochrome.setChecked(True)
    assert model.aspect.monochrome
    qtbot.waitUntil(lambda: _settled(model, window), timeout=30000)
    assert window.link_panel.wire.text().startswith(("haze", "albedo", "sun"))
    qtbot.waitUntil(lambda: window.error_view.stats is not None, timeout=30000)


def test_gui_never_waits_for_a_stalled_link(
    qtbot: QtBot, console: tuple[DeviceConnection, OperatorModel, ConsoleWindow]
) -> None:
    device, model, window = console
    assert device.process is not None
    beats: list[float] = []
    timer = QTimer()
    timer.setTimerType(Qt.TimerType.PreciseTimer)
    timer.setInterval(1)
    timer.timeout.connect(lambda: beats.append(time.perf_counter()))
    timer.start()
    os.kill(device.process.pid, signal.SIGSTOP)
    try:
        t0 = time.perf_counter()
        model.change(sun_azimuth=250.0, sun_elevation=40.0)  # the applier will block, not us
        window.aspect_panel.visibility.setValue(30)
        returned = time.perf_counter() - t0
        qtbot.wait(500)  # the GUI keeps running while the device does not answer
    finally:
        os.kill(device.process.pid, signal.SIGCONT)
        timer.stop()
    assert model.queue_depth <= 1
    assert returned < 0.25  # the calls returned without waiting on the link (2 s stall)
    gap_ms = max(np.diff(beats)) * 1e3 if len(beats) > 1 else float("inf")
    print(f"heartbeat: {len(beats)} beats, longest gap {gap_ms:.1f} ms during the stall")
    assert len(beats) > 50  # the 1 ms timer ran throughout (loose: a shared machine)
    qtbot.waitUntil(lambda: _settled(model, window), timeout=30000)
    assert model.aspect.sun_azimuth == pytest.approx(250.0)


def test_trackball_packet_changes_the_monitor_to_the_devices_frame(
    qtbot: QtBot, console: tuple[DeviceConnection, OperatorModel, ConsoleWindow]
) -> None:
    device, model, window = console
    before = window.monitor.frame
    assert before is not None
    before = before.copy()
    master, slave = os.openpty()
    try:
        with TrackballReader.open(
            os.ttyname(slave), MouseProtocol.MICROSOFT, on_event=window.trackball
        ) as reader:
            os.write(master, encode(MouseProtocol.MICROSOFT, MouseEvent(40, 20)))
            qtbot.waitUntil(lambda: reader.events >= 1, timeout=5000)
            qtbot.waitUntil(
                lambda: model.aspect.sun() != ASPECT.sun() and _settled(model, window),
                timeout=30000,
            )
    finally:
        os.close(slave)
        os.close(master)
    az, el = model.aspect.sun()
    assert az > 135.0 and el > 35.0  # x -> azimuth, y (up) -> elevation
    shown = window.monitor.frame
    assert shown is not None
    assert not np.array_equal(shown, before)  # the picture changed
    assert window.monitor.latency_ms is not None
    assert np.array_equal(shown[..., :3], device.link.read_frame())  # what the device shows


def test_screenshot_shows_the_monitor_image_where_it_is(
    qtbot: QtBot, console: tuple[DeviceConnection, OperatorModel, ConsoleWindow]
) -> None:
    device, model, window = console
    qtbot.waitUntil(lambda: _settled(model, window), timeout=30000)
    frame = device.link.read_frame()
    shot = window.grab().toImage()
    monitor = window.monitor
    rect = monitor.image_rect()
    h, w, _ = frame.shape
    scale = rect.width() / w
    assert rect.height() / h == pytest.approx(scale)  # square pixels
    origin = monitor.mapTo(window, QPoint(0, 0))
    dpr = shot.devicePixelRatio()
    hits = total = 0
    for y in range(2, h, h // 16):
        for x in range(2, w, w // 16):
            px = origin.x() + rect.x() + (x + 0.5) * scale
            py = origin.y() + rect.y() + (y + 0.5) * scale
            c = shot.pixelColor(QPoint(int(px * dpr), int(py * dpr)))
            got = (c.red(), c.green(), c.blue())
            total += 1
            hits += got == tuple(int(v) for v in frame[y, x])
    assert hits >= 0.95 * total  # the overlay covers a corner


def test_console_command_writes_a_screenshot(tmp_path: Path) -> None:
    out = tmp_path / "console.png"
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    done = subprocess.run(
        [sys.executable, "-m", "station.apps.cli", "console", "--screenshot", str(out),
         "--sun-az", "200", "--sun-el", "30", "--size", "1200", "800"],
        capture_output=True, text=True, timeout=240, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    from PIL import Image

    with Image.open(out) as image:
        assert image.size == (1200, 800)


def test_console_without_a_display_says_so_and_exits_2() -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-c",
         "import sys; from station.apps.cli import main; code = main(['console']); "
         "assert not [m for m in sys.modules if m.startswith(('PySide6', 'pyqtgraph'))]; "
         "sys.exit(code)"],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert "no display" in done.stderr


def test_link_panel_shows_the_links_protocol_log(
    qtbot: QtBot, console: tuple[DeviceConnection, OperatorModel, ConsoleWindow]
) -> None:
    _, model, window = console
    qtbot.waitUntil(lambda: _settled(model, window), timeout=30000)
    window._poll_link()
    text = window.link_panel.protocol.toPlainText()
    assert "> IDENTIFY seq" in text and "< IDENTIFY seq" in text
    assert any(e.opcode == "COMMIT" for e in model.protocol_log())
    window.link_panel.filter.setText("COMMIT")
    shown = window.link_panel.protocol.toPlainText().splitlines()
    assert shown and all("COMMIT" in line for line in shown)
