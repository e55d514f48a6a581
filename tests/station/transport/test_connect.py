"""``connect``: the one way to open a device, a given port or a local ``devicesim serve``."""

from __future__ import annotations

import numpy as np
import pytest

from station.errors import LinkError, LinkTimeoutError
from station.transport import connect as connect_module
from station.transport.connect import DeviceConnection, connect
from station.transport.device_process import DeviceStartError
from station.transport.link import Link
from station.transport.video import VideoError

from ..fake_device import FakeDevice, SocketServer


def test_a_given_port_opens_only_the_link() -> None:
    server = SocketServer(FakeDevice())
    try:
        with connect(server.url, timeout=5.0) as device:
            assert isinstance(device.link, Link) and not device.link.closed
            assert device.link.profile is not None and device.link.profile.name == "tiny"
            assert device.video is None and device.process is None
            assert device.port == server.url
            device.link.load_bank(0, np.full(64 * 32, 7, np.uint8))  # a working link
        assert device.link.closed
        device.close()  # closing twice is harmless
    finally:
        server.stop()


def test_a_missing_port_is_a_one_line_link_error() -> None:
    with pytest.raises(LinkError) as info:
        connect("/nonexistent/ttyS99")
    assert "cannot open serial port" in str(info.value) and "\n" not in str(info.value)


def test_a_port_where_nothing_answers_times_out() -> None:
    with pytest.raises(LinkTimeoutError) as info:
        connect("loop://", timeout=0.02, retries=1)
    assert "\n" not in str(info.value)


@pytest.mark.integration
@pytest.mark.parametrize("profile", ["gmr270", "extended"])
def test_without_a_port_a_local_device_is_started(profile: str) -> None:
    with connect(profile=profile) as device:
        process, video = device.process, device.video
        assert process is not None and process.alive and video is not None
        assert device.link.profile is not None and device.link.profile.name == profile
        assert device.port == process.port
        device.link.reset(16, 8)
        shown = device.link.commit()
        for _ in range(500):  # the video output shows the device's frames (fast timing)
            got = video.read()
            if got is not None and got[0] >= shown:
                break
        else:
            pytest.fail("no frame in the video output")
    assert not process.alive and device.link.closed
    with pytest.raises(VideoError):
        video.read()


@pytest.mark.integration
def test_a_device_that_does_not_start_is_a_one_line_error() -> None:
    with pytest.raises(DeviceStartError) as info:
        connect(profile="no-such-profile")
    message = str(info.value)
    assert "\n" not in message and "did not start" in message and "invalid choice" in message


@pytest.mark.integration
def test_a_failure_after_the_start_stops_the_device(monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[object] = []
    real_start = connect_module.DeviceProcess.start

    def start(**kwargs: str) -> connect_module.DeviceProcess:
        process = real_start(**kwargs)
        started.append(process)
        return process

    def refuse(*args: object, **kwargs: object) -> Link:
        raise LinkTimeoutError("no reply")

    monkeypatch.setattr(connect_module.DeviceProcess, "start", start)
    monkeypatch.setattr(connect_module.Link, "open", refuse)
    with pytest.raises(LinkTimeoutError):
        connect()
    (process,) = started
    assert isinstance(process, connect_module.DeviceProcess) and not process.alive


def test_close_goes_on_when_a_part_fails() -> None:
    closed: list[str] = []

    class Part:
        def __init__(self, name: str, fails: bool = False) -> None:
            self.name, self.fails = name, fails

        def close(self) -> None:
            closed.append(self.name)
            if self.fails:
                raise OSError(f"{self.name} failed")

        def stop(self) -> int:
            closed.append(self.name)
            return 0

    device = DeviceConnection(Part("link"), Part("video", fails=True), Part("process"))  # type: ignore[arg-type]
    with pytest.raises(OSError, match="video failed"):
        device.close()
    assert closed == ["video", "link", "process"]
    device.close()  # video and process are forgotten, the link's close is idempotent
    assert closed == ["video", "link", "process", "link"]


def test_a_long_start_up_message_keeps_its_last_line() -> None:
    text = (
        "device server (x) did not start: exited; it said: usage: devicesim serve\n"
        "   [--profile P]\ndevicesim serve: error: argument --profile: invalid choice"
    )
    assert connect_module._one_line(text) == (
        "device server (x) did not start: exited; it said: devicesim serve: error: "
        "argument --profile: invalid choice"
    )
    assert connect_module._one_line("one line") == "one line"
