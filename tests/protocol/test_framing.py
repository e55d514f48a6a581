"""Frame decoder: whole, split, byte by byte, with garbage and damage (after pymodbus's
framer tests), and the length limit that bounds memory."""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Sequence

import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import CrcError, DecodeError, EncodeError, FramingError, PayloadError
from protocol.framing import Frame, FrameDecoder, encode_frame, max_encoded_size

FRAMES = [
    (1, 0x10, b"\x03\x00\x04\x00\x00" + bytes(range(256)) * 3),
    (2, 0x02, b""),
    (0xFFFF, 0x91, b"\x00" * 300),
    (7, 0x81, os.urandom(1000)),
]
WIRE = [encode_frame(seq, op, (payload,)) for seq, op, payload in FRAMES]
STREAM = b"".join(WIRE)


def _drain(decoder: FrameDecoder) -> list[Frame | type[DecodeError]]:
    """Every frame or error type the decoder has, in order."""
    out: list[Frame | type[DecodeError]] = []
    while True:
        try:
            frame = decoder.next_frame()
        except DecodeError as exc:
            out.append(type(exc))
            continue
        if frame is None:
            return out
        out.append(frame)


def _decoded(items: list[Frame | type[DecodeError]]) -> list[tuple[int, int, bytes]]:
    return [(f.seq, f.opcode, f.payload) for f in items if isinstance(f, Frame)]


def _feed(
    chunks: Sequence[bytes | bytearray | memoryview], max_payload: int = 65536
) -> list[Frame | type[DecodeError]]:
    decoder = FrameDecoder(max_payload)
    out: list[Frame | type[DecodeError]] = []
    for chunk in chunks:
        decoder.feed(chunk)
        out += _drain(decoder)
    return out


def test_whole_buffer() -> None:
    items = _feed([STREAM])
    assert _decoded(items) == FRAMES
    assert len(items) == len(FRAMES)
    assert all(
        isinstance(f, Frame) and f.crc == zlib.crc32(w)
        for f, w in zip(items, [_header(s, o) + p for s, o, p in FRAMES], strict=True)
    )
    assert [f.session for f in items if isinstance(f, Frame)] == [0, 0, None, None]


def _header(seq: int, opcode: int, session: int = 0) -> bytes:
    """seq, opcode and (for a command) the session, as SPEC 2.1 lays them out."""
    head = struct.pack("<HB", seq, opcode)
    return head if opcode & 0x80 else head + struct.pack("<I", session)


def test_command_frames_carry_a_session_and_replies_none() -> None:
    wire = encode_frame(9, 0x41, (b"\x01",), session=0xA1B2C3D4)
    assert cobs.decode(wire[1:-1])[:8] == bytes.fromhex("0900 41 d4c3b2a1 01".replace(" ", ""))
    (frame,) = _feed([wire])
    assert isinstance(frame, Frame) and (frame.session, frame.payload) == (0xA1B2C3D4, b"\x01")
    with pytest.raises(EncodeError):
        encode_frame(9, 0xC1, (), session=1)
    with pytest.raises(EncodeError):
        encode_frame(9, 0x41, (), session=-1)


def test_queued_counts_complete_frames_not_yet_taken() -> None:
    decoder = FrameDecoder()
    decoder.feed(WIRE[0] + WIRE[1] + WIRE[2][:5])
    assert decoder.queued == len(WIRE[0]) + len(WIRE[1]) - 4  # without the delimiters
    assert decoder.buffered == 4
    decoder.next_frame()
    assert decoder.queued == len(WIRE[1]) - 2
    decoder.next_frame()
    assert decoder.queued == 0 and decoder.next_frame() is None


def test_halved() -> None:
    half = len(STREAM) // 2
    assert _decoded(_feed([STREAM[:half], STREAM[half:]])) == FRAMES


def test_byte_by_byte() -> None:
    assert _decoded(_feed([STREAM[i : i + 1] for i in range(len(STREAM))])) == FRAMES


def test_memoryview_and_bytearray_input() -> None:
    assert _decoded(_feed([bytearray(STREAM[:100]), memoryview(STREAM)[100:]])) == FRAMES


@given(st.lists(st.integers(0, len(STREAM)), max_size=8))
@settings(max_examples=60, deadline=None)
def test_any_split(cuts: list[int]) -> None:
    points = [0, *sorted(cuts), len(STREAM)]
    chunks = [STREAM[a:b] for a, b in zip(points, points[1:], strict=False)]
    items = _feed(chunks)
    assert _decoded(items) == FRAMES
    assert len(items) == len(FRAMES)  # no spurious errors


def test_garbage_before_and_after() -> None:
    garbage = b"\x17\xff\x42" * 50
    items = _feed([garbage + STREAM + garbage])
    assert _decoded(items) == FRAMES
    assert all(i is FramingError or i is CrcError or isinstance(i, Frame) for i in items)


def test_garbage_with_zeros_between_frames() -> None:
    noise = os.urandom(500)
    items = _feed([WIRE[0], noise, WIRE[1], noise, WIRE[2] + WIRE[3]])
    assert _decoded(items) == FRAMES


@pytest.mark.parametrize("flip", [0, 2, 3, 10, -1])
def test_bad_crc_never_delivered(flip: int) -> None:
    raw = bytearray(_header(4, 0x10) + b"\x01" * 20)
    raw += struct.pack("<I", zlib.crc32(raw))
    raw[flip] ^= 0x40  # valid COBS, wrong CRC
    items = _feed([WIRE[0], b"\x00" + cobs.encode(bytes(raw)) + b"\x00", WIRE[2]])
    assert _decoded(items) == [FRAMES[0], FRAMES[2]]
    assert items[1] is CrcError


@pytest.mark.parametrize("index", [1, 2, 5, 40, 300])
def test_dropped_byte_loses_only_that_frame(index: int) -> None:
    damaged = WIRE[0][:index] + WIRE[0][index + 1 :]
    items = _feed([damaged, WIRE[1], WIRE[2], WIRE[3]])
    assert _decoded(items) == FRAMES[1:]


@given(st.data())
@settings(max_examples=80, deadline=None)
def test_flipped_byte_loses_at_most_its_neighbours(data: st.DataObject) -> None:
    frame = data.draw(st.sampled_from(range(len(WIRE))))
    wire = bytearray(WIRE[frame])
    pos = data.draw(st.integers(0, len(wire) - 1))
    wire[pos] ^= data.draw(st.integers(1, 255))
    stream = [*WIRE[:frame], bytes(wire), *WIRE[frame + 1 :]]
    decoded = _decoded(_feed([b"".join(stream)]))
    # The damaged frame is never delivered altered; a flipped delimiter may also take the
    # neighbouring frame with it, but every other frame survives.
    others = [f for i, f in enumerate(FRAMES) if abs(i - frame) > 1]
    assert all(f in decoded for f in others)
    assert all(f in FRAMES for f in decoded)
    assert len(decoded) >= len(FRAMES) - 2


def test_over_long_run_is_discarded_without_buffering() -> None:
    decoder = FrameDecoder(max_payload=1000)
    limit = max_encoded_size(1000)
    chunk = b"\x01" * 4096
    for _ in range(2000):  # 8 MB without a delimiter
        decoder.feed(chunk)
        assert decoder.buffered <= limit
    assert _drain(decoder) == [FramingError]
    good = encode_frame(3, 0x02, (b"",))
    decoder.feed(b"\x01\x02" + good)
    assert _decoded(_drain(decoder)) == [(3, 0x02, b"")]


def test_over_long_run_in_one_feed_then_good_frame() -> None:
    good = encode_frame(3, 0x02, (b"",))
    items = _feed([b"\x05" * 100_000 + good], max_payload=1000)
    assert items[0] is FramingError
    assert _decoded(items) == [(3, 0x02, b"")]


def test_largest_payload_accepted_and_one_more_refused() -> None:
    payload = os.urandom(1000)
    ok = encode_frame(1, 0x10, (payload,))
    too_long = encode_frame(2, 0x10, (bytes(1001),))  # zeros: COBS length within the bound
    items = _feed([ok, too_long], max_payload=1000)
    assert _decoded(items) == [(1, 0x10, payload)]
    assert items[-1] is PayloadError


def test_worst_case_cobs_frame_of_max_payload_fits_the_bound() -> None:
    payload = b"\x01" * 5000  # no zeros: COBS adds the most overhead
    assert _decoded(_feed([encode_frame(9, 0x10, (payload,))], max_payload=5000)) == [
        (9, 0x10, payload)
    ]


@given(st.integers(0, 2000), st.integers(1, 255))
@settings(max_examples=100, deadline=None)
def test_bound_holds_for_the_worst_case_of_every_size(size: int, fill: int) -> None:
    raw = bytes([fill]) * (size + 11)  # a command without a zero byte: the most overhead
    assert len(cobs.encode(raw)) <= max_encoded_size(size)


@pytest.mark.parametrize("body", [b"\x02\x01", b"\x01", b"\x03\x01\x01", b"\x09abc"])
def test_short_or_broken_cobs(body: bytes) -> None:
    assert _feed([b"\x00" + body + b"\x00"]) == [FramingError]


@given(st.binary(max_size=3000))
@settings(max_examples=200, deadline=None)
def test_random_bytes_raise_only_decode_errors(noise: bytes) -> None:
    decoder = FrameDecoder(max_payload=512)
    decoder.feed(noise)
    for item in _drain(decoder):
        assert isinstance(item, Frame) or issubclass(item, DecodeError)


def test_parts_are_concatenated() -> None:
    assert encode_frame(5, 0x10, (b"ab", b"", b"cd")) == encode_frame(5, 0x10, (b"abcd",))
