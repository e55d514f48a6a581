"""What the line really carries (issue 17), counted by a byte-counting pty proxy between the
station and a real ``devicesim serve``: a sun move carries under 1 KB each way with its
error still reported, the station's own account agrees with the proxy's count, and the
shadow's frame is the device's pixel for pixel over a real pty."""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from devicesim.noisy_line import Faults, NoisyLine
from station.aspect import Aspect
from station.controller import Station
from station.transport.device_process import DeviceProcess
from station.transport.link import Link

sys.path.insert(0, str(Path(__file__).parents[1] / "station" / "compiler"))
from scenes import make_scene  # noqa: E402

pytestmark = pytest.mark.integration

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


class CountingLine:
    """A clean ``NoisyLine`` (no faults) served in a thread: ``bytes`` counts each way."""

    def __init__(self, upstream: str) -> None:
        self.line = NoisyLine(upstream, Faults())
        self.port = self.line.port
        self._stop = False
        self._thread = threading.Thread(target=self.line.serve, args=(lambda: self._stop,))
        self._thread.start()

    def counts(self) -> tuple[int, int]:
        """(bytes towards the device, bytes towards the host) so far."""
        return self.line.bytes["to-device"], self.line.bytes["to-host"]

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        self.line.close()


@pytest.fixture(scope="module", params=["fast", "faithful"])
def device(request: pytest.FixtureRequest) -> Iterator[DeviceProcess]:
    with DeviceProcess.start(timing=request.param, extra_args=("--size", "64x48")) as proc:
        yield proc


@pytest.fixture
def proxy(device: DeviceProcess) -> Iterator[CountingLine]:
    line = CountingLine(device.port)
    try:
        yield line
    finally:
        line.close()


def test_a_sun_move_carries_under_a_kilobyte_each_way_with_its_error(
    proxy: CountingLine,
) -> None:
    scene = make_scene("paper44")
    with Link.open(proxy.port, timeout=5.0) as link:
        st = Station(link, scene)
        st.apply(SUN)
        st.error()
        for az in (300.0, 280.0, 260.0, 240.0):
            down0, up0 = proxy.counts()
            line0 = st.line["update"] + st.line["verify"] + st.line["readback"]
            report = st.apply(SUN.with_(sun_azimuth=az))
            err = st.error()  # verified by CRC, on the predicted frame
            down, up = (a - b for a, b in zip(proxy.counts(), (down0, up0), strict=True))
            assert report.change == "sun" and np.isfinite(err.rmse)
            assert down < 1024 and up < 1024, (down, up)
            line = st.line["update"] + st.line["verify"] + st.line["readback"] - line0
            assert (line.sent, line.received) == (down, up)  # the report counts the whole line
        shown = st.frame()  # read back over the real pty, only now
        np.testing.assert_array_equal(shown, st.predicted_frame())
        assert st.error() == st.error(shown)


def test_the_shadow_is_the_device_pixel_for_pixel_over_a_pty(proxy: CountingLine) -> None:
    scene = make_scene("palette", photo=True)
    with Link.open(proxy.port, timeout=5.0) as link:
        st = Station(link, scene, readback=True)
        for aspect in (
            SUN.with_(albedo="photo", visibility_km=8.0, method="multipass"),
            SUN.with_(albedo="photo", visibility_km=3.0, method="multipass"),
            SUN.with_(albedo="photo", visibility_km=3.0, sun_elevation=10.0),
        ):
            st.apply(aspect)
            st.verify()
            np.testing.assert_array_equal(st.frame(), st.predicted_frame())


@pytest.mark.parametrize("readback", [False, True])
def test_render_reads_the_frame_back_only_when_asked(
    proxy: CountingLine, tmp_path: Path, readback: bool
) -> None:
    from station.apps.cli import main

    report = tmp_path / "r.json"
    argv = ["render", "--scene", "sample:jacksboro", "--sun-az", "315", "--sun-el", "45"]
    argv += ["--port", proxy.port, "--out", str(tmp_path / "r.png"), "--report", str(report)]
    assert main([*argv, "--readback"] if readback else argv) == 0
    rep = json.loads(report.read_text())
    line = rep["line"]
    down, up = proxy.counts()
    frame_bytes = 100_000  # the scene's frame is hundreds of KB; the rest is not
    assert (line["readback"]["received"] > frame_bytes) == readback
    assert (up > frame_bytes) == readback  # the proxy saw what the report says
    assert line["total"]["sent"] <= down and line["total"]["received"] <= up
    assert line["total"]["received"] + 1024 > up  # all but the connection's IDENTIFY
    assert set(line["update"]["seconds"]) == {"9600", "115200", "1000000"}
    assert rep["error"]["rmse"] > 0
