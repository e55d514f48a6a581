"""READ_FRAME_Z's messages and its zlib stream: round trips, and streams that must be refused."""

from __future__ import annotations

import os
import zlib

import pytest

from protocol import codec
from protocol import commands as c
from protocol.errors import EncodeError, PayloadError

SIZE = 6000


def test_messages_round_trip() -> None:
    for message in (
        c.ReadFrameZ(offset=70_000, length=4096),
        c.FrameZData(frame=9, frame_crc=0xDEADBEEF, total=123, offset=100, data=b"\x00\x01"),
        c.FrameZData(frame=0, frame_crc=0, total=0, offset=0, data=b""),
    ):
        wire = codec.encode(3, message, session=0x2A5F17C3 if isinstance(message, c.Command) else 0)
        assert codec.decode(wire) == (3, message)


def test_reply_head_is_sixteen_bytes() -> None:
    assert codec.max_data(c.FrameZData, 65536) == 65520
    opcode, parts = codec.encode_payload(c.FrameZData(1, 2, 3, 4, b"xyz"))
    assert (
        opcode == 0xD1
        and b"".join(parts) == bytes.fromhex("01000000020000000300000004000000") + b"xyz"
    )


def test_fields_are_checked() -> None:
    with pytest.raises(EncodeError):
        c.ReadFrameZ(offset=-1, length=1)
    with pytest.raises(EncodeError):
        c.FrameZData(frame=0, frame_crc=2**32, total=0, offset=0, data=b"")


def test_it_reports_the_picture_like_read_frame() -> None:
    assert c.facts(c.Opcode.READ_FRAME_Z) == c.facts(c.Opcode.READ_FRAME)


def test_stream_round_trip() -> None:
    rgb = os.urandom(SIZE // 2) + bytes(SIZE // 2)
    stream = codec.deflate_frame(rgb)
    assert stream == zlib.compress(rgb, codec.FRAME_Z_LEVEL)
    assert codec.inflate_frame(stream, SIZE) == rgb


@pytest.mark.parametrize(
    ("stream", "says"),
    [
        (zlib.compress(bytes(SIZE + 1)), "beyond"),
        (zlib.compress(bytes(100 * SIZE), 9), "beyond"),  # a bomb: ~600 bytes, 600 KB inflated
        (zlib.compress(bytes(SIZE - 1)), "the frame has"),
        (zlib.compress(bytes(SIZE))[:-6], "early"),
        (zlib.compress(bytes(SIZE)) + b"\x00", "after the end"),
        (b"not zlib at all", "not a zlib stream"),
    ],
)
def test_a_stream_not_of_the_frame_is_refused(stream: bytes, says: str) -> None:
    with pytest.raises(PayloadError, match=says):
        codec.inflate_frame(stream, SIZE)


def test_a_bomb_is_never_inflated_past_the_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    """The inflater is asked for at most one byte more than the frame holds."""
    asked: list[int] = []
    real = zlib.decompressobj

    class Counting:
        def __init__(self) -> None:
            self._inner = real()

        def decompress(self, data: bytes, max_length: int = 0) -> bytes:
            assert max_length > 0
            asked.append(max_length)
            return self._inner.decompress(data, max_length)

        def __getattr__(self, name: str) -> object:
            return getattr(self._inner, name)

    monkeypatch.setattr(zlib, "decompressobj", Counting)
    with pytest.raises(PayloadError):
        codec.inflate_frame(zlib.compress(bytes(1000 * SIZE), 9), SIZE)
    assert sum(asked) <= SIZE + 1
