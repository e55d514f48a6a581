"""The video stream (SPEC section 4.4): a remote device's monitor without shared memory.
Frames arrive compressed, exact (their CRC is STATUS's), and a small change costs a small
delta record, not a frame."""

from __future__ import annotations

import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from protocol.video_stream import StreamDecoder, StreamEncoder, StreamError
from station.aspect import Aspect
from station.controller import Station
from station.transport.device_process import DeviceProcess
from station.transport.link import Link
from station.transport.video_stream import VideoStreamReader

sys.path.insert(0, str(Path(__file__).parents[1] / "station" / "compiler"))
from scenes import make_scene  # noqa: E402

pytestmark = pytest.mark.integration

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


def _wait_for(reader: VideoStreamReader, frame: int) -> np.ndarray:
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        got = reader.latest()
        if got is not None and got[0] >= frame:
            return got[1]
        assert reader.error is None, reader.error
        time.sleep(0.005)
    raise AssertionError(f"frame {frame} never arrived on the video stream")


@pytest.mark.parametrize("timing", ["fast", "faithful"])
def test_the_streamed_picture_is_the_devices(timing: str) -> None:
    args = ("--size", "64x48", "--video-stream", "127.0.0.1:0")
    with DeviceProcess.start(timing=timing, extra_args=args) as device:
        url = device.info["video_stream"]
        with Link.open(device.port, timeout=5.0) as link, VideoStreamReader(url) as video:
            st = Station(link, make_scene("paper44"))
            for az in (315.0, 300.0, 200.0):
                report = st.apply(SUN.with_(sun_azimuth=az))
                status = st.verify()
                shown = _wait_for(video, int(status.frame))
                h, w = st.scene.shape
                np.testing.assert_array_equal(shown[:h, :w], st.predicted_frame())
                assert zlib.crc32(np.ascontiguousarray(shown).tobytes()) == status.frame_crc
                assert report.line.received < 1024  # the picture did not come over the line
            assert video.bytes_received < 3 * 64 * 48 * 3  # compressed, deltas after the key


def test_deltas_are_small_and_damage_is_caught() -> None:
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, 64 * 48 * 3, dtype=np.uint8).tobytes()
    b = bytearray(a)
    b[100] ^= 0xFF
    enc, dec = StreamEncoder(), StreamDecoder()
    key, delta = enc.record(1, 64, 48, a), enc.record(2, 64, 48, bytes(b))
    assert len(delta) < 100 < len(key)
    dec.feed(enc.greeting() + key + delta[:10])
    first = dec.next_frame()
    assert first is not None and first.rgb == a and dec.next_frame() is None
    dec.feed(delta[10:])
    second = dec.next_frame()
    assert second is not None and second.rgb == bytes(b) and second.frame == 2
    bad = StreamDecoder()
    with pytest.raises(StreamError, match="delta record without a key"):
        bad.feed(enc.greeting() + delta)
        bad.next_frame()
    with pytest.raises(StreamError, match="greeting"):
        junk = StreamDecoder()
        junk.feed(b"NOTAVIDEO")
        junk.next_frame()
