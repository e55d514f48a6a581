"""A bounded fuzz run of the device endpoint: whatever bytes arrive, it answers with valid
reply frames or stays silent, never raises, and holds a bounded amount of memory.

Four kinds of input, at small scale: random bytes; CRC-valid frames with random opcodes and
payloads; structure-aware commands with hostile lengths and offsets; and floods of the
largest replies and of held commands.  The endpoint is driven the way the server drives it
(``receive(..., max_output=...)``, more input only while ``backlog`` is small), so the
bounds checked here are the ones ``devicesim serve`` relies on.
"""

from __future__ import annotations

import dataclasses
import struct
import tracemalloc
from collections import Counter
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from devicesim.core import Device
from devicesim.endpoint import Endpoint, Timing
from devicesim.server import held_bytes_limit, input_limit, largest_frame, output_limit
from protocol import commands as c
from protocol.codec import COMMAND_TYPES
from protocol.connection import NEED_DATA, Connection, Received
from protocol.framing import encode_frame
from protocol.profile import get_profile

#: Small frames and a small payload limit, so that the largest replies are cheap to make
#: and a flood of them is many frames: 16 x 16 RGB is 768 bytes, a reply carries 504.
PROFILE = dataclasses.replace(get_profile("gmr270"), max_payload=512).with_size(16, 16)
LARGEST = largest_frame(PROFILE)  #: a frame on the wire, delimiters too
OUTPUT_LIMIT = output_limit(PROFILE)  #: what the server lets the endpoint produce at once
INPUT_LIMIT = input_limit(PROFILE)  #: the server reads only below this backlog
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class Driver:
    """The server's loop without the pty: feed while the backlog is small, let the endpoint
    run only while its replies fit, tick the clock, and check every reply frame."""

    def __init__(self, timing: Timing) -> None:
        self.endpoint = Endpoint(Device(PROFILE), timing)
        self.host = Connection("host", max_payload=PROFILE.max_payload)
        self.keep = True  #: keep every reply in ``replies`` (else only count them)
        self.replies: list[tuple[int, c.Reply]] = []
        self.kinds: Counter[type[c.Reply]] = Counter()
        self.data_bytes = 0  #: bytes of bank and frame data replied
        self.peak_backlog = 0

    def take(self, out: bytes, room: int) -> None:
        """Check a block of output: within what was allowed, and valid reply frames only."""
        assert len(out) <= room + LARGEST, (len(out), room)
        self.host.receive_data(out)
        while (event := self.host.next_event()) is not NEED_DATA:
            assert isinstance(event, Received), event  # a device sends nothing undecodable
            reply = event.message
            assert isinstance(reply, c.Reply)
            self.kinds[type(reply)] += 1
            if isinstance(reply, (c.FrameData, c.BankData)):
                assert len(reply.data) <= PROFILE.max_payload
                self.data_bytes += len(reply.data)
            if self.keep:
                self.replies.append((event.seq, reply))

    def run(self, data: bytes, chunk: int = 1000, ticks: bool = True) -> None:
        """Deliver ``data`` in ``chunk``-byte reads, as fast as the endpoint takes it."""
        endpoint = self.endpoint
        view = memoryview(data)
        idle = 0
        while view or endpoint.backlog:
            before = endpoint.backlog, len(view)
            if endpoint.backlog:
                self.take(endpoint.receive(b"", max_output=OUTPUT_LIMIT), OUTPUT_LIMIT)
            if view and endpoint.backlog < INPUT_LIMIT:
                part = bytes(view[: min(chunk, INPUT_LIMIT - endpoint.backlog)])
                view = view[len(part) :]
                self.take(endpoint.receive(part, max_output=OUTPUT_LIMIT), OUTPUT_LIMIT)
            self.peak_backlog = max(self.peak_backlog, endpoint.backlog)
            if (endpoint.backlog, len(view)) == before:  # waiting: for a blank, or for bytes
                idle += 1
                if endpoint.timing == "fast" or not ticks or idle > 10_000:
                    break
                self.take(endpoint.vblank(), 1 << 30)
            else:
                idle = 0
        if endpoint.timing == "faithful" and ticks:
            for _ in range(2 * Endpoint.MAX_HELD + 4):  # let held commands finish
                self.take(endpoint.vblank(), 1 << 30)
                self.take(endpoint.receive(b"", max_output=OUTPUT_LIMIT), OUTPUT_LIMIT)


@pytest.fixture(params=["fast", "faithful"])
def timing(request: pytest.FixtureRequest) -> Iterator[Timing]:
    yield request.param


def _identified(driver: Driver) -> None:
    """Open a session, so that structure-aware commands carry a valid session token."""
    driver.run(driver.host.send(1, c.Identify()))
    assert isinstance(driver.replies[-1][1], c.IdentifyReply)


@FUZZ
@given(data=st.binary(min_size=0, max_size=4000), chunk=st.integers(1, 700))
def test_random_bytes_get_silence_or_replies(data: bytes, chunk: int) -> None:
    for timing in ("fast", "faithful"):
        driver = Driver(timing)
        driver.run(data, chunk)
        assert driver.peak_backlog <= INPUT_LIMIT
        # a reply can only answer a frame whose CRC was good, which random bytes are not
        # (2**-32 a run): every rejected frame is counted, none is answered
        assert driver.replies == []


_opcodes = st.one_of(st.sampled_from(sorted(COMMAND_TYPES)), st.integers(0, 255))


@FUZZ
@given(
    frames=st.lists(
        st.tuples(st.integers(0, 65535), _opcodes, st.binary(max_size=600)),
        min_size=1,
        max_size=40,
    ),
    chunk=st.integers(1, 2000),
)
def test_crc_valid_random_payloads_are_answered_at_most_once_each(
    frames: list[tuple[int, int, bytes]], chunk: int
) -> None:
    wire = b"".join(encode_frame(seq, opcode, [payload]) for seq, opcode, payload in frames)
    for timing in ("fast", "faithful"):
        driver = Driver(timing)
        driver.run(wire, chunk)
        assert driver.peak_backlog <= INPUT_LIMIT
        assert len(driver.replies) <= len(frames)
        sent = {seq for seq, _, _ in frames}
        assert {seq for seq, _ in driver.replies} <= sent


def _hostile_u32() -> st.SearchStrategy[int]:
    edges = [0, 1, 503, 504, 505, 511, 512, 513, 767, 768, 769, 2**31 - 1, 2**31, 2**32 - 1]
    return st.one_of(st.sampled_from(edges), st.integers(0, 2**32 - 1))


_hostile = st.one_of(
    st.builds(c.ReadFrame, _hostile_u32(), _hostile_u32()),
    st.builds(c.ReadBank, st.integers(0, 255), _hostile_u32(), _hostile_u32()),
    st.builds(c.LoadBank, st.integers(0, 255), _hostile_u32(), st.binary(max_size=505)),
    st.builds(c.BankChecksum, st.integers(0, 255)),
    st.builds(c.TriggerPass, st.integers(0, 255)),
    st.builds(c.Reset, st.integers(0, 65535), st.integers(0, 65535)),
    st.just(c.Commit()),
    st.just(c.Status()),
    st.just(c.Identify()),
)


@FUZZ
@given(
    commands=st.lists(st.tuples(st.integers(0, 65535), _hostile), min_size=1, max_size=60),
    chunk=st.integers(1, 3000),
    cut=st.one_of(st.none(), st.integers(0, 8)),
)
def test_hostile_lengths_and_offsets_are_refused_or_answered(
    commands: list[tuple[int, c.Command]], chunk: int, cut: int | None
) -> None:
    """Structure-aware frames of a host in session, with lengths and offsets at and across
    every limit; ``cut`` truncates or pads the payload of every frame (then re-CRCs it)."""
    for timing in ("fast", "faithful"):
        driver = Driver(timing)
        _identified(driver)
        wire = []
        for seq, command in commands:
            try:
                frame = driver.host.send(seq, command)
            except Exception:  # the host itself refuses what it cannot encode: skip it
                continue
            if cut is not None:
                frame = _recut(frame, cut)
            wire.append(frame)
        driver.replies.clear()
        driver.run(b"".join(wire), chunk)
        assert driver.peak_backlog <= INPUT_LIMIT
        assert len(driver.replies) <= len(wire)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_mixed_hostile_stream_leaves_a_working_device(timing: Timing, seed: int) -> None:
    """Some 200 KiB of everything at once, seeded: random bytes, CRC-valid frames of random
    opcodes and payloads, hostile commands in session, cut and padded frames, lone
    delimiters.  Every reply is a valid frame; then the device answers a new session."""
    rng = np.random.default_rng(seed)
    driver = Driver(timing)
    _identified(driver)
    hostile: list[c.Command] = [
        c.ReadFrame(0, PROFILE.max_payload - 8),
        c.ReadFrame(2**32 - 1, 2**32 - 1),
        c.ReadFrame(700, 100),
        c.ReadBank(0, 0, PROFILE.max_payload - 5),
        c.ReadBank(0, 0, 256),
        c.ReadBank(200, 2**31, 10),
        c.LoadBank(0, 250, bytes(10)),
        c.LoadBank(7, 0, bytes(PROFILE.max_payload - 5)),
        c.TriggerPass(1),
        c.TriggerPass(9),
        c.Reset(16, 16),
        c.Reset(9999, 1),
        c.Commit(),
        c.Status(),
        c.BankChecksum(99),
    ]
    parts: list[bytes] = []
    size = 0
    while size < 200 * 1024:
        kind = int(rng.integers(0, 5))
        seq = int(rng.integers(0, 65536))
        if kind == 0:
            part = rng.integers(0, 256, int(rng.integers(1, 600)), np.uint8).tobytes()
        elif kind == 1:
            payload = rng.integers(0, 256, int(rng.integers(0, 600)), np.uint8).tobytes()
            part = encode_frame(seq, int(rng.integers(0, 256)), [payload])
        elif kind == 2:
            part = driver.host.send(seq, hostile[int(rng.integers(0, len(hostile)))])
        elif kind == 3:
            frame = driver.host.send(seq, hostile[int(rng.integers(0, len(hostile)))])
            part = _recut(frame, int(rng.integers(1, 9)))
        else:
            part = b"\x00" * int(rng.integers(1, 4))
        parts.append(part)
        size += len(part)
    driver.run(b"".join(parts), chunk=int(rng.integers(100, 5000)))
    assert driver.peak_backlog <= INPUT_LIMIT + LARGEST
    assert {c.FrameData, c.BankData, c.ErrorReply, c.Ack} <= set(driver.kinds)
    driver.host.session = None  # a new host: a new session
    driver.run(driver.host.send(1, c.Identify()))
    driver.run(driver.host.send(2, c.Status()))
    assert [type(r) for _, r in driver.replies[-2:]] == [c.IdentifyReply, c.StatusReply]
    status = driver.replies[-1][1]
    assert isinstance(status, c.StatusReply) and status.session == driver.host.session


def _recut(frame: bytes, cut: int) -> bytes:
    """The same frame with ``cut`` bytes taken off its payload's end (odd ``cut``) or
    ``cut`` zero bytes added (even), with a fresh, valid CRC."""
    from cobs import cobs

    raw = cobs.decode(frame[1:-1])
    seq, opcode = struct.unpack_from("<HB", raw)
    payload = raw[3:-4]
    payload = payload[: max(0, len(payload) - cut)] if cut % 2 else payload + bytes(cut)
    return encode_frame(seq, opcode, [payload])


def _flood(driver: Driver, commands: list[c.Command], count: int) -> bytes:
    """``count`` frames of ``commands`` in turn, each a new command (its own seq)."""
    return b"".join(
        driver.host.send(10 + i % 60_000, commands[i % len(commands)]) for i in range(count)
    )


def _peak_while(driver: Driver, wire: bytes, ticks: bool = True, warm: bool = True) -> int:
    """Peak traced memory (bytes above the start) while ``wire`` is delivered.

    With ``warm`` its first half goes untraced: the device's caches and the interpreter's
    free lists (2,000 tuples of a size) fill up once and then stay; growth is what counts."""
    if warm:
        half = len(wire) // 2
        driver.run(wire[:half], chunk=4096, ticks=ticks)
        wire = wire[half:]
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        driver.run(wire, chunk=4096, ticks=ticks)
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


#: What the endpoint may hold (input, held commands, output, its reply record).
BOUND = held_bytes_limit(PROFILE)


def test_a_flood_of_the_largest_reads_stays_bounded(timing: Timing) -> None:
    """6,000 READ_FRAME requests (some 100 KiB) for the largest reply each: 3 MB of
    replies if answered at once, yet the endpoint never holds more than a bounded number of
    frames."""
    driver = Driver(timing)
    _identified(driver)
    wire = _flood(driver, [c.ReadFrame(0, PROFILE.max_payload - 8)], 6000)
    driver.keep = False
    driver.kinds.clear()
    peak = _peak_while(driver, wire)
    assert driver.kinds == {c.FrameData: 6000}  # every one answered, in full
    assert driver.data_bytes > 4 * BOUND  # far more than the bound went by...
    assert peak < 2 * BOUND  # ...and memory stayed under it (with Python's overhead)


def test_held_commands_stay_bounded_without_blanks() -> None:
    """Faithful timing, and the clock never ticks: passes and bank loads pile up behind the
    first pass.  At most ``MAX_HELD`` are held; the rest stays input the server does not
    read, so memory stays bounded instead of growing with the stream."""
    data = np.random.default_rng(3).integers(0, 256, PROFILE.max_payload - 5, np.uint8)
    commands: list[c.Command] = [c.LoadBank(0, 0, data.tobytes()), c.TriggerPass(0)]
    driver = Driver("faithful")
    _identified(driver)
    wire = _flood(driver, commands, 4000)
    driver.replies.clear()
    peak = _peak_while(driver, wire, ticks=False, warm=False)
    assert len(wire) > 10 * BOUND
    assert driver.peak_backlog <= INPUT_LIMIT + LARGEST
    assert peak < 2 * BOUND
    assert len(driver.replies) <= Endpoint.MAX_HELD  # a LOAD_BANK answered, then held
    # the clock starts again: everything fed so far is answered in order
    fed = len(driver.replies)
    for _ in range(3 * Endpoint.MAX_HELD):
        driver.take(driver.endpoint.vblank(), 1 << 30)
        driver.take(driver.endpoint.receive(b"", max_output=OUTPUT_LIMIT), OUTPUT_LIMIT)
    assert len(driver.replies) > fed
    seqs = [seq for seq, _ in driver.replies]
    assert seqs == sorted(seqs)
