"""A real ``devicesim serve`` process flooded by a host that does not read: the server stops
reading the pty (the host's writes block), its memory stays bounded, no reply is lost, the
video clock goes on, and IDENTIFY is answered once the host reads again.

Memory is read from ``/proc/PID/status`` of the server, as an outside observer would.
"""

from __future__ import annotations

import bisect
import itertools
import time

import numpy as np
import pytest

from devicesim.endpoint import Endpoint
from devicesim.server import held_bytes_limit, input_limit
from protocol import commands as c
from protocol.profile import get_profile
from station.transport.device_process import DeviceProcess
from station.transport.video import VideoReader

from .flood import READ_MAX, FloodHost, memory

pytestmark = pytest.mark.integration

PROFILE = get_profile("gmr270")
#: What the server may hold beyond its state (8.7 MB for gmr270), plus room for the
#: interpreter's own allocations; the unbounded server grew by a reply per request
#: (64 KiB a READ_FRAME: 1.9 GB for a 256 KiB burst).
ALLOWED = held_bytes_limit(PROFILE) + (16 << 20)
#: The pty's own buffer, host to server, is smaller than this (some 20 KiB on Linux).
PTY_BUFFER = 64 << 10
#: READ_FRAME length of the burst: a quarter of the largest, so that the replies to what
#: the line takes (some 4,000 requests) are read back quickly (the 64 KiB case, 1 GB of
#: replies, is ``python -m tests.integration.flood burst``).
READ_LENGTH = 16 << 10


@pytest.mark.parametrize("timing", ["fast", "faithful"])
def test_a_burst_of_reads_is_held_back_not_buffered(timing: str) -> None:
    """10,000 READ_FRAME requests sent at once (220 KiB asking for 160 MB of replies)
    while the host does not read: the server answers until its output buffer is full, reads
    at most ``input_limit`` more, and the line holds the host back."""
    with DeviceProcess.start(timing=timing) as proc:
        host = FloodHost(proc.port)
        try:
            host.call(c.Identify())
            host.call(c.ReadFrame(0, READ_MAX))  # the frame buffers exist from here on
            first = host.call(c.Status())
            assert isinstance(first, c.StatusReply)
            start = memory(proc.pid)
            began = time.monotonic()
            requests = [host.frame(c.ReadFrame(0, READ_LENGTH)) for _ in range(10_000)]
            burst = b"".join(requests)
            taken = host.write_until_blocked(burst)
            assert taken <= input_limit(PROFILE) + PTY_BUFFER < len(burst)  # held back
            held = memory(proc.pid)
            assert held.peak - start.rss < ALLOWED, (held, start)

            before = len(host.replies)
            assert host.exchange(
                burst[taken:] + host.frame(c.Identify()), lambda r: isinstance(r, c.IdentifyReply)
            )
            replies = host.replies[before:]
            assert [type(r) for r in replies] == [c.FrameData] * len(requests) + [
                c.IdentifyReply
            ]  # every request answered, in order, none dropped while the host did not read
            assert memory(proc.pid).peak - start.rss < ALLOWED
            if timing == "faithful":  # the clock ticked on while the server held back
                status = host.call(c.Status())
                assert isinstance(status, c.StatusReply)
                elapsed = time.monotonic() - began
                assert status.frame - first.frame >= 0.5 * 30 * elapsed
        finally:
            host.close()
        assert "internal error" not in proc.stderr_text()


def test_faithful_passes_and_loads_sent_without_waiting_stay_bounded() -> None:
    """Pairs of a 64 KiB LOAD_BANK and a TRIGGER_PASS, written without reading.  Each pass
    costs a frame, so the server runs 30 pairs a second; it takes from the line only what
    it ran plus a bounded amount (the held commands, one frame of input, the pty's buffer),
    so the host is held back instead of the device queueing all it sends, and an IDENTIFY
    sent next is answered after a bounded number of passes."""
    chunk = np.random.default_rng(1).integers(0, 256, 65531, np.uint8).tobytes()
    with DeviceProcess.start(timing="faithful") as proc:
        host = FloodHost(proc.port)
        try:
            host.call(c.Identify())
            start = memory(proc.pid)
            frames = [
                host.frame(m)
                for _ in range(200)
                for m in (c.LoadBank(0, 0, chunk), c.TriggerPass(0))
            ]  # 26 MB
            ends = list(itertools.accumulate(len(f) for f in frames))
            flood = b"".join(frames)
            taken = host.write_until_blocked(flood, deadline_s=1.5)
            with VideoReader(proc.video) as video:
                latest = video.latest()
            assert latest is not None
            shown = latest[0]  # the clock's frame when the host stopped writing
            assert memory(proc.pid).peak - start.rss < ALLOWED
            sent = bisect.bisect_left(ends, taken) + 1  # frames begun; finish the last one
            before = len(host.replies)
            assert host.exchange(
                flood[taken : ends[sent - 1]] + host.frame(c.Identify()),
                lambda r: isinstance(r, c.IdentifyReply),
            )
            replies = host.replies[before:]
            assert [type(r) for r in replies] == [c.Ack, c.PassReply] * (sent // 2) + [c.Ack] * (
                sent % 2
            ) + [c.IdentifyReply]
            passes = [r.frame for r in replies if isinstance(r, c.PassReply)]
            assert passes == sorted(set(passes))  # one frame a pass, each its own
            done = sum(frame < shown for frame in passes)  # ran before the host stopped
            assert done > 0  # the clock went on while the host did not read
            # taken, not run: the held commands, the running pass, the undecoded input, a
            # frame half-received and one in the pty's buffer (the unbounded server: all)
            pair = len(frames[0]) + len(frames[1])
            slack = Endpoint.MAX_HELD // 2 + 1 + input_limit(PROFILE) // pair + 1 + 1 + 1
            assert sent // 2 - done <= slack, (sent, done)
            assert memory(proc.pid).peak - start.rss < ALLOWED
        finally:
            host.close()
