"""The endpoint's READ_FRAME_Z: slices of one stream per picture, compressed once."""

from __future__ import annotations

import zlib

import numpy as np

from devicesim.endpoint import DEVICE_VERSION, Endpoint
from protocol import codec
from protocol import commands as c

from .helpers import Wire, small


def _host(width: int = 16, height: int = 8) -> tuple[Endpoint, Wire]:
    endpoint = Endpoint(small(width=width, height=height))
    host = Wire(endpoint)
    reply = host.call(c.Identify())
    assert isinstance(reply, c.IdentifyReply) and reply.version == DEVICE_VERSION
    rng = np.random.default_rng(3)
    for bank in range(3):
        data = rng.integers(0, 4, width * height, dtype=np.uint8).tobytes()
        assert isinstance(host.call(c.LoadBank(bank, 0, data)), c.Ack)
    host.call(c.SetDisplay(c.DisplayMode.BANKS, 0, (0, 1, 2)))
    host.call(c.Commit())
    return endpoint, host


def test_slices_fit_together_into_the_frames_stream() -> None:
    endpoint, host = _host()
    rgb = bytes(endpoint.frame_bytes())
    stream = codec.deflate_frame(rgb)
    got = b""
    for offset in range(0, len(stream) + 20, 20):
        reply = host.call(c.ReadFrameZ(offset, 20))
        assert isinstance(reply, c.FrameZData)
        assert (reply.offset, reply.total) == (offset, len(stream))
        assert reply.frame_crc == zlib.crc32(rgb) == endpoint.frame_crc()
        assert reply.frame == endpoint.frame_number
        got += reply.data
    assert got == stream  # the slice at the end is short, the one past it empty
    assert codec.inflate_frame(got, len(rgb)) == rgb
    assert endpoint.deflated == 1  # one picture, compressed once for all its slices


def test_a_new_picture_gets_a_new_stream() -> None:
    endpoint, host = _host()
    first = host.call(c.ReadFrameZ(0, 1000))
    host.call(c.LoadBank(0, 0, bytes(16 * 8)))
    second = host.call(c.ReadFrameZ(0, 1000))  # fast timing: the blank comes first
    assert isinstance(first, c.FrameZData) and isinstance(second, c.FrameZData)
    assert second.frame_crc != first.frame_crc
    assert codec.inflate_frame(second.data, 16 * 8 * 3) == bytes(endpoint.frame_bytes())
    assert endpoint.deflated == 2


def test_a_slice_longer_than_a_reply_is_out_of_range() -> None:
    endpoint, host = _host()
    limit = codec.max_data(c.FrameZData, endpoint.connection.max_payload)
    assert isinstance(host.call(c.ReadFrameZ(0, limit)), c.FrameZData)
    reply = host.call(c.ReadFrameZ(0, limit + 1))
    assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.OUT_OF_RANGE
