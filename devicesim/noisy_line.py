"""A noisy serial line for tests and benchmarks: a pty proxy that damages bytes on purpose.

``devicesim line --upstream PORT`` opens ``PORT`` (a device's pty, as ``devicesim serve``
reports it) and offers a new pty of its own; every byte that passes, in either direction,
is flipped (one random bit), dropped or duplicated at the given per-byte rates, from a
seeded generator, so a run can be repeated exactly.  It prints one JSON line
``{"port", "upstream", "pid", ...}`` first, like ``devicesim serve``, and runs until SIGINT
or SIGTERM, or until the upstream device goes away (then its own pty closes too, as a
cable would).  SIGUSR1 makes the line drop everything towards the host until SIGUSR2 (a
reply lost on purpose, at the moment a test chooses).

Like the server's ``pty_link`` this is plumbing, not emulation: it is the other module of
the simulator that touches descriptors, because a proxy has two of them.  Each direction
keeps a bounded buffer: when one side stops reading, the proxy stops reading the other,
so back-pressure passes through it as through a wire.
"""

from __future__ import annotations

import errno
import json
import os
import select
import signal
import sys
import termios
import tty
from dataclasses import dataclass
from types import FrameType
from typing import Literal

import numpy as np

from .pty_link import PtyLink

__all__ = ["Faults", "NoisyLine", "Direction", "DIRECTIONS", "run"]

Direction = Literal["both", "to-device", "to-host"]
DIRECTIONS: tuple[Direction, ...] = ("both", "to-device", "to-host")
BUFFER_LIMIT = 1 << 20  #: bytes held for one direction before the proxy stops reading
_BLOCK = 1 << 16


@dataclass(frozen=True)
class Faults:
    """Per-byte rates of damage, each in 0..1."""

    flip: float = 0.0  #: one random bit of the byte inverted
    drop: float = 0.0  #: the byte lost
    dup: float = 0.0  #: the byte sent twice

    def __post_init__(self) -> None:
        for name in ("flip", "drop", "dup"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} rate {value} not in 0..1")

    @property
    def clean(self) -> bool:
        return self.flip == self.drop == self.dup == 0.0


def damage(data: bytes, faults: Faults, rng: np.random.Generator) -> bytes:
    """``data`` with bytes flipped, dropped and duplicated at ``faults``' rates."""
    if not data or faults.clean:
        return data
    arr = np.frombuffer(data, dtype=np.uint8).copy()
    n = arr.size
    if faults.flip:
        hit = rng.random(n) < faults.flip
        count = int(hit.sum())
        if count:
            arr[hit] ^= np.uint8(1) << rng.integers(0, 8, count, dtype=np.uint8)
    repeats = np.ones(n, dtype=np.intp)
    if faults.dup:
        repeats[rng.random(n) < faults.dup] = 2
    if faults.drop:
        repeats[rng.random(n) < faults.drop] = 0
    if (repeats == 1).all():
        return arr.tobytes()
    return np.repeat(arr, repeats).tobytes()


class NoisyLine:
    """The proxy: ``port`` faces the host, ``upstream`` is the device's pty."""

    def __init__(
        self, upstream: str, faults: Faults, direction: Direction = "both", seed: int = 0
    ) -> None:
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, not {direction!r}")
        self.upstream_path = upstream
        self.faults = faults
        self.direction: Direction = direction
        self._rng = np.random.default_rng(seed)
        self._up = os.open(upstream, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            tty.setraw(self._up, termios.TCSANOW)
            self.host = PtyLink()
        except BaseException:
            os.close(self._up)
            raise
        self.port = self.host.port
        self.bytes = {"to-device": 0, "to-host": 0}
        self.blackout = False  #: drop every byte towards the host

    def _damage(self, data: bytes, towards: Direction) -> bytes:
        self.bytes[towards] += len(data)
        if self.blackout and towards == "to-host":
            return b""
        if self.direction not in ("both", towards):
            return data
        return damage(data, self.faults, self._rng)

    def serve(self, stopping: object) -> None:
        """Move bytes both ways until ``stopping()`` is true or the device goes away."""
        assert callable(stopping)
        host_fd, up = self.host.fileno(), self._up
        to_device = bytearray()
        to_host = bytearray()
        while not stopping():
            readers = []
            if len(to_device) < BUFFER_LIMIT:
                readers.append(host_fd)
            if len(to_host) < BUFFER_LIMIT:
                readers.append(up)
            writers = ([up] if to_device else []) + ([host_fd] if to_host else [])
            try:
                readable, writable, _ = select.select(readers, writers, [], 0.1)
            except InterruptedError:  # pragma: no cover - PEP 475 retries
                continue
            if up in readable:
                data = _read(up)
                if data is None:
                    return  # the device is gone: so is the line
                to_host += self._damage(data, "to-host")
            if host_fd in readable:
                data = self.host.read(_BLOCK)
                to_device += self._damage(data, "to-device")
            if up in writable and to_device:
                del to_device[: _write(up, to_device)]
            if host_fd in writable and to_host:
                del to_host[: _write(host_fd, to_host)]

    def info(self) -> dict[str, object]:
        return {
            "port": self.port,
            "upstream": self.upstream_path,
            "pid": os.getpid(),
            "flip": self.faults.flip,
            "drop": self.faults.drop,
            "dup": self.faults.dup,
            "direction": self.direction,
        }

    def close(self) -> None:
        self.host.close()
        if self._up >= 0:
            os.close(self._up)
            self._up = -1


def _read(fd: int) -> bytes | None:
    """Bytes waiting on ``fd`` (``b""`` if none), ``None`` once the other end is gone."""
    try:
        data = os.read(fd, _BLOCK)
    except BlockingIOError:
        return b""
    except OSError as exc:
        if exc.errno == errno.EIO:
            return None
        raise
    return data if data else None


def _write(fd: int, data: bytearray) -> int:
    try:
        return os.write(fd, data)
    except BlockingIOError:
        return 0
    except OSError as exc:
        if exc.errno == errno.EIO:  # nobody on the other end yet: keep the bytes
            return 0
        raise


def run(upstream: str, faults: Faults, direction: Direction = "both", seed: int = 0) -> int:
    """``devicesim line``: print the start-up JSON line, proxy until SIGINT/SIGTERM."""
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    line = NoisyLine(upstream, faults, direction, seed)

    def on_blackout(signum: int, frame: FrameType | None) -> None:
        line.blackout = signum == signal.SIGUSR1

    for s in (signal.SIGUSR1, signal.SIGUSR2):
        previous[s] = signal.signal(s, on_blackout)
    try:
        sys.stdout.write(json.dumps(line.info()) + "\n")
        sys.stdout.flush()
        sys.stdout = sys.stderr
        line.serve(lambda: stop)
    finally:
        line.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
