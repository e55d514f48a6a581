"""The endpoint: bytes in, replies out, the device in between - in both timings."""

from __future__ import annotations

import zlib
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devicesim.core import Device
from devicesim.endpoint import HISTORY, MAX_HELD, Endpoint, Timing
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
        got_split = [r for i in range(len(stream)) for r in split.feed(stream[i : i + 1])]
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

    ((seq, reply),) = host.feed(encode_frame(77, 0x6E))
    assert seq == 77 and isinstance(reply, c.ErrorReply)
    assert reply.code == c.ErrorCode.UNKNOWN_OPCODE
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
    host.call(c.Identify())  # a new session: its seq 500 is a new command
    host.feed(host.wire(c.TriggerPass(0), seq=500))
    host.decode(host.endpoint.vblank() + host.endpoint.vblank())
    assert host.bank(0) == bytes([2]) * (PROFILE.width * PROFILE.height)


def test_history_is_bounded_but_covers_recent_commands(host: Host) -> None:
    assert HISTORY >= 64
    for _ in range(HISTORY + 10):
        host.call(c.Status())
    assert host.endpoint.connection.recorded <= HISTORY


def test_faithful_commit_waits_for_the_blank(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    replies = host.feed(host.wire(output_lut([9], 0, 0, offset=4096)) + host.wire(c.Commit()))
    assert [type(r) for _, r in replies] == [c.Ack, c.CommitReply]
    commit = replies[1][1]
    assert isinstance(commit, c.CommitReply)
    shows_at = commit.frame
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
    replies = host.feed(
        b"".join(
            host.wire(cmd)
            for cmd in [*increment_pass(PROFILE), c.TriggerPass(0), c.ReadBank(0, 0, 4)]
        )
    )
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
            host = Host(Endpoint(dev, timing))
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


# --------------------------------------------------------------------------- sessions


def _bank_bytes(device: Device, bank: int = 0) -> bytes:
    return device.read_bank(bank, 0, PROFILE.width * PROFILE.height)


def test_identify_reports_a_new_session_and_the_generation(host: Host) -> None:
    first = host.call(c.Identify())
    host.call(c.LoadBank(0, 0, b"\x01"))
    second = host.call(c.Identify())
    assert isinstance(first, c.IdentifyReply) and isinstance(second, c.IdentifyReply)
    assert first.session != second.session and 0 not in (first.session, second.session)
    assert (first.generation, second.generation) == (0, 1)
    status = host.call(c.Status())
    assert isinstance(status, c.StatusReply)
    assert (status.session, status.generation) == (second.session, 1)
    assert host.conn.session == second.session


def test_a_stale_session_is_refused_with_no_effect(device: Device, timing: Timing) -> None:
    """Host A's write-back pass, retried after host B identified, never runs again: not as
    a new command, not as a duplicate from the record."""
    endpoint = Endpoint(device, timing)
    a, b = Host(endpoint), Host(endpoint)
    a.call(c.Identify())
    a.run(increment_pass(PROFILE))
    retry = a.wire(c.TriggerPass(0))
    first = a.feed(retry) + a.decode(endpoint.vblank()) + a.decode(endpoint.vblank())
    assert isinstance(first[0][1], c.PassReply)
    b.call(c.Identify())
    before = (_bank_bytes(device), endpoint.generation, endpoint.errors)
    replies = a.feed(retry) + a.decode(endpoint.vblank()) + a.decode(endpoint.vblank())
    ((seq, reply),) = replies
    assert seq == a.seq and isinstance(reply, c.ErrorReply)
    assert reply.code == c.ErrorCode.STALE_SESSION
    assert (_bank_bytes(device), endpoint.generation) == before[:2]
    assert endpoint.errors == before[2] + 1
    for command in (c.Status(), c.LoadBank(1, 0, b"\x09"), c.Reset()):  # any command
        refused = a.call(command)
        assert isinstance(refused, c.ErrorReply)
        assert refused.code == c.ErrorCode.STALE_SESSION
    assert _bank_bytes(device, 1)[0] == 0 and endpoint.generation == before[1]
    assert isinstance(b.call(c.Status()), c.StatusReply)  # B's session is the current one


def test_generation_counts_state_changing_commands_only(host: Host) -> None:
    endpoint = host.endpoint
    host.call(c.Identify())
    changing = [
        c.Reset(),
        c.LoadBank(0, 0, b"\x01\x02"),
        c.LoadBank(0, 0, b""),
        output_lut([5], 0, 0, offset=4096),
        c.SetSelector(0, 1, c.Source.BANK, 1),
        c.SetAlu(0, c.AluOp.SUB, 1),
        c.SetRouting(0, c.Route.DISPLAY),
        c.SetDisplay(c.DisplayMode.LIVE, 0),
        c.Commit(),
        c.TriggerPass(1),
    ]
    reading = [c.Status(), c.ReadBank(0, 0, 2), c.BankChecksum(0), c.ReadFrame(0, 3), c.Identify()]
    refused = [
        c.LoadBank(99, 0, b"x"),
        c.SetAlu(5, c.AluOp.ADD),
        c.ReadBank(0, 0, 10**6),
        c.TriggerPass(7),
    ]
    for command in changing + reading + refused:
        before = endpoint.generation
        reply = host.call(command)
        assert isinstance(reply, c.ErrorReply) == (command in refused), (command, reply)
        assert endpoint.generation == before + c.changes_state(command) * (
            command not in refused
        ), command
    assert endpoint.generation == len(changing)
    assert all(c.changes_state(cmd) for cmd in changing)
    assert not any(c.changes_state(cmd) for cmd in reading)
    last = host.wire(c.SetAlu(0, c.AluOp.ADD))
    host.feed(last)
    host.feed(last)  # a retransmission answered from the record: no second step
    assert endpoint.generation == len(changing) + 1


def test_generation_wraps_at_2_to_the_32(host: Host) -> None:
    host.endpoint.generation = 2**32 - 1
    host.call(c.Commit())
    status = host.call(c.Status())
    assert isinstance(status, c.StatusReply) and status.generation == 0


def test_a_device_bug_in_a_state_changing_command_advances_the_generation(
    host: Host, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(host.endpoint.device, "set_alu", broken)
    reply = host.call(c.SetAlu(0, c.AluOp.ADD))
    assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.INTERNAL
    assert host.endpoint.generation == 1  # the host sees that something may have changed


# --------------------------------------------------------------------------- the record


def test_record_is_keyed_by_seq_and_crc(host: Host) -> None:
    """SPEC 2.4: a pass X, then Y under the same seq, then X again: X runs once."""
    host.run(increment_pass(PROFILE))
    x = host.wire(c.TriggerPass(0), seq=900)
    y = host.wire(c.BankChecksum(0), seq=900)
    first = []
    for wire in (x, y):
        first += host.feed(wire) + host.decode(host.endpoint.vblank())
        first += host.decode(host.endpoint.vblank())
    again = host.feed(x) + host.feed(y)
    assert again == first and [type(r) for _, r in again] == [c.PassReply, c.ChecksumReply]
    assert _bank_bytes(host.endpoint.device) == bytes([1]) * (PROFILE.width * PROFILE.height)


def test_two_commands_in_flight_under_one_seq(device: Device) -> None:
    """Faithful: a pass waits; a LOAD_BANK under its seq queues behind it.  Each is run
    once and answered with its own reply, in order, and both retransmissions are answered
    from a record that stays correct."""
    host = Host(Endpoint(device, "faithful"))
    host.run(increment_pass(PROFILE))
    x = host.wire(c.TriggerPass(0), seq=77)
    y = host.wire(c.LoadBank(2, 0, b"\x05"), seq=77)
    assert host.feed(x + y + x) == []  # all held; the repeat of X is dropped
    replies = []
    for _ in range(3):
        replies += host.decode(host.endpoint.vblank())
    assert [(s, type(r)) for s, r in replies] == [(77, c.PassReply), (77, c.Ack)]
    assert not host.endpoint.internal_errors
    again = host.feed(y) + host.feed(x)
    assert again == [replies[1], replies[0]]
    assert _bank_bytes(device) == bytes([1]) * (PROFILE.width * PROFILE.height)
    assert _bank_bytes(device, 2)[0] == 5


def test_refusals_and_duplicates_keep_their_place_in_the_reply_order(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    host.run(increment_pass(PROFILE))
    status = host.wire(c.Status())
    host.feed(status)
    from protocol.framing import encode_frame

    stream = host.wire(c.TriggerPass(0)) + encode_frame(300, 0x6E) + status
    assert host.feed(stream) == []  # everything waits behind the pass
    replies = host.decode(host.endpoint.vblank()) + host.decode(host.endpoint.vblank())
    assert [type(r) for _, r in replies] == [c.PassReply, c.ErrorReply, c.StatusReply]


# --------------------------------------------------------------------------- one picture


class Observer:
    """Records every (frame number, picture CRC) pair the device shows on any path: STATUS,
    READ_FRAME and the video output, and checks that no number names two pictures."""

    def __init__(self, host: Host) -> None:
        self.host = host
        self.seen: dict[int, int] = {}

    def note(self, frame: int, crc: int, where: str) -> None:
        assert self.seen.setdefault(frame, crc) == crc, (where, frame)

    def video(self) -> None:
        endpoint = self.host.endpoint
        rgb = endpoint.frame_rgbx()[..., :3].tobytes()
        self.note(endpoint.frame_number, zlib.crc32(rgb), "video")

    def replies(self, replies: list[tuple[int, c.Reply]]) -> None:
        for _, reply in replies:
            if isinstance(reply, c.StatusReply):
                self.note(reply.frame, reply.frame_crc, "status")
            elif isinstance(reply, c.FrameData):
                self.note(reply.frame, zlib.crc32(reply.data), "read_frame")
        self.video()


def test_a_bank_load_shows_from_the_next_blank_on_every_path(device: Device) -> None:
    host = Host(Endpoint(device, "faithful"))
    host.call(c.SetDisplay(c.DisplayMode.BANKS, 0, (0, 0, 0)))
    host.call(c.Commit())
    host.decode(host.endpoint.vblank())
    old = host.call(c.Status())
    assert isinstance(old, c.StatusReply) and not old.committing
    host.call(c.LoadBank(0, 0, bytes([200]) * 8))
    status = host.call(c.Status())  # same frame, same picture, and the change announced
    assert isinstance(status, c.StatusReply)
    assert (status.frame, status.frame_crc) == (old.frame, old.frame_crc)
    assert status.committing
    assert host.endpoint.frame_rgbx()[0, 0, 0] == 0  # the video output agrees
    assert host.feed(host.wire(c.ReadFrame(0, 3))) == []  # READ_FRAME waits for the blank
    ((_, data),) = host.decode(host.endpoint.vblank())
    assert isinstance(data, c.FrameData) and data.frame == old.frame + 1
    assert data.data == bytes([200]) * 3
    new = host.call(c.Status())
    assert isinstance(new, c.StatusReply) and not new.committing
    assert (new.frame, new.frame_crc) == (data.frame, zlib.crc32(host.frame()))


def test_fast_timing_shows_a_bank_load_under_a_new_frame_number(device: Device) -> None:
    host = Host(Endpoint(device, "fast"))
    host.call(c.SetDisplay(c.DisplayMode.BANKS, 0, (0, 0, 0)))
    host.call(c.Commit())
    old = host.call(c.Status())
    host.call(c.LoadBank(0, 0, bytes([9]) * 8))
    assert host.endpoint.frame_rgbx()[0, 0, 0] == 0  # not shown before a blank
    new = host.call(c.Status())  # the blank comes first: the load is on display now
    assert isinstance(old, c.StatusReply) and isinstance(new, c.StatusReply)
    assert new.frame == old.frame + 1 and new.frame_crc != old.frame_crc
    assert not new.committing
    host.call(c.LoadBank(0, 0, bytes([10]) * 8))
    blanks = host.endpoint.vblanks
    assert host.endpoint.tick() == b"" and host.endpoint.vblanks == blanks + 1
    assert host.endpoint.frame_rgbx()[0, 0, 0] == 10
    assert host.endpoint.tick() == b"" and host.endpoint.vblanks == blanks + 1  # no change


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), timing=st.sampled_from(["fast", "faithful"]))
def test_a_frame_number_names_one_picture(seed: int, timing: Timing) -> None:
    """Random loads, passes, commits, resets and clock ticks; every path that reports a
    picture (STATUS, READ_FRAME, the video output) agrees on the picture of each number."""
    rng = np.random.default_rng(seed)
    pixels = PROFILE.width * PROFILE.height
    with Device(PROFILE) as dev:
        host = Host(Endpoint(dev, timing))
        watch = Observer(host)
        host.run(
            [
                *increment_pass(PROFILE),
                c.SetSelector(1, 0, c.Source.BANK, 1),
                output_lut(np.arange(8192) % 256, 1, 1),
            ]
        )
        choices: list[c.Command] = [
            c.LoadBank(0, 0, rng.integers(0, 256, pixels, np.uint8).tobytes()),
            c.LoadBank(1, 3, b"\x07\x08"),
            c.TriggerPass(0),
            c.Commit(),
            c.Status(),
            c.ReadFrame(0, 3 * pixels),
            c.SetDisplay(c.DisplayMode.LIVE, 1),
            c.SetDisplay(c.DisplayMode.BANKS, 0, (0, 1, 0)),
            c.Reset(),
        ]
        for _ in range(30):
            if rng.random() < 0.3:
                watch.replies(host.decode(host.endpoint.tick()))
                continue
            command = choices[int(rng.integers(len(choices)))]
            replies = host.feed(host.wire(command))
            watch.replies(replies)
            for _ in range(3):
                if replies:
                    break
                replies = host.decode(host.endpoint.vblank())
                watch.replies(replies)
            assert replies and not isinstance(replies[0][1], c.ErrorReply)
        assert len(watch.seen) > 1


# --------------------------------------------------------------------------- back-pressure


def _burst_of_reads(host: Host, size: int) -> tuple[bytes, int]:
    """Max-size READ_FRAME requests filling ``size`` bytes of input; the number sent."""
    limit = PROFILE.width * PROFILE.height * 3
    frames = []
    total = 0
    while total < size:
        frames.append(host.wire(c.ReadFrame(0, limit)))
        total += len(frames[-1])
    return b"".join(frames), len(frames)


def test_bounded_output_per_call(host: Host) -> None:
    """A 256 KiB burst of the largest reads: each call returns about ``max_output`` bytes
    and leaves the rest buffered; ``receive(b"")`` goes on until all are answered."""
    burst, count = _burst_of_reads(host, 256 * 1024)
    one_reply = len(encode(1, c.FrameData(0, 0, bytes(PROFILE.width * PROFILE.height * 3))))
    limit = 8 * one_reply
    out = host.endpoint.receive(burst, max_output=limit)
    replies = host.decode(out)
    assert limit <= len(out) < limit + one_reply and host.endpoint.backlog > 0
    rounds = 1
    while host.endpoint.backlog:
        out = host.endpoint.receive(b"", max_output=limit)
        assert len(out) < limit + one_reply
        if not out:
            out = host.endpoint.vblank(max_output=limit)  # faithful: a read waits at most
        replies += host.decode(out)
        rounds += 1
        assert rounds < 2 * count
    assert [s for s, _ in replies] == list(range(1, count + 1))
    assert all(isinstance(r, c.FrameData) for _, r in replies)


def test_receive_without_a_limit_answers_everything_it_can(host: Host) -> None:
    burst, count = _burst_of_reads(host, 4096)
    replies = host.feed(burst)
    if host.endpoint.timing == "faithful":
        assert len(replies) == count  # nothing waits: no change is pending
    assert len(replies) == count and host.endpoint.backlog == 0


def test_faithful_holds_at_most_max_held_commands(device: Device) -> None:
    """Passes and bank loads sent without waiting, and no clock: at most ``MAX_HELD`` are
    decoded and held; the rest stays undecoded input, which the server stops reading."""
    host = Host(Endpoint(device, "faithful"))
    host.run(increment_pass(PROFILE))
    stream = b"".join(
        host.wire(c.TriggerPass(0) if i % 2 else c.LoadBank(1, 0, bytes(128))) for i in range(1000)
    )
    replies = host.feed(stream)
    endpoint = host.endpoint
    assert [type(r) for _, r in replies] == [c.Ack]  # the first load; then a pass waits
    assert endpoint.held == Endpoint.MAX_HELD == MAX_HELD
    assert endpoint.connection.in_flight == MAX_HELD
    assert endpoint.backlog == endpoint.connection.backlog + MAX_HELD
    assert endpoint.connection.backlog > len(stream) // 2  # not decoded, not copied
    for _ in range(3000):
        if not endpoint.backlog:
            break
        replies += host.decode(endpoint.vblank())
        assert endpoint.held <= MAX_HELD
    assert [s for s, _ in replies] == list(range(host.seq - 999, host.seq + 1))
    assert _bank_bytes(device) == bytes([500 % 256]) * (PROFILE.width * PROFILE.height)
