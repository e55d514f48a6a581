"""The endpoint: bytes in, replies out, the device in between - in both timings."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devicesim.core import Device
from devicesim.endpoint import HISTORY, Endpoint, Timing
from protocol import commands as c
from protocol.codec import encode
from protocol.connection import NEED_DATA, Connection, Received
from protocol.profile import Profile, get_profile

from ..integration.programs import (
    bank_load,
    increment_pass,
    output_lut,
    random_program,
    run_reference,
)

PROFILE = get_profile("gmr270").with_size(16, 8)


class Host:
    """The host's half, in-process: numbered commands in, decoded replies out."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.conn = Connection("host")
        self.seq = 0

    def wire(self, command: c.Command, seq: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        return self.conn.send(seq, command)

    def decode(self, data: bytes) -> list[tuple[int, c.Reply]]:
        self.conn.receive_data(data)
        out = []
        while (event := self.conn.next_event()) is not NEED_DATA:
            assert isinstance(event, Received), event
            assert isinstance(event.message, c.Reply)
            out.append((event.seq, event.message))
        return out

    def feed(self, data: bytes) -> list[tuple[int, c.Reply]]:
        return self.decode(self.endpoint.receive(data))

    def call(self, command: c.Command) -> c.Reply:
        """Send one command; in faithful timing, let the clock tick until it is answered."""
        replies = self.feed(self.wire(command))
        for _ in range(4):
            if replies:
                break
            replies = self.decode(self.endpoint.vblank())
        assert len(replies) == 1, replies
        seq, reply = replies[0]
        assert seq == self.seq
        return reply

    def run(self, program: list[c.Command]) -> None:
        for command in program:
            reply = self.call(command)
            assert not isinstance(reply, c.ErrorReply), (command, reply)

    def bank(self, bank: int, profile: Profile = PROFILE) -> bytes:
        reply = self.call(c.ReadBank(bank, 0, profile.width * profile.height))
        assert isinstance(reply, c.BankData)
        return reply.data

    def frame(self, profile: Profile = PROFILE) -> bytes:
        reply = self.call(c.ReadFrame(0, profile.width * profile.height * 3))
        assert isinstance(reply, c.FrameData)
        return reply.data


@pytest.fixture(params=["fast", "faithful"])
def timing(request: pytest.FixtureRequest) -> Timing:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture
def device() -> Iterator[Device]:
    with Device(PROFILE) as dev:
        yield dev


@pytest.fixture
def host(device: Device, timing: Timing) -> Host:
    return Host(Endpoint(device, timing))


def test_identify_reports_profile_and_timing(host: Host, timing: Timing) -> None:
    reply = host.call(c.Identify())
    assert isinstance(reply, c.IdentifyReply)
    assert reply.profile == PROFILE
    assert reply.timing == timing


def test_bank_round_trip_whole_and_byte_by_byte(device: Device, timing: Timing) -> None:
    data = bytes(range(128))
    whole, split = Host(Endpoint(device, timing)), Host(Endpoint(Device(PROFILE), timing))
    try:
        stream = whole.wire(c.LoadBank(3, 0, data)) + whole.wire(c.ReadBank(3, 0, 128))
        got_whole = whole.feed(stream)
        got_split = [r for i in range(len(stream)) for r in split.feed(stream[i:i + 1])]
    finally:
        split.endpoint.device.close()
    assert got_whole == got_split
    assert got_whole[1][1] == c.BankData(3, 0, data)


def test_device_fault_becomes_error_reply_and_counts(host: Host) -> None:
    reply = host.call(c.ReadBank(99, 0, 1))
    assert isinstance(reply, c.ErrorReply)
    assert reply.code == c.ErrorCode.OUT_OF_RANGE
    status = host.call(c.Status())
    assert isinstance(status, c.StatusReply) and status.errors == 1


def test_damaged_frames_are_dropped_silently_then_the_line_recovers(host: Host) -> None:
    good = host.wire(c.BankChecksum(0))
    flipped = bytearray(good)
    flipped[3] ^= 0x40  # CRC now wrong
    noise = b"\x00\x17\xff\x42garbage\x00\x00"
    assert host.feed(noise + bytes(flipped)) == []
    assert host.endpoint.rejected >= 2
    reply = host.call(c.BankChecksum(0))
    assert isinstance(reply, c.ChecksumReply)


def test_unknown_opcode_with_good_crc_is_answered(host: Host) -> None:
    from protocol.framing import encode_frame

    replies = host.feed(encode_frame(77, 0x6E))
    assert replies == [(77, c.ErrorReply(c.ErrorCode.UNKNOWN_OPCODE, replies[0][1].message))]
    status = host.call(c.Status())  # one bad frame is one error, not rejected + refused
    assert isinstance(status, c.StatusReply) and status.errors == 1


def test_reply_longer_than_a_frame_is_refused(host: Host) -> None:
    reply = host.call(c.ReadFrame(0, PROFILE.max_payload))
    assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.OUT_OF_RANGE
    reply = host.call(c.ReadFrame(1, PROFILE.width * PROFILE.height * 3))
    assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.OUT_OF_RANGE


def test_duplicate_pass_with_writeback_runs_once(host: Host) -> None:
    start = np.arange(PROFILE.width * PROFILE.height) % 256
    host.run([bank_load(0, start), *increment_pass(PROFILE)])
    frame = host.wire(c.TriggerPass(0))
    first = host.feed(frame)
    first += host.decode(host.endpoint.vblank()) + host.decode(host.endpoint.vblank())
    second = host.feed(frame)  # the retry: same bytes, same sequence number
    assert len(first) == 1 and second == first
    assert host.bank(0) == ((start + 1) % 256).astype(np.uint8).tobytes()
    host.call(c.TriggerPass(0))  # a new sequence number does run again
    assert host.bank(0) == ((start + 2) % 256).astype(np.uint8).tobytes()


def test_retry_of_a_held_pass_is_not_queued_twice(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    host.run(increment_pass(PROFILE))
    frame = host.wire(c.TriggerPass(0))
    assert host.feed(frame) == [] and host.feed(frame) == []  # still waiting
    replies = []
    for _ in range(4):
        replies += host.decode(host.endpoint.vblank())
    assert len(replies) == 1
    assert host.bank(0) == bytes([1]) * (PROFILE.width * PROFILE.height)


def test_identify_starts_a_new_session(host: Host) -> None:
    host.run(increment_pass(PROFILE))
    old = host.wire(c.TriggerPass(0), seq=500)
    host.feed(old)
    host.decode(host.endpoint.vblank() + host.endpoint.vblank())
    host.call(c.Identify())  # a new host: its seq 500 is a new command
    host.feed(old)
    host.decode(host.endpoint.vblank() + host.endpoint.vblank())
    assert host.bank(0) == bytes([2]) * (PROFILE.width * PROFILE.height)


def test_history_is_bounded_but_covers_recent_commands(host: Host) -> None:
    assert HISTORY >= 64
    for _ in range(HISTORY + 10):
        host.call(c.Status())
    assert len(host.endpoint.connection._history) <= HISTORY


def test_faithful_commit_waits_for_the_blank(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    replies = host.feed(host.wire(output_lut([9], 0, 0, offset=4096)) + host.wire(c.Commit()))
    assert [type(r) for _, r in replies] == [c.Ack, c.CommitReply]
    shows_at = replies[1][1].frame  # type: ignore[union-attr]
    status = host.call(c.Status())
    assert isinstance(status, c.StatusReply) and status.committing
    assert device.frame()[0, 0, 0] == 0  # not yet
    # READ_FRAME while the commit waits is held, and so is everything behind it
    held = host.feed(host.wire(c.ReadFrame(0, 3)) + host.wire(c.Status()))
    assert held == []
    replies = host.decode(host.endpoint.vblank())
    assert [s for s, _ in replies] == [host.seq - 1, host.seq]  # in order
    frame_data = replies[0][1]
    assert isinstance(frame_data, c.FrameData)
    assert frame_data.data[0] == 9 and frame_data.frame == shows_at


def test_faithful_pass_costs_a_frame(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    host.run(increment_pass(PROFILE))
    assert host.feed(host.wire(c.TriggerPass(0))) == []
    assert host.decode(host.endpoint.vblank()) == []  # starts at this blank
    ((_, reply),) = host.decode(host.endpoint.vblank())  # done at the next one
    assert isinstance(reply, c.PassReply) and reply.frame == device.frame_number - 1


def test_fast_timing_needs_no_clock(device: Device) -> None:
    host = Host(Endpoint(device, "fast"))
    replies = host.feed(b"".join(host.wire(cmd) for cmd in [
        *increment_pass(PROFILE), c.TriggerPass(0), c.ReadBank(0, 0, 4)]))
    assert len(replies) == len(increment_pass(PROFILE)) + 2
    assert replies[-1][1] == c.BankData(0, 0, bytes([1, 1, 1, 1]))


def test_unexpected_device_exception_is_an_internal_error(
    host: Host, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(host.endpoint.device, "load_bank", broken)
    reply = host.call(c.LoadBank(0, 0, b"\x01"))
    assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.INTERNAL
    assert "boom" in host.endpoint.internal_errors[0]
    assert isinstance(host.call(c.Status()), c.StatusReply)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_both_timings_give_the_reference_bytes(seed: int) -> None:
    """A random program through the endpoint, in either timing, leaves exactly the banks
    and the frame that the device left when run directly."""
    rng = np.random.default_rng(seed)
    program = random_program(rng, PROFILE, steps=16)
    with Device(PROFILE) as ref:
        run_reference(ref, program)
        expected_banks = [ref.read_bank(b, 0, PROFILE.width * PROFILE.height) for b in range(4)]
        expected_frame = ref.frame().tobytes()
    for timing in ("fast", "faithful"):
        with Device(PROFILE) as dev:
            host = Host(Endpoint(dev, timing))  # type: ignore[arg-type]
            host.run(program)
            assert [host.bank(b) for b in range(4)] == expected_banks, timing
            assert host.frame() == expected_frame, timing


@settings(max_examples=60, deadline=None)
@given(noise=st.binary(max_size=600), timing=st.sampled_from(["fast", "faithful"]))
def test_line_noise_never_breaks_the_endpoint(noise: bytes, timing: Timing) -> None:
    """Whatever arrives, the endpoint raises nothing, answers only frames whose CRC held,
    and the next good command after a delimiter is answered."""
    with Device(PROFILE) as dev:
        host = Host(Endpoint(dev, timing))
        for _, reply in host.feed(noise) + host.decode(host.endpoint.vblank()):
            assert isinstance(reply, c.ErrorReply)  # random bytes are no valid command
        reply = host.call(c.BankChecksum(0))
        assert isinstance(reply, c.ChecksumReply)
        assert not host.endpoint.internal_errors


def test_encode_matches_connection_encoding() -> None:
    """The host helper's wire bytes are the codec's (the tests speak the real protocol)."""
    conn = Connection("host")
    assert conn.send(5, c.Status()) == encode(5, c.Status())
