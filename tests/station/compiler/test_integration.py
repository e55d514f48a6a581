"""Through the real pty: a devicesim server process, the Link, the video output."""

from __future__ import annotations

import json

import numpy as np
import pytest

from station.aspect import Aspect
from station.controller import Station

pytestmark = pytest.mark.integration

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


@pytest.fixture
def device():
    from station.transport.device_process import DeviceProcess
    from station.transport.link import Link
    from station.transport.video import VideoReader

    with DeviceProcess.start(profile="gmr270") as dev, Link.open(dev.port) as link:
        video = VideoReader(dev.video)
        try:
            yield link, video
        finally:
            video.close()


def test_pty_station_matches_in_process_device(device, scene_for):
    from ..device_link import DeviceLink

    link, video = device
    scene = scene_for("palette", sky=True)
    st = Station(link, scene, video=video)
    with DeviceLink("gmr270", engine="staged") as reference:
        local = Station(reference, scene)  # SPEC reference
        for aspect in (
            SUN,
            SUN.with_(sun_azimuth=200.0),
            SUN.with_(visibility_km=4.0, monochrome=True, method="multipass"),
            SUN.with_(visibility_km=2.0, monochrome=True, method="multipass"),
            SUN.with_(visibility_km=2.0, method="cascade"),
        ):
            rep = st.apply(aspect)
            local.apply(aspect)
            np.testing.assert_array_equal(st.frame(), local.frame())
            got = video.latest()
            assert got is not None and got[0] >= rep.frame
            h, w = np.asarray(scene.attributes.mask).shape
            np.testing.assert_array_equal(got[1][:h, :w], local.frame())


def test_pty_update_costs(device, scene_for):
    link, video = device
    st = Station(link, scene_for("paper44"), video=video)
    st.apply(SUN)
    sun = st.apply(SUN.with_(sun_azimuth=290.0))
    assert sun.wire.bytes < 1024 and sun.wire.banks == 0
    assert sun.update_ms < 1000.0  # measured in the benchmark, a few ms; loose here
    none = st.apply(SUN.with_(sun_azimuth=290.0))
    assert none.wire.bytes == 0
    hz = SUN.with_(visibility_km=6.0, method="multipass", monochrome=True)
    st.apply(hz)
    haze = st.apply(hz.with_(visibility_km=3.0))
    assert haze.wire.passes == 1


def test_render_command(tmp_path, scene_for):
    from station.apps.cli import main
    from station.scene.bundle import SceneBundle

    path = tmp_path / "scene.npz"
    scene = scene_for("linear3", sky=True)
    assert isinstance(scene, SceneBundle)
    scene.save(path)
    out, report = tmp_path / "out.png", tmp_path / "report.json"
    code = main(
        [
            "render",
            "--scene",
            str(path),
            "--sun-az",
            "315",
            "--sun-el",
            "45",
            "--visibility",
            "5",
            "--out",
            str(out),
            "--report",
            str(report),
        ]
    )
    assert code == 0 and out.exists()
    rep = json.loads(report.read_text())
    assert rep["error"]["rmse"] < 0.6 and rep["error"]["max"] <= 3.0
    assert {"passes", "banks"} <= set(rep["plan"]) and rep["wire"]["bytes_total"] > 0
    assert {"frame_ms", "update_ms"} <= set(rep["timing"])
    from skimage import io

    assert io.imread(out).shape == (48, 64, 3)
