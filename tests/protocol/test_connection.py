"""Connection: events in the style of h11, roles, retransmission record, and that no
received bytes ever make it raise."""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import codec
from protocol import commands as c
from protocol.connection import (
    NEED_DATA,
    Connection,
    Duplicate,
    Event,
    NeedData,
    Received,
    Rejected,
)
from protocol.errors import (
    CrcError,
    DecodeError,
    EncodeError,
    FramingError,
    PayloadError,
    StaleSessionError,
    UnknownOpcodeError,
)
from protocol.profile import PROFILES

from .strategies import commands, replies


def _events(conn: Connection) -> list[Event]:
    out: list[Event] = []
    while not isinstance(event := conn.next_event(), NeedData):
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


@given(
    st.lists(
        st.tuples(st.integers(0, 0xFFFF), commands.filter(lambda m: not isinstance(m, c.Identify))),
        max_size=6,
        unique_by=lambda sent: sent[0],
    ),
    st.data(),
)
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
    assert [(e.seq, e.message) for e in got if isinstance(e, Received)] == sent
    assert len(got) == len(sent)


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
        raw = bytes([seq & 0xFF, seq >> 8, opcode]) + bytes(4) + payload  # session 0
        encoded: bytes = cobs.encode(raw + crc32(raw).to_bytes(4, "little"))
        return b"\x00" + encoded + b"\x00"

    device = Connection("device")
    device.receive_data(frame(10, 0x31, b"\x00\x07\x00") + frame(11, 0x66, b""))
    first, second = _events(device)
    assert isinstance(first, Rejected) and isinstance(first.error, PayloadError)
    assert (first.seq, first.error_code) == (10, c.ErrorCode.BAD_PAYLOAD)
    assert isinstance(second, Rejected) and second.error_code == c.ErrorCode.UNKNOWN_OPCODE
    reply = device.answer(first, c.ErrorReply(c.ErrorCode.BAD_PAYLOAD, str(first.error)))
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


def _tokens(*values: int) -> Callable[[], int]:
    return iter(values).__next__


def _identify(host: Connection, device: Connection, seq: int) -> int:
    """One IDENTIFY exchange; returns the new session token."""
    device.receive_data(host.send(seq, c.Identify()))
    (event,) = _events(device)
    assert isinstance(event, Received) and event.session == device.session
    assert device.session is not None
    host.receive_data(
        device.answer(
            event, c.IdentifyReply("d", "1", "fast", PROFILES["gmr270"], device.session, 0)
        )
    )
    (reply,) = _events(host)
    assert isinstance(reply, Received) and host.session == device.session
    return device.session


def test_identify_is_never_a_duplicate_and_clears_the_record() -> None:
    host, device = Connection("host"), Connection("device", new_session=_tokens(7, 8, 9))
    commit = host.send(1, c.Commit())
    device.receive_data(commit)
    _events(device)
    device.send(1, c.CommitReply(3))
    identify = host.send(2, c.Identify())
    for token in (7, 8):
        device.receive_data(identify)
        assert _events(device) == [Received(2, c.Identify(), session=token)]
    assert device.recorded == 0
    host.session = 8  # as if it had read the second reply
    device.receive_data(host.send(1, c.Commit()))  # a new session re-using seq 1: runs
    assert _events(device) == [Received(1, c.Commit(), session=8)]


def test_host_learns_the_token_and_stamps_it_on_every_later_command() -> None:
    host, device = Connection("host"), Connection("device", new_session=_tokens(0xC0FFEE01))
    assert host.session is None and device.session is None
    assert codec.decode_envelope(host.send(1, c.Status()))[1] == 0
    assert _identify(host, device, 2) == 0xC0FFEE01
    for seq, command in enumerate([c.Status(), c.TriggerPass(0), c.Identify()], 3):
        assert codec.decode_envelope(host.send(seq, command))[1] == 0xC0FFEE01
    host.session = None  # forgotten, e.g. on reconnect
    assert codec.decode_envelope(host.send(9, c.Status()))[1] == 0
    with pytest.raises(ValueError):
        host.session = 0


def test_a_stale_command_is_refused_before_the_record_and_never_recorded() -> None:
    host = Connection("host")
    device = Connection("device", new_session=_tokens(11, 12))
    _identify(host, device, 1)
    wire = host.send(40, c.TriggerPass(1))  # runs under session 11 and is answered
    device.receive_data(wire)
    (event,) = _events(device)
    assert isinstance(event, Received) and event.session == 11
    device.answer(event, c.PassReply(5))
    other = Connection("host")
    _identify(other, device, 1)  # another host: session 12 now
    rejected_before, recorded_before = device.frames_rejected, device.recorded
    device.receive_data(wire)  # the first host's retry: stale, not a duplicate
    (stale,) = _events(device)
    assert isinstance(stale, Rejected) and isinstance(stale.error, StaleSessionError)
    assert stale.error_code == c.ErrorCode.STALE_SESSION and stale.seq == 40
    assert stale.error.session == 11
    assert device.frames_rejected == rejected_before + 1 and device.duplicates == 0
    device.answer(stale, c.ErrorReply(c.ErrorCode.STALE_SESSION, str(stale.error)))
    assert device.recorded == recorded_before and device.in_flight == 0
    device.receive_data(Connection("host").send(41, c.Status()))  # 0 is stale too now
    (zero,) = _events(device)
    assert isinstance(zero, Rejected) and zero.error_code == c.ErrorCode.STALE_SESSION


def test_session_zero_is_accepted_until_the_first_identify() -> None:
    device = Connection("device")
    device.receive_data(Connection("host").send(1, c.Status()))
    assert _events(device) == [Received(1, c.Status())]


def test_new_tokens_are_never_zero_nor_the_current_one() -> None:
    host, device = Connection("host"), Connection("device", new_session=_tokens(5, 0, 5, 6))
    assert _identify(host, device, 1) == 5
    assert _identify(host, device, 2) == 6  # 0 and a repeat of 5 are drawn again


def test_record_is_keyed_by_seq_and_crc() -> None:
    """SPEC 2.4: frame X, then Y with the same seq, then X again: X is a retransmission."""
    host, device = Connection("host"), Connection("device")
    x, y = host.send(3, c.TriggerPass(0)), host.send(3, c.TriggerPass(1))
    replies = []
    for wire, reply in ((x, c.PassReply(10)), (y, c.PassReply(11))):
        device.receive_data(wire)
        (event,) = _events(device)
        assert isinstance(event, Received)
        replies.append(device.answer(event, reply))
    device.receive_data(x + y)
    again = _events(device)
    assert [type(e) for e in again] == [Duplicate, Duplicate]
    assert [e.reply for e in again if isinstance(e, Duplicate)] == replies


def test_two_commands_in_flight_under_one_seq_are_answered_each_in_order() -> None:
    host, device = Connection("host"), Connection("device")
    x, y = host.send(3, c.TriggerPass(0)), host.send(3, c.SetAlu(0, c.AluOp.SUB))
    device.receive_data(x + y + x)  # both open; the repeat of X is dropped
    first, second = _events(device)
    assert device.duplicates == 1 and device.in_flight == 2
    assert isinstance(first, Received) and isinstance(second, Received)
    wire_x = device.answer(first, c.PassReply(4))
    wire_y = device.answer(second, c.Ack())  # the Ack gets SET_ALU's opcode, not the pass's
    assert codec.decode(wire_y) == (3, c.Ack(command=c.Opcode.SET_ALU))
    device.receive_data(y + x)
    assert [e.reply for e in _events(device) if isinstance(e, Duplicate)] == [wire_y, wire_x]


def test_answering_a_rejected_frame_leaves_an_open_command_with_its_seq() -> None:
    host, device = Connection("host"), Connection("device")
    device.receive_data(host.send(6, c.TriggerPass(0)) + codec.encode(6, c.PassReply(1)))
    opened, wrong_way = _events(device)
    assert isinstance(opened, Received) and isinstance(wrong_way, Rejected)
    device.answer(wrong_way, c.ErrorReply(c.ErrorCode.UNKNOWN_OPCODE, "a reply"))
    assert device.in_flight == 1 and device.recorded == 0
    wire = device.answer(opened, c.PassReply(9))
    device.receive_data(host.send(6, c.TriggerPass(0)))
    assert [e.reply for e in _events(device) if isinstance(e, Duplicate)] == [wire]


def test_backlog_counts_frames_not_yet_taken() -> None:
    host, device = Connection("host"), Connection("device")
    wires = [host.send(seq, c.Status()) for seq in range(3)]
    device.receive_data(b"".join(wires))
    assert device.backlog == sum(len(w) - 2 for w in wires)
    device.next_event()
    assert device.backlog == sum(len(w) - 2 for w in wires[1:])
    _events(device)
    assert device.backlog == 0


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
    assert isinstance(event, Rejected) and isinstance(event.error, PayloadError)
    assert event.error_code == c.ErrorCode.BAD_PAYLOAD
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
        len(wire) + 3,
        1,
        1,
    )


@pytest.mark.parametrize("role", ["host", "device"])
@given(noise=st.lists(st.binary(max_size=300), max_size=10))
@settings(max_examples=150, deadline=None)
def test_random_bytes_only_give_rejected_events(role: str, noise: list[bytes]) -> None:
    conn = Connection(role, max_payload=256)  # type: ignore[arg-type]
    for chunk in noise:
        conn.receive_data(chunk)
        for event in _events(conn):  # a valid CRC by chance is a 2**-32 event
            assert isinstance(event, Rejected) and isinstance(event.error, DecodeError)
            assert event.error_code is None  # and so nothing is ever answered


def test_bad_role() -> None:
    with pytest.raises(ValueError):
        Connection("printer")  # type: ignore[arg-type]


@given(st.lists(commands, max_size=8), st.integers(1, 0xFFFFFFFF))
@settings(max_examples=100, deadline=None)
def test_every_command_reaches_the_device_in_session(sent: list[c.Command], token: int) -> None:
    """After IDENTIFY the host stamps the token it learnt on every command, whatever it is,
    and the device accepts each one under that session (IDENTIFY opens a new one)."""
    host = Connection("host")
    tokens = iter(range(token, token + 100))
    device = Connection("device", new_session=lambda: next(tokens) & 0xFFFFFFFF or 1)
    _identify(host, device, 0)
    for seq, command in enumerate(sent, 1):
        device.receive_data(host.send(seq, command))
        (event,) = _events(device)
        assert isinstance(event, Received) and event.message == command
        assert event.session == device.session
        if isinstance(command, c.Identify):  # the host learns the new token from the reply
            assert device.session is not None
            host.receive_data(
                device.answer(
                    event, c.IdentifyReply("d", "1", "fast", PROFILES["gmr270"], device.session, 0)
                )
            )
            _events(host)
        else:
            assert event.session == host.session
            device.answer(event, c.ErrorReply(c.ErrorCode.BAD_STATE, "not run"))
