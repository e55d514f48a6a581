"""The console on a device reached like a remote one: its monitor shows the video stream.

The device is a ``devicesim serve --video-stream 127.0.0.1:0`` whose link the station opens
by its port, so the connection has no shared memory (as over ``socket://``); the monitor
reads the frames the device sends over TCP and must show exactly the device's picture.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from pytestqt.qtbot import QtBot

from station.aspect import Aspect
from station.console.app import ConsoleOptions
from station.console.window import ConsoleWindow
from station.operator.events import UpdateApplied
from station.operator.model import OperatorModel
from station.scene.bundle import load_scene
from station.transport.connect import DeviceConnection, connect
from station.transport.device_process import DeviceProcess
from station.transport.video_stream import VideoStreamError, VideoStreamReader

pytestmark = pytest.mark.integration

ASPECT = Aspect(sun_azimuth=135.0, sun_elevation=35.0)

Console = tuple[DeviceProcess, DeviceConnection, OperatorModel, ConsoleWindow]


@pytest.fixture
def streamed(qtbot: QtBot) -> Iterator[Console]:
    scene = load_scene("sample:jacksboro")
    with DeviceProcess.start(extra_args=("--video-stream", "127.0.0.1:0")) as process:
        url = process.info["video_stream"]
        with connect(process.port) as device, VideoStreamReader(url) as video:
            assert device.video is None  # a device at a port: no shared memory
            model = OperatorModel(device, scene, ASPECT)
            window = ConsoleWindow(model, video)
            try:
                window.resize(1400, 900)
                window.show()
                qtbot.waitExposed(window)
                yield process, device, model, window
            finally:
                model.close()
                window.release()
                window.close()


def _shown(model: OperatorModel, window: ConsoleWindow) -> bool:
    update = window.last_update
    painted = window.monitor.painted_frame
    return (
        model.wait_idle(0.0)
        and isinstance(update, UpdateApplied)
        and painted is not None
        and painted >= update.frame
    )


def _azimuth(window: ConsoleWindow) -> float | None:
    """The sun azimuth of the last update applied, if any."""
    update = window.last_update
    return None if update is None or update.aspect is None else update.aspect.sun_azimuth


def test_the_monitor_shows_the_streamed_device_frame(qtbot: QtBot, streamed: Console) -> None:
    _, device, model, window = streamed
    qtbot.waitUntil(lambda: _shown(model, window), timeout=30000)
    first = window.monitor.frame
    assert first is not None and first.shape[2] == 4
    assert np.array_equal(first[..., :3], device.link.read_frame())
    assert not first[..., 3].any()  # RGBX, X = 0, as the QImage format wants
    model.change(sun_azimuth=250.0, sun_elevation=20.0)
    qtbot.waitUntil(lambda: _shown(model, window) and _azimuth(window) == 250.0, timeout=30000)
    shown = window.monitor.frame
    assert shown is not None
    assert not np.array_equal(shown, first)  # the picture changed with the aspect
    assert np.array_equal(shown[..., :3], device.link.read_frame())  # what the device shows
    assert window.monitor.error is None


def test_the_monitor_says_when_the_stream_ends(qtbot: QtBot, streamed: Console) -> None:
    process, _, model, window = streamed
    qtbot.waitUntil(lambda: _shown(model, window), timeout=30000)
    process.stop()
    qtbot.waitUntil(lambda: window.monitor.error is not None, timeout=10000)
    assert "closed its video stream" in str(window.monitor.error)
    assert window.monitor.frame is not None  # the last picture stays shown


def test_a_console_video_option_is_a_tcp_url() -> None:
    assert ConsoleOptions(video="tcp://127.0.0.1:5900").video == "tcp://127.0.0.1:5900"
    with pytest.raises(VideoStreamError, match="tcp://HOST:PORT"):
        ConsoleOptions(video="socket://127.0.0.1:5900")
