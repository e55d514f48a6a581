"""Connection: events in the style of h11, roles, retransmission record, and that no
received bytes ever make it raise."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import codec
from protocol import commands as c
from protocol.connection import NEED_DATA, Connection, Duplicate, Event, Received, Rejected
from protocol.errors import (
    CrcError,
    DecodeError,
    EncodeError,
    FramingError,
    PayloadError,
    UnknownOpcodeError,
)

from .strategies import commands, replies


def _events(conn: Connection) -> list[Event]:
    out: list[Event] = []
    while (event := conn.next_event()) is not NEED_DATA:
        assert not isinstance(event, type(NEED_DATA))
        out.append(event)
    return out


def test_need_data_until_a_frame_is_complete() -> None:
    wire = Connection("host").send(5, c.Reset(64, 32))
    device = Connection("device")
    assert device.next_event() is NEED_DATA
    for byte in wire[:-1]:
        device.receive_data(bytes([byte]))
        assert device.next_event() is NEED_DATA
    device.receive_data(wire[-1:])
    assert device.next_event() == Received(5, c.Reset(64, 32))
    assert device.next_event() is NEED_DATA
    assert repr(NEED_DATA) == "NEED_DATA"


@given(st.lists(st.tuples(st.integers(0, 0xFFFF), commands), max_size=6), st.data())
@settings(max_examples=100, deadline=None)
def test_commands_reach_the_device_whole_split_or_bytewise(
    sent: list[tuple[int, c.Command]], data: st.DataObject
) -> None:
    host = Connection("host")
    stream = b"".join(host.send(seq, cmd) for seq, cmd in sent)
    step = data.draw(st.sampled_from([1, 7, len(stream) // 2 + 1, len(stream) + 1]))
    device = Connection("device")
    got: list[Event] = []
    for i in range(0, len(stream), step):
        device.receive_data(stream[i : i + step])
        got += _events(device)
    # nothing was answered, so nothing can be a retransmission: every frame is delivered
    assert all(isinstance(e, Received) for e in got)
    assert [(e.seq, e.message) for e in got] == sent


@given(st.integers(0, 0xFFFF), replies)
@settings(max_examples=100, deadline=None)
def test_replies_reach_the_host(seq: int, reply: c.Reply) -> None:
    device = Connection("device")
    host = Connection("host")
    host.receive_data(device.send(seq, reply))
    assert _events(host) == [Received(seq, reply)]


def test_wrong_direction_is_rejected_or_refused() -> None:
    host, device = Connection("host"), Connection("device")
    with pytest.raises(EncodeError):
        host.send(1, c.Ack(command=c.Opcode.RESET))
    with pytest.raises(EncodeError):
        device.send(1, c.Status())
    device.receive_data(codec.encode(3, c.CommitReply(1)))
    host.receive_data(codec.encode(4, c.Commit()))
    for conn, seq in ((device, 3), (host, 4)):
        (event,) = _events(conn)
        assert isinstance(event, Rejected) and isinstance(event.error, UnknownOpcodeError)
        assert event.seq == seq


def test_damaged_frames_are_rejected_silently() -> None:
    device = Connection("device")
    good = codec.encode(8, c.Status())
    bad_crc = bytearray(good)
    bad_crc[4] = 0x55 if bad_crc[4] != 0x55 else 0x56  # a CRC byte; COBS stays valid
    device.receive_data(bytes(bad_crc) + b"\x00\x03\x01\x00" + good)
    events = _events(device)
    kinds = [type(e.error) if isinstance(e, Rejected) else type(e) for e in events]
    assert kinds == [CrcError, FramingError, Received]
    # Nothing of a frame with a bad CRC is trusted, so a device must not answer it.
    assert [e.error_code for e in events if isinstance(e, Rejected)] == [None, None]
    assert [e.seq for e in events if isinstance(e, Rejected)] == [None, None]
    assert device.frames_rejected == 2


def test_payload_and_opcode_errors_map_to_error_codes() -> None:
    from cobs import cobs

    from protocol.crc import crc32

    def frame(seq: int, opcode: int, payload: bytes) -> bytes:
        raw = bytes([seq & 0xFF, seq >> 8, opcode]) + payload
        return b"\x00" + cobs.encode(raw + crc32(raw).to_bytes(4, "little")) + b"\x00"

    device = Connection("device")
    device.receive_data(frame(10, 0x31, b"\x00\x07\x00") + frame(11, 0x66, b""))
    first, second = _events(device)
    assert isinstance(first, Rejected) and isinstance(first.error, PayloadError)
    assert (first.seq, first.error_code) == (10, c.ErrorCode.BAD_PAYLOAD)
    assert isinstance(second, Rejected) and second.error_code == c.ErrorCode.UNKNOWN_OPCODE
    reply = device.send(10, c.ErrorReply(first.error_code, str(first.error)))
    assert codec.decode(reply)[0] == 10


def test_device_fills_in_ack_opcode_and_answers_retransmissions_from_record() -> None:
    host, device = Connection("host"), Connection("device")
    command = host.send(40, c.TriggerPass(1))
    device.receive_data(command)
    assert _events(device) == [Received(40, c.TriggerPass(1))]
    reply = device.send(40, c.PassReply(77))
    device.receive_data(command)  # the host timed out and resent the same frame
    (event,) = _events(device)
    assert isinstance(event, Duplicate) and event.reply == reply and event.seq == 40
    assert device.duplicates == 1

    device.receive_data(host.send(40, c.TriggerPass(0)))  # same seq, other command: new
    assert _events(device) == [Received(40, c.TriggerPass(0))]
    ack_cmd = host.send(41, c.SetAlu(0, c.AluOp.SUB))
    device.receive_data(ack_cmd)
    _events(device)
    _, ack = codec.decode(device.send(41, c.Ack()))
    assert isinstance(ack, c.Ack) and ack.command == c.Opcode.SET_ALU


def test_identify_is_never_a_duplicate_and_clears_the_record() -> None:
    host, device = Connection("host"), Connection("device")
    commit = host.send(1, c.Commit())
    device.receive_data(commit)
    _events(device)
    device.send(1, c.CommitReply(3))
    identify = host.send(2, c.Identify())
    for _ in range(2):
        device.receive_data(identify)
        assert _events(device) == [Received(2, c.Identify())]
    device.receive_data(commit)  # a new session re-using seq 1: executed again
    assert _events(device) == [Received(1, c.Commit())]


def test_history_is_bounded() -> None:
    host, device = Connection("host"), Connection("device", history=4)
    frames = [host.send(seq, c.BankChecksum(seq)) for seq in range(6)]
    for seq, wire in enumerate(frames):
        device.receive_data(wire)
        _events(device)
        device.send(seq, c.ChecksumReply(seq))
    device.receive_data(frames[0] + frames[5])
    first, last = _events(device)
    assert isinstance(first, Received) and isinstance(last, Duplicate)


def test_max_payload_is_enforced_both_ways() -> None:
    host, device = Connection("host", max_payload=100), Connection("device", max_payload=100)
    with pytest.raises(EncodeError):
        host.send(1, c.LoadBank(0, 0, bytes(96)))
    device.receive_data(codec.encode(1, c.LoadBank(0, 0, os.urandom(96))))
    (event,) = _events(device)
    assert isinstance(event, Rejected) and isinstance(event.error, FramingError | PayloadError)
    big = Connection("device", max_payload=1000)  # enough COBS slack to reach the CRC check
    big.receive_data(codec.encode(1, c.LoadBank(0, 0, bytes(996))))
    (event,) = _events(big)
    assert isinstance(event.error, PayloadError) and event.error_code == c.ErrorCode.BAD_PAYLOAD
    device.max_payload = 200
    device.receive_data(codec.encode(2, c.LoadBank(0, 0, bytes(96))))
    assert isinstance(_events(device)[0], Received)


def test_statistics_count_bytes_and_frames() -> None:
    host, device = Connection("host"), Connection("device")
    wire = host.send(1, c.Status())
    device.receive_data(wire + b"\x01\x02\x00")
    _events(device)
    assert (host.bytes_sent, host.frames_sent) == (len(wire), 1)
    assert (device.bytes_received, device.frames_received, device.frames_rejected) == (
        len(wire) + 3, 1, 1)


@pytest.mark.parametrize("role", ["host", "device"])
@given(noise=st.lists(st.binary(max_size=300), max_size=10))
@settings(max_examples=150, deadline=None)
def test_random_bytes_only_give_rejected_events(role: str, noise: list[bytes]) -> None:
    conn = Connection(role, max_payload=256)  # type: ignore[arg-type]
    for chunk in noise:
        conn.receive_data(chunk)
        for event in _events(conn):
            assert isinstance(event, Rejected | Received | Duplicate)
            if isinstance(event, Rejected):
                assert isinstance(event.error, DecodeError)


def test_bad_role() -> None:
    with pytest.raises(ValueError):
        Connection("printer")  # type: ignore[arg-type]
