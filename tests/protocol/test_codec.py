"""Codec: every message survives encode then decode; illegal messages and payloads fail
with the protocol's own typed errors."""

from __future__ import annotations

import os
import struct

import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import codec
from protocol import commands as c
from protocol.crc import crc32
from protocol.errors import (
    DecodeError,
    EncodeError,
    FramingError,
    PayloadError,
    ProtocolError,
    UnknownOpcodeError,
)
from protocol.profile import PROFILES, Profile

from .strategies import messages


@given(st.integers(0, 0xFFFF), messages)
@settings(max_examples=400, deadline=None)
def test_every_message_survives_encode_then_decode(seq: int, message: c.Command | c.Reply) -> None:
    wire = codec.encode(seq, message)
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert codec.decode(wire) == (seq, message)


@pytest.mark.parametrize("profile", PROFILES.values(), ids=list(PROFILES))
def test_identify_reply_carries_every_profile_field(profile: Profile) -> None:
    reply = c.IdentifyReply("devicesim", "1.2", "faithful", profile, 0xFFFFFFFF, 12)
    (_, decoded) = codec.decode(codec.encode(0, reply))
    assert isinstance(decoded, c.IdentifyReply)
    assert decoded.profile == profile
    assert (decoded.session, decoded.generation) == (0xFFFFFFFF, 12)


def test_reply_opcode_is_command_opcode_or_0x80() -> None:
    for op, kind in codec.REPLY_TYPES.items():
        reply = c.Ack(command=c.Opcode(op)) if kind is c.Ack else None
        if reply is not None:
            assert cobs.decode(codec.encode(1, reply)[1:-1])[2] == op | 0x80
    assert cobs.decode(codec.encode(1, c.CommitReply(5))[1:-1])[2] == 0xC0
    assert cobs.decode(codec.encode(1, c.ErrorReply(c.ErrorCode.INTERNAL, ""))[1:-1])[2] == 0xFF


def test_ack_command_fills_in_from_reply_to_and_ignores_equality() -> None:
    wire = codec.encode(9, c.Ack(), reply_to=c.Opcode.SET_ALU)
    seq, ack = codec.decode(wire)
    assert (seq, ack) == (9, c.Ack())
    assert isinstance(ack, c.Ack) and ack.command == c.Opcode.SET_ALU


@pytest.mark.parametrize("reply_to", [None, c.Opcode.COMMIT, c.Opcode.ERROR, 0x66])
def test_ack_without_an_acknowledged_command_is_refused(reply_to: int | None) -> None:
    with pytest.raises(EncodeError):
        codec.encode(1, c.Ack(), reply_to=reply_to)


@pytest.mark.parametrize(
    "build",
    [
        lambda: c.Reset(70000, 1),
        lambda: c.LoadBank(256, 0, b""),
        lambda: c.ReadBank(0, -1, 0),
        lambda: c.SetAlu(0, c.AluOp.ADD, 16),
        lambda: c.LoadLut(c.LutKind.INPUT, 0, 0, 0, b"\x01"),
        lambda: c.SetDisplay(c.DisplayMode.BANKS, 0, (1, 2)),  # type: ignore[arg-type]
    ],
)
def test_illegal_commands_raise_encode_error_when_built(build: object) -> None:
    with pytest.raises(EncodeError):
        build()  # type: ignore[operator]


@pytest.mark.parametrize(
    "message",
    [
        c.CommitReply(1 << 32),
        c.ErrorReply(c.ErrorCode.BAD_STATE, "x" * 70000),
        c.IdentifyReply("d", "v", "fast", "not a profile", 1, 0),  # type: ignore[arg-type]
        c.LoadBank(0, 0, "text"),  # type: ignore[arg-type]
    ],
)
def test_unencodable_messages_raise_encode_error(message: c.Command | c.Reply) -> None:
    with pytest.raises(EncodeError):
        codec.encode(1, message)


@pytest.mark.parametrize(
    "build",
    [
        lambda: c.StatusReply(-1, 0, False, False, 0, 0, 0),
        lambda: c.StatusReply(0, 0, False, False, 0, 1 << 32, 0),
        lambda: c.StatusReply(0, 0, False, False, 0, 0, -1),
        lambda: c.IdentifyReply("d", "v", "fast", PROFILES["gmr270"], 0, 0),  # no session 0
        lambda: c.IdentifyReply("d", "v", "fast", PROFILES["gmr270"], 1, 1 << 32),
    ],
)
def test_illegal_replies_raise_encode_error_when_built(build: object) -> None:
    with pytest.raises(EncodeError):
        build()  # type: ignore[operator]


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF), messages)
@settings(max_examples=200, deadline=None)
def test_a_command_carries_its_session_and_a_reply_none(
    seq: int, session: int, message: c.Command | c.Reply
) -> None:
    if isinstance(message, c.Command):
        wire = codec.encode(seq, message, session=session)
        assert codec.decode_envelope(wire) == (seq, session, message)
        assert cobs.decode(wire[1:-1])[3:7] == struct.pack("<I", session)
    else:
        assert codec.decode_envelope(codec.encode(seq, message)) == (seq, None, message)
        if session:
            with pytest.raises(EncodeError):
                codec.encode(seq, message, session=session)


def test_session_must_be_a_u32() -> None:
    with pytest.raises(EncodeError):
        codec.encode(1, c.Status(), session=1 << 32)


def test_a_command_frame_too_short_for_its_session_is_a_framing_error() -> None:
    raw = struct.pack("<HB", 5, 0x03) + b"\x01\x02"  # STATUS with half a session
    wire = b"\x00" + cobs.encode(raw + struct.pack("<I", crc32(raw))) + b"\x00"
    with pytest.raises(FramingError):
        codec.decode(wire)


def test_bad_seq_and_payload_limit() -> None:
    with pytest.raises(EncodeError):
        codec.encode(65536, c.Status())
    with pytest.raises(EncodeError):
        codec.encode(1, c.LoadBank(0, 0, bytes(100)), max_payload=104)
    assert codec.encode(1, c.LoadBank(0, 0, bytes(99)), max_payload=104)


def test_encode_error_is_a_protocol_error_not_a_decode_error() -> None:
    assert issubclass(EncodeError, ProtocolError) and not issubclass(EncodeError, DecodeError)


def _wire(seq: int, opcode: int, payload: bytes, session: int = 0) -> bytes:
    raw = struct.pack("<HB", seq, opcode)
    if not opcode & 0x80:
        raw += struct.pack("<I", session)
    raw += payload
    encoded: bytes = cobs.encode(raw + struct.pack("<I", crc32(raw)))
    return b"\x00" + encoded + b"\x00"


@pytest.mark.parametrize(
    ("opcode", "payload", "error"),
    [
        (0x7F, b"", UnknownOpcodeError),  # ERROR is not a command
        (0x04, b"", UnknownOpcodeError),
        (0x85, b"", UnknownOpcodeError),
        (0x02, b"\x00\x00\x00", PayloadError),  # RESET one byte short
        (0x02, b"\x00" * 5, PayloadError),
        (0x31, b"\x00\x00\x10", PayloadError),  # shift 16
        (0x31, b"\x00\x07\x00", PayloadError),  # no AluOp 7
        (0x30, b"\x00\x00\x09\x00\x00", PayloadError),  # no Source 9
        (0x20, b"\x00\x00\x00\x00\x00\x00\x00\x01", PayloadError),  # odd int16 data
        (0x10, b"\x00\x00\x00", PayloadError),  # LOAD_BANK head short
        (0x83, b"\x00" * 8 + b"\x04" + b"\x00" * 12, PayloadError),  # unknown status flag
        (0x83, b"\x00" * 13, PayloadError),  # status without session and generation
        (0xFF, b"\x63\x00\x00", PayloadError),  # no ErrorCode 99
        (0xFF, b"\x01\x05\x00ab", PayloadError),  # message shorter than its length
        (0xFF, b"\x01\x02\x00\xff\xfe", PayloadError),  # not UTF-8
        (
            0x81,
            b"\x01" + b"\x00" * 7 + b"\x00\x00" * 4 + b"\x03" + b"\x00" * 12,
            PayloadError,
        ),  # 3 profile fields
        (0x81, b"\x00" * 8 + b"\x00\x00" * 4 + b"\x10" + b"\x00" * 64, PayloadError),  # session 0
        (0xC0, b"\x01\x00\x00\x00\x00", PayloadError),  # trailing byte
    ],
)
def test_bad_payloads_are_typed_and_carry_seq(
    opcode: int, payload: bytes, error: type[DecodeError]
) -> None:
    with pytest.raises(error) as info:
        codec.decode(_wire(0x1234, opcode, payload))
    assert info.value.seq == 0x1234
    assert info.value.opcode == opcode


def test_decode_wants_exactly_one_frame() -> None:
    one = codec.encode(1, c.Status())
    with pytest.raises(FramingError):
        codec.decode(one + one)
    with pytest.raises(FramingError):
        codec.decode(one[:-1])
    with pytest.raises(FramingError):
        codec.decode(b"")
    assert codec.decode(one[1:]) == (1, c.Status())  # the leading delimiter is optional


def test_is_reply_to() -> None:
    assert codec.is_reply_to(c.Commit(), c.CommitReply(3))
    assert codec.is_reply_to(c.Commit(), c.ErrorReply(c.ErrorCode.BAD_STATE, ""))
    assert not codec.is_reply_to(c.Commit(), c.PassReply(3))
    assert codec.is_reply_to(c.Reset(), c.Ack(command=c.Opcode.RESET))
    assert not codec.is_reply_to(c.Reset(), c.Ack(command=c.Opcode.LOAD_BANK))


def test_max_data_fills_the_payload_exactly() -> None:
    n = codec.max_data(c.LoadBank, 65536)
    opcode, parts = codec.encode_payload(c.LoadBank(0, 0, bytes(n)))
    assert sum(map(len, parts)) == 65536
    n = codec.max_data(c.FrameData, 65536)
    _, parts = codec.encode_payload(c.FrameData(0, 0, bytes(n)))
    assert sum(map(len, parts)) == 65536


@given(st.binary(max_size=400))
@settings(max_examples=300, deadline=None)
def test_random_frames_with_good_crc_raise_only_decode_errors(body: bytes) -> None:
    # Random opcode and payload with a valid CRC exercise the payload parsers.
    try:
        codec.decode(_wire(1, body[0] if body else 0, body[1:]))
    except DecodeError:
        pass


@given(st.binary(max_size=400))
@settings(max_examples=200, deadline=None)
def test_random_wire_bytes_raise_only_decode_errors(noise: bytes) -> None:
    try:
        codec.decode(noise)
    except DecodeError:
        pass


def test_large_load_bank_round_trip() -> None:
    data = os.urandom(65531)
    message = c.LoadBank(2, 65531 * 3, data)
    assert codec.decode(codec.encode(7, message)) == (7, message)
