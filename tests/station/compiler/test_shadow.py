"""The station's shadow of the device: the frame it predicts is the device's, bit for bit;
``verify`` checks it by STATUS's frame CRC, catches a device changed behind its back, and
the error is computed without reading the frame back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import commands as c
from station.aspect import Aspect
from station.compiler.metrics import error_stats
from station.controller import FrameMismatchError, LineCount, Station

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)

# (coding, photo, a sequence of aspects applied one after the other)
SEQUENCES = [
    ("paper44", False, [SUN, SUN.with_(sun_azimuth=200.0), SUN.with_(sun_elevation=-3.0)]),
    (
        "paper44",
        False,
        [
            SUN.with_(visibility_km=8.0, method="multipass", monochrome=True),
            SUN.with_(visibility_km=3.0, method="multipass", monochrome=True),
            SUN.with_(visibility_km=3.0, sun_azimuth=100.0, method="multipass", monochrome=True),
        ],
    ),
    ("palette", False, [SUN.with_(visibility_km=10.0), SUN.with_(visibility_km=4.0)]),
    ("linear3", False, [SUN.with_(visibility_km=10.0), SUN.with_(visibility_km=4.0)]),
    ("paper44", True, [SUN.with_(albedo="photo"), SUN.with_(albedo="photo", visibility_km=6.0)]),
    ("paper44", True, [SUN.with_(albedo="photo", shading=False, visibility_km=5.0)]),
]


def _shown(st: Station) -> np.ndarray:
    h, w = st.scene.shape
    return np.asarray(st.link.device.frame())[:h, :w]  # type: ignore[attr-defined]


@pytest.mark.parametrize("engine", ["staged", "fast"])
@pytest.mark.parametrize(("coding", "photo", "aspects"), SEQUENCES)
def test_the_predicted_frame_is_the_devices_pixel_for_pixel(
    coding, photo, aspects, engine, scene_for, station_for
):
    st = station_for(scene_for(coding, photo=photo), engine=engine)
    for aspect in aspects:
        st.apply(aspect)
        np.testing.assert_array_equal(st.predicted_frame(), _shown(st))
        status = st.verify()
        assert st.verified and status.frame_crc == st.link.device.frame_crc()


def test_the_error_needs_no_read_back(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    st.apply(SUN)
    n0 = len(st.link.commands)
    for az in (300.0, 250.0):
        st.apply(SUN.with_(sun_azimuth=az))
        err = st.error()
        assert err == error_stats(_shown(st), st.reference())
    sent = st.link.commands[n0:]
    assert not any(isinstance(x, (c.ReadFrame, c.ReadBank)) for x in sent)
    assert st.line["readback"] == LineCount()
    assert st.verified


def test_a_bank_changed_behind_the_stations_back_is_caught(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    st.apply(SUN)
    st.verify()
    device = st.link.device
    bank = next(iter(st.program.banks))  # the orientation bank the station loaded
    before = device.frame_crc()
    tampered = (255 - np.asarray(device.bank(bank))).astype(np.uint8).tobytes()
    device.load_bank(bank, 0, tampered)  # another host, a cosmic ray: the station cannot know
    assert device.frame_crc() != before
    st.apply(SUN.with_(sun_azimuth=300.0))  # a sun move sends no bank
    with pytest.raises(FrameMismatchError, match="crc="):
        st.error()
    # the station forgot what it believed: the next update starts from a reset and is right
    st.apply(SUN.with_(sun_azimuth=300.0))
    st.verify()
    np.testing.assert_array_equal(st.predicted_frame(), _shown(st))


def test_readback_says_which_pixels_differ(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    st = Station(st.link, st.scene, readback=True)
    st.apply(SUN)
    st.link.device.load_bank(next(iter(st.program.banks)), 0, bytes(64 * 64))
    st.apply(SUN.with_(sun_azimuth=10.0))  # sends no bank: the zeroed one stays
    with pytest.raises(FrameMismatchError, match=r"pixels differ, the first at"):
        st.verify()
    assert st.line["readback"].received > 0  # compressed (READ_FRAME_Z): under 64 * 64 * 3


def test_the_line_is_counted_whole(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    stats = st.link.stats
    sent0, recv0 = stats.bytes_sent, stats.bytes_received
    first = st.apply(SUN)
    move = st.apply(SUN.with_(sun_azimuth=300.0))
    st.error()
    st.frame()  # asked for: a read-back
    total = st.line["update"] + st.line["verify"] + st.line["readback"]
    assert total == LineCount(stats.bytes_sent - sent0, stats.bytes_received - recv0)
    # the line also carries the update's check that the device is still the one it knows
    assert first.line.total >= first.wire.bytes and move.line.total >= move.wire.bytes
    assert move.line.sent < 1024 and move.line.received < 1024
    assert 0 < st.line["verify"].total < 200  # STATUS exchanges, not a frame
    assert st.line["readback"].received > 0  # compressed (READ_FRAME_Z): under 64 * 64 * 3
    assert math.isclose(LineCount(0, 11520).seconds(115200), 1.0)


def test_the_shadow_holds_only_the_banks_the_station_wrote(scene_for, station_for):
    st = station_for(scene_for("paper44"), profile="extended")
    st.apply(SUN.with_(visibility_km=8.0, method="multipass", monochrome=True))
    held = st._shadow.banks_held
    assert set(held) <= set(st.program.banks) | {p.bank for s in st.program.steps for p in s.passes}
    assert len(held) < st.profile.banks
