"""A small fake display processor for the link tests, with a fault manipulator.

It is not the emulator (devicesim is tested on its own): it keeps banks, a frame counter,
a session (the device-role ``Connection`` opens one at every IDENTIFY and refuses stale
tokens) and a state generation, answers every command through the connection and can
drop, delay, damage or refuse replies on request, like pymodbus's null modem with a
manipulator.  Transports: ``FakePort`` (in-process: the device runs in the writer's
thread, replies wait for the link's reader like bytes on a line), ``SocketServer``
(``socket://`` through pyserial) and ``PtyServer`` (a real pseudo-terminal).
"""

from __future__ import annotations

import errno
import os
import select
import socket
import threading
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import serial

from protocol import commands as c
from protocol.connection import NEED_DATA, Connection, Duplicate, Received, Rejected
from protocol.profile import PROFILES, Profile

TINY = replace(
    PROFILES["gmr270"],
    name="tiny",
    width=64,
    height=32,
    max_width=128,
    max_height=64,
    banks=4,
    max_payload=256,
)


@dataclass
class Faults:
    """What the device does wrong next; counters count down as they act."""

    drop_commands: int = 0  #: ignore the next N received frames' bytes entirely
    drop_replies: int = 0  #: execute, but do not send the next N replies
    damage_replies: int = 0  #: flip a byte in the next N replies
    hold_reply: int = 0  #: keep the next reply back and send it ``release_after`` calls later
    release_after: int = 2
    garbage_before_reply: bytes = b""
    corrupt_bank_loads: int = 0  #: after the next N bank loads, spoil one byte of the bank
    batch: int = 0  #: hold replies until this many are due, then send them all (once)
    longest_frame: int = 0  #: frames (wire bytes) longer than this are lost (0: none)
    _held: list[tuple[int, bytes]] = field(default_factory=list)
    _batched: list[bytes] = field(default_factory=list)


class FakeDevice:
    """Banks, LUTs and a frame counter behind a device-role ``Connection``."""

    def __init__(self, profile: Profile = TINY) -> None:
        self.profile = profile
        self.conn = Connection("device", max_payload=profile.max_payload)
        self.faults = Faults()
        self.executed: Counter[type] = Counter()
        self.seen: list[tuple[int, c.Command]] = []  # (seq, command) of every valid frame
        self.luts: dict[tuple[int, int, int], bytearray] = {}
        self.frame = 100
        self.display = (0, 1, 2)
        self.calls = 0
        self.generation = 0  #: successful state-changing commands (SPEC.md 2.6)
        self._reset(0, 0)

    @property
    def session(self) -> int:
        return self.conn.session or 0

    def _reset(self, width: int, height: int) -> None:
        """As SPEC section 1 says: a 0 keeps the current width or height."""
        self.profile = self.profile.with_size(
            width or self.profile.width, height or self.profile.height
        )
        self.banks = [
            bytearray(self.profile.width * self.profile.height) for _ in range(self.profile.banks)
        ]

    def rgb(self) -> bytes:
        """The displayed frame: three banks interleaved as R, G, B."""
        out = bytearray(len(self.banks[0]) * 3)
        for ch, bank in enumerate(self.display):
            out[ch::3] = self.banks[bank]
        return bytes(out)

    def handle(self, cmd: c.Command) -> c.Reply:  # noqa: C901 - one branch per command
        p = self.profile
        size = p.width * p.height
        if isinstance(cmd, c.Identify):
            return c.IdentifyReply("fake", "0.0", "fast", p, self.session, self.generation)
        if isinstance(cmd, c.Reset):
            self._reset(cmd.width, cmd.height)
            return c.Ack()
        if isinstance(cmd, c.Status):
            return c.StatusReply(
                self.frame,
                zlib.crc32(self.rgb()),
                False,
                False,
                self.conn.frames_rejected,
                self.session,
                self.generation,
            )
        if isinstance(cmd, c.LoadBank | c.ReadBank | c.BankChecksum) and cmd.bank >= p.banks:
            return c.ErrorReply(c.ErrorCode.OUT_OF_RANGE, f"bank {cmd.bank} >= {p.banks}")
        if isinstance(cmd, c.LoadBank):
            if cmd.offset + len(cmd.data) > size:
                return c.ErrorReply(c.ErrorCode.OUT_OF_RANGE, "beyond the bank")
            self.banks[cmd.bank][cmd.offset : cmd.offset + len(cmd.data)] = cmd.data
            if self.faults.corrupt_bank_loads and cmd.offset + len(cmd.data) == size:
                self.faults.corrupt_bank_loads -= 1
                self.banks[cmd.bank][0] ^= 0xFF
            return c.Ack()
        if isinstance(cmd, c.ReadBank):
            return c.BankData(
                cmd.bank,
                cmd.offset,
                bytes(self.banks[cmd.bank][cmd.offset : cmd.offset + cmd.length]),
            )
        if isinstance(cmd, c.BankChecksum):
            return c.ChecksumReply(zlib.crc32(self.banks[cmd.bank]))
        if isinstance(cmd, c.LoadLut):
            lut = self.luts.setdefault((cmd.kind, cmd.processor, cmd.index), bytearray())
            width = 2 if cmd.kind == c.LutKind.INPUT else 1
            start = cmd.offset * width
            lut.extend(bytes(max(0, start + len(cmd.data) - len(lut))))
            lut[start : start + len(cmd.data)] = cmd.data
            return c.Ack()
        if isinstance(cmd, c.SetDisplay):
            self.display = cmd.banks
            return c.Ack()
        if isinstance(cmd, c.SetSelector | c.SetAlu | c.SetRouting):
            return c.Ack()
        if isinstance(cmd, c.Commit):
            self.frame += 1
            return c.CommitReply(self.frame)
        if isinstance(cmd, c.TriggerPass):
            self.frame += 1
            return c.PassReply(self.frame)
        if isinstance(cmd, c.ReadFrame):
            self.frame += 1  # frames go by while a frame is read in chunks
            return c.FrameData(
                self.frame, cmd.offset, self.rgb()[cmd.offset : cmd.offset + cmd.length]
            )
        return c.ErrorReply(c.ErrorCode.UNSUPPORTED, type(cmd).__name__)

    def receive(self, data: bytes) -> bytes:
        """Bytes in, reply bytes out (faults applied)."""
        self.calls += 1
        f = self.faults
        if f.drop_commands:
            f.drop_commands -= 1
            return b""
        if f.longest_frame and len(data) > f.longest_frame:
            return b""
        self.conn.receive_data(data)
        out = bytearray()
        while (event := self.conn.next_event()) is not NEED_DATA:
            if isinstance(event, Received):
                assert isinstance(event.message, c.Command)
                self.seen.append((event.seq, event.message))
                self.executed[type(event.message)] += 1
                answer = self.handle(event.message)
                if not isinstance(answer, c.ErrorReply) and c.changes_state(event.message):
                    self.generation = (self.generation + 1) % (1 << 32)
                reply = self.conn.answer(event, answer)
            elif isinstance(event, Duplicate):
                self.seen.append((event.seq, event.message))
                reply = event.reply
            else:
                assert isinstance(event, Rejected)
                if event.error_code is None:
                    continue
                reply = self.conn.answer(event, c.ErrorReply(event.error_code, str(event.error)))
            out += self._outgoing(reply)
        if f.batch:
            f._batched.append(bytes(out))
            if len(f._batched) < f.batch:
                return b""
            f.batch = 0
            out = bytearray(b"".join(f._batched))
            f._batched.clear()
        ready = [w for n, w in f._held if n <= self.calls]
        f._held = [(n, w) for n, w in f._held if n > self.calls]
        return b"".join(ready) + bytes(out)

    def _outgoing(self, reply: bytes) -> bytes:
        f = self.faults
        if f.drop_replies:
            f.drop_replies -= 1
            return b""
        if f.hold_reply:
            f.hold_reply -= 1
            f._held.append((self.calls + f.release_after, reply))
            return b""
        if f.damage_replies:
            f.damage_replies -= 1
            spoilt = bytearray(reply)
            spoilt[len(spoilt) // 2] = spoilt[len(spoilt) // 2] % 255 + 1  # still non-zero
            reply = bytes(spoilt)
        if f.garbage_before_reply:
            reply = f.garbage_before_reply + reply
        return reply


class PipePort:
    """A pyserial-like port whose far end is a function from bytes written to reply bytes.

    ``write`` runs the far end in the writer's thread (one writer at a time); ``read``
    waits up to ``timeout`` seconds for reply bytes like pyserial's, and ``cancel_read``
    wakes it.  ``hang_up()`` makes the line fail like a pty whose device died (EIO).
    """

    def __init__(self, far: Callable[[bytes], bytes]) -> None:
        self._far = far
        self.timeout: float | None = 0.05
        self._rx = bytearray()
        self._cond = threading.Condition()
        self._far_lock = threading.Lock()
        self._cancelled = False
        self._hung_up = False
        self.is_open = True
        self.writes: list[bytes] = []

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise serial.PortNotOpenError()
        if self._hung_up:
            raise OSError(errno.EIO, "Input/output error")
        with self._far_lock:
            self.writes.append(bytes(data))
            out = self._far(bytes(data))
        if out:
            with self._cond:
                self._rx += out
                self._cond.notify_all()
        return len(data)

    def read(self, size: int = 1) -> bytes:
        with self._cond:
            if not self._rx and not self._cancelled and not self._hung_up:
                self._cond.wait(self.timeout)
            if self._hung_up:
                raise serial.SerialException("read failed: [Errno 5] Input/output error")
            self._cancelled = False
            out = bytes(self._rx[:size])
            del self._rx[:size]
            return out

    def cancel_read(self) -> None:
        with self._cond:
            self._cancelled = True
            self._cond.notify_all()

    def reset_input_buffer(self) -> None:
        with self._cond:
            self._rx.clear()

    def hang_up(self) -> None:
        with self._cond:
            self._hung_up = True
            self._cond.notify_all()

    def close(self) -> None:
        self.is_open = False
        self.cancel_read()


class FakePort(PipePort):
    """A ``PipePort`` wired to a ``FakeDevice``."""

    def __init__(self, device: FakeDevice) -> None:
        super().__init__(device.receive)
        self.device = device


class _Server:
    """Runs a ``FakeDevice`` on a file descriptor or socket in a thread."""

    def __init__(self, device: FakeDevice) -> None:
        self.device = device
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _recv(self) -> bytes:  # pragma: no cover - overridden
        raise NotImplementedError

    def _send(self, data: bytes) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _fileno(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fileno()], [], [], 0.02)
            if not ready:
                continue
            try:
                data = self._recv()
            except OSError:
                return
            if not data:
                return
            out = self.device.receive(data)
            if out:
                self._send(out)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        assert not self._thread.is_alive()


class SocketServer(_Server):
    """The fake device on a TCP port of localhost, for ``socket://127.0.0.1:PORT``."""

    def __init__(self, device: FakeDevice) -> None:
        super().__init__(device)
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self._listener.getsockname()[1]}"
        self._sock: socket.socket | None = None
        self._accepted = threading.Event()
        self._thread.start()

    def _fileno(self) -> int:
        if self._sock is None:
            return self._listener.fileno()
        return self._sock.fileno()

    def _recv(self) -> bytes:
        if self._sock is None:
            self._sock, _ = self._listener.accept()
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return b"\x00"  # a harmless empty frame boundary
        return self._sock.recv(1 << 16)

    def _send(self, data: bytes) -> None:
        assert self._sock is not None
        self._sock.sendall(data)

    def stop(self) -> None:
        super().stop()
        if self._sock is not None:
            self._sock.close()
        self._listener.close()


class PtyServer(_Server):
    """The fake device on the master side of a pseudo-terminal; ``path`` is the slave."""

    def __init__(self, device: FakeDevice) -> None:
        super().__init__(device)
        self._master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)
        self._thread.start()

    def _fileno(self) -> int:
        return self._master

    def _recv(self) -> bytes:
        return os.read(self._master, 1 << 16)

    def _send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            _, writable, _ = select.select([], [self._master], [], 1.0)
            if writable:
                view = view[os.write(self._master, view) :]

    def stop(self) -> None:
        """Stop serving and close both ends of the pty (idempotent), as a device that
        dies does: the host's side then reads EIO."""
        if self._master < 0:
            return
        super().stop()
        os.close(self._master)
        os.close(self._slave)
        self._master = self._slave = -1
