"""A host that floods a ``devicesim serve`` process without reading, and the memory figures of
that process read from ``/proc`` (as any outside observer would, without importing it).

Used by ``test_server_bounds.py``; ``python -m tests.integration.flood burst|faithful``
prints the figures of the two cases of issue 8 point 5 as one JSON line.
"""

from __future__ import annotations

import json
import os
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from protocol import commands as c
from protocol.connection import NEED_DATA, Connection, Received
from station.transport.device_process import DeviceProcess

MIB = 1 << 20
READ_MAX = 65536 - 8  #: the largest READ_FRAME of the default ``max_payload``


@dataclass(frozen=True)
class Memory:
    """A process's resident memory in bytes: now (VmRSS) and its peak so far (VmHWM)."""

    rss: int
    peak: int


def memory(pid: int) -> Memory:
    """Read ``/proc/PID/status`` (Linux); the figures are in KiB there."""
    fields: dict[str, int] = {}
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(value.split()[0]) * 1024
    return Memory(rss=fields["VmRSS"], peak=fields["VmHWM"])


class FloodHost:
    """The host's end of the pty, non-blocking, speaking through a host ``Connection``."""

    def __init__(self, port: str) -> None:
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.conn = Connection("host")
        self.seq = 0
        self.replies: list[c.Reply] = []
        self.received = 0  #: reply bytes read

    def frame(self, command: c.Command) -> bytes:
        self.seq = self.seq % 65535 + 1
        return self.conn.send(self.seq, command)

    def write_until_blocked(
        self, data: bytes, stall_s: float = 1.0, deadline_s: float = 60.0
    ) -> int:
        """Write ``data`` without reading; stop when the line took nothing for ``stall_s``
        seconds (the device stopped reading).  The number of bytes the line took."""
        view = memoryview(data)
        last = start = time.monotonic()
        while view and time.monotonic() - last < stall_s and time.monotonic() - start < deadline_s:
            _, writable, _ = select.select([], [self.fd], [], 0.05)
            if not writable:
                continue
            try:
                sent = os.write(self.fd, view)
            except BlockingIOError:
                continue
            view = view[sent:]
            last = time.monotonic()
        return len(data) - len(view)

    def exchange(
        self, data: bytes, done: Callable[[c.Reply], bool], timeout: float = 120.0
    ) -> bool:
        """Write ``data`` while reading every reply, until ``done(reply)`` or ``timeout``."""
        view = memoryview(data)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            readable, writable, _ = select.select([self.fd], [self.fd] if view else [], [], 0.2)
            if writable:
                try:
                    view = view[os.write(self.fd, view) :]
                except BlockingIOError:
                    pass
            if not readable:
                continue
            try:
                data_in = os.read(self.fd, 1 << 20)
            except BlockingIOError:
                continue
            self.received += len(data_in)
            self.conn.receive_data(data_in)
            finished = False
            while (event := self.conn.next_event()) is not NEED_DATA:
                assert isinstance(event, Received), event
                assert isinstance(event.message, c.Reply)
                self.replies.append(event.message)
                finished = finished or done(event.message)
            if finished:
                return True
        return False

    def call(self, command: c.Command, timeout: float = 10.0) -> c.Reply:
        count = len(self.replies)
        if not self.exchange(self.frame(command), lambda r: True, timeout):
            raise TimeoutError(f"no reply to {command!r:.80}")
        assert len(self.replies) == count + 1
        return self.replies[-1]

    def close(self) -> None:
        os.close(self.fd)


def read_frame_burst(proc: DeviceProcess, size: int = 256 * 1024) -> dict[str, object]:
    """``size`` bytes of max-size READ_FRAME requests sent without reading, then read."""
    host = FloodHost(proc.port)
    try:
        host.call(c.Identify())
        host.call(c.ReadFrame(0, READ_MAX))  # the frame buffers exist from here on
        start = memory(proc.pid)
        first = host.frame(c.ReadFrame(0, READ_MAX))
        burst = first + b"".join(
            host.frame(c.ReadFrame(0, READ_MAX)) for _ in range(size // len(first) - 1)
        )
        requests = len(burst) // len(first)
        taken = host.write_until_blocked(burst)
        time.sleep(1.0)
        held = memory(proc.pid)
        before = len(host.replies)
        answered = host.exchange(
            burst[taken:] + host.frame(c.Identify()), lambda r: isinstance(r, c.IdentifyReply)
        )
        frames = sum(isinstance(r, c.FrameData) for r in host.replies[before:])
        return {
            "case": "read_frame_burst",
            "timing": proc.timing,
            "burst_bytes": len(burst),
            "requests": requests,
            "taken_before_blocking": taken,
            "rss_start_MB": start.rss / MIB,
            "peak_while_not_reading_MB": held.peak / MIB,
            "peak_end_MB": memory(proc.pid).peak / MIB,
            "identify_answered": answered,
            "frame_replies": frames,
            "replies_MB": host.received / MIB,
        }
    finally:
        host.close()


def pass_and_load_flood(proc: DeviceProcess, seconds: float = 20.0) -> dict[str, object]:
    """Faithful timing: ``seconds`` of LOAD_BANK + TRIGGER_PASS pairs sent without reading,
    then IDENTIFY; how long until it is answered while the host reads again."""
    host = FloodHost(proc.port)
    try:
        host.call(c.Identify())
        start = memory(proc.pid)
        chunk = np.random.default_rng(1).integers(0, 256, 65531, np.uint8).tobytes()
        sent = 0
        pending = b""
        stop = time.monotonic() + seconds
        while time.monotonic() < stop:
            if not pending:
                pending = host.frame(c.LoadBank(0, 0, chunk)) + host.frame(c.TriggerPass(0))
            _, writable, _ = select.select([], [host.fd], [], 0.05)
            if writable:
                try:
                    n = os.write(host.fd, pending)
                except BlockingIOError:
                    continue
                pending, sent = pending[n:], sent + n
        held = memory(proc.pid)
        began = time.monotonic()
        answered = host.exchange(
            pending + host.frame(c.Identify()), lambda r: isinstance(r, c.IdentifyReply)
        )
        return {
            "case": "pass_and_load_flood",
            "timing": proc.timing,
            "seconds": seconds,
            "sent_MB": sent / MIB,
            "rss_start_MB": start.rss / MIB,
            "peak_while_not_reading_MB": held.peak / MIB,
            "peak_end_MB": memory(proc.pid).peak / MIB,
            "identify_answered": answered,
            "identify_after_s": round(time.monotonic() - began, 2),
        }
    finally:
        host.close()


def main(argv: list[str]) -> int:
    case = argv[0] if argv else "burst"
    timing = "faithful" if case == "faithful" else (argv[1] if len(argv) > 1 else "fast")
    with DeviceProcess.start(timing=timing) as proc:
        if case == "faithful":
            figures = pass_and_load_flood(proc, float(argv[1]) if len(argv) > 1 else 20.0)
        else:
            figures = read_frame_burst(proc)
    print(json.dumps({k: round(v, 1) if isinstance(v, float) else v for k, v in figures.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
