"""The host's link to the display processor: commands over a serial line, with retries.

``Link.open(url)`` opens a port with pyserial (a device path, ``loop://``, ``socket://``,
``rfc2217://`` ...), identifies the device and then offers one method per command.  All
bytes go through a host-role ``protocol.connection.Connection``; this module only moves
them and keeps time:

- every request waits ``timeout`` seconds for the reply with its sequence number and then
  sends the *same frame* again, at most ``retries`` times (the device answers a
  retransmission from its record, SPEC.md section 2.4), then raises ``LinkTimeoutError``;
- replies with another sequence number (late answers to earlier attempts) are discarded;
- an ``ErrorReply`` raises ``DeviceRejectedError``;
- bulk transfers (bank and LUT loads, bank and frame reads) are split into chunks that fill
  ``profile.max_payload`` and pipelined: up to ``window`` chunks are in flight before their
  replies are read, so the line does not idle for a round trip per chunk.  Only commands
  whose order does not matter are pipelined, because a retried chunk may arrive after the
  chunks that followed it.

One lock serialises requests, so a ``Link`` may be shared between threads that use it one
at a time (the console calls it from a worker thread).

Speed: on a native port (a tty or pty) the link moves bytes on pyserial's descriptor
itself, because pyserial's ``write`` copies the rest of a large buffer after every partial
write; URL handlers go through pyserial's ``read``/``write``.  A frame leaves in one write
call; reads take whatever is waiting.
"""

from __future__ import annotations

import os
import random
import select
import statistics
import threading
import time
import zlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import serial

from protocol import codec
from protocol import commands as c
from protocol.connection import DEFAULT_HISTORY, NEED_DATA, Connection, Received, Rejected
from protocol.profile import Profile
from station.errors import DeviceRejectedError, LinkError, LinkTimeoutError

__all__ = ["Link", "LinkStats", "DEFAULT_TIMEOUT", "DEFAULT_RETRIES", "DEFAULT_WINDOW"]

DEFAULT_TIMEOUT = 1.0  #: seconds to wait for one reply before resending
DEFAULT_RETRIES = 3  #: resends of one frame before giving up
DEFAULT_WINDOW = 8  #: bulk chunks in flight (the device remembers 64 replies)
_POLL = 0.02  #: longest single blocking read, so deadlines are kept to about this
_READ_BLOCK = 1 << 16
_RTT_KEEP = 4096


@dataclass
class LinkStats:
    """Counters of one link; ``rtt`` keeps the last round-trip times in seconds."""

    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    requests: int = 0
    retries: int = 0  #: frames sent again after a timeout
    timeouts: int = 0  #: requests that failed after all retries
    rejected: int = 0  #: received frames the protocol rejected (damaged, unknown)
    stale: int = 0  #: replies discarded because nobody waited for their sequence number
    device_errors: int = 0  #: ErrorReply answers
    rtt: deque[float] = field(default_factory=lambda: deque(maxlen=_RTT_KEEP))

    @property
    def errors(self) -> int:
        """Everything that went wrong: rejected frames, device errors and timeouts."""
        return self.rejected + self.device_errors + self.timeouts

    def rtt_quantile(self, q: float) -> float | None:
        """Round-trip time at quantile ``q`` (0..1) of the kept samples, or ``None``."""
        if not self.rtt:
            return None
        ordered = sorted(self.rtt)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]

    @property
    def rtt_median(self) -> float | None:
        return statistics.median(self.rtt) if self.rtt else None

    @property
    def rtt_p99(self) -> float | None:
        return self.rtt_quantile(0.99)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (round trips in milliseconds)."""
        out: dict[str, Any] = {
            k: getattr(self, k) for k in (
                "bytes_sent", "bytes_received", "frames_sent", "frames_received", "requests",
                "retries", "timeouts", "rejected", "stale", "device_errors", "errors",
            )
        }
        for name, value in (("rtt_median_ms", self.rtt_median), ("rtt_p99_ms", self.rtt_p99)):
            out[name] = None if value is None else value * 1e3
        out["rtt_samples"] = len(self.rtt)
        return out


@dataclass
class _Pending:
    index: int
    command: c.Command
    wire: bytes
    sent: float
    deadline: float
    attempts: int = 1


class Link:
    """A connection to one display processor.

    Use ``Link.open(url)``; the constructor takes an already open pyserial-like port
    (``read``, ``write``, ``in_waiting``, ``timeout``, ``close``) and does not identify.

    Attributes
    ----------
    profile
        The device's ``Profile``, its ``width``/``height`` the frame size now configured.
    identity
        The ``IdentifyReply`` (device name, version, timing, profile).
    stats
        ``LinkStats``.
    """

    def __init__(
        self,
        port: Any,
        *,
        url: str = "",
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
        window: int = DEFAULT_WINDOW,
    ) -> None:
        if timeout <= 0 or retries < 0 or not 1 <= window <= DEFAULT_HISTORY:
            raise ValueError(
                f"need timeout > 0, retries >= 0 and 1 <= window <= {DEFAULT_HISTORY}"
            )
        self._port = port
        self.url = url
        self.timeout = timeout
        self.retries = retries
        self.window = window
        self._conn = Connection("host")
        self._lock = threading.RLock()
        self._seq = random.randrange(0x10000)  # unlike any earlier session's numbers
        self._closed = False
        self.stats = LinkStats()
        self.identity: c.IdentifyReply | None = None
        self.profile: Profile | None = None
        self.last_frame_number: int | None = None
        self._fd = _native_fd(port)
        try:
            port.timeout = min(_POLL, timeout)
        except (AttributeError, ValueError, serial.SerialException):
            pass

    # ------------------------------------------------------------------ opening, closing

    @classmethod
    def open(
        cls,
        url: str,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
        window: int = DEFAULT_WINDOW,
        baudrate: int = 115200,
    ) -> Link:
        """Open ``url`` (a path or pyserial URL) and identify the device.

        Raises
        ------
        LinkError
            The port cannot be opened.
        LinkTimeoutError
            Nothing answered IDENTIFY.
        """
        try:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=min(_POLL, timeout))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {url!r}: {exc}") from None
        try:
            port.set_low_latency_mode(True)
        except (AttributeError, NotImplementedError, OSError, ValueError):
            pass  # ptys, sockets and many adapters do not have it
        link = cls(port, url=url, timeout=timeout, retries=retries, window=window)
        try:
            try:
                port.reset_input_buffer()  # bytes left over from an earlier session
            except (AttributeError, OSError, serial.SerialException):
                pass
            link.identify()
        except BaseException:
            link.close()
            raise
        return link

    def close(self) -> None:
        """Close the port (idempotent)."""
        with self._lock:
            if not self._closed:
                self._closed = True
                try:
                    self._port.close()
                except (OSError, serial.SerialException):
                    pass

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        name = self.identity.device if self.identity else "?"
        return f"<Link {self.url or self._port!r} to {name}{' closed' if self._closed else ''}>"

    # ------------------------------------------------------------------ transport

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def _write(self, wire: bytes) -> None:
        if self._fd is not None:
            self._write_fd(self._fd, wire)
        else:
            try:
                self._port.write(wire)
            except (OSError, serial.SerialException) as exc:
                raise LinkError(f"serial write to {self.url!r} failed: {exc}") from None
        self.stats.bytes_sent += len(wire)
        self.stats.frames_sent += 1

    def _write_fd(self, fd: int, wire: bytes) -> None:
        """Write all of ``wire`` to a native port without pyserial's per-piece copies.

        While the line is full, replies that arrive are read into the connection, so the
        host and the device can never both wait for each other to read.
        """
        view = memoryview(wire)
        limit = self.timeout * (self.retries + 1)
        deadline = time.perf_counter() + limit
        try:
            while True:
                try:
                    view = view[os.write(fd, view) :]
                except BlockingIOError:
                    pass
                if not view:
                    break
                # a partial write means the line is full: wait instead of failing a write
                readable, writable, _ = select.select([fd], [fd], [], _POLL)
                if readable:
                    try:
                        self._receive(os.read(fd, _READ_BLOCK))
                    except BlockingIOError:
                        pass
                if writable:
                    deadline = time.perf_counter() + limit
                elif time.perf_counter() > deadline:
                    self.stats.timeouts += 1
                    raise LinkTimeoutError(
                        f"the device at {self.url!r} has not read the line for {limit:g} s"
                    )
        except OSError as exc:
            raise LinkError(f"serial write to {self.url!r} failed: {exc}") from None

    def _receive(self, data: bytes) -> None:
        self.stats.bytes_received += len(data)
        self._conn.receive_data(data)

    def _read(self) -> bytes:
        """Some received bytes, or ``b""`` after at most about ``_POLL`` seconds."""
        try:
            if self._fd is not None:
                readable, _, _ = select.select([self._fd], [], [], _POLL)
                data: bytes = os.read(self._fd, _READ_BLOCK) if readable else b""
            else:
                waiting = self._port.in_waiting
                data = self._port.read(waiting or 1)
        except BlockingIOError:
            return b""
        except (OSError, serial.SerialException) as exc:
            raise LinkError(f"serial read from {self.url!r} failed: {exc}") from None
        return data

    def _exchange(self, commands: Sequence[c.Command], window: int = 1) -> list[c.Reply]:
        """Send ``commands``, up to ``window`` in flight, and return their replies in order.

        An ``ErrorReply`` raises ``DeviceRejectedError`` once every command in flight has
        been answered, so no late reply of this batch is left to confuse the next request.
        """
        with self._lock:
            if self._closed:
                raise LinkError("the link is closed")
            replies: list[c.Reply | None] = [None] * len(commands)
            pending: dict[int, _Pending] = {}
            failure: c.ErrorReply | None = None
            index = 0
            while index < len(commands) or pending:
                while index < len(commands) and len(pending) < window and failure is None:
                    seq = self._next_seq()
                    try:
                        wire = self._conn.send(seq, commands[index])
                    except ValueError as exc:  # EncodeError: a command too long, ...
                        raise ValueError(f"cannot send {commands[index]!r}: {exc}") from None
                    now = time.perf_counter()
                    pending[seq] = _Pending(index, commands[index], wire, now,
                                            now + self.timeout)
                    self._write(wire)
                    self.stats.requests += 1
                    index += 1
                if not pending:
                    break
                for seq, reply in self._collect(pending):
                    item = pending.pop(seq)
                    replies[item.index] = reply
                    if isinstance(reply, c.ErrorReply) and failure is None:
                        failure = reply
            if failure is not None:
                raise DeviceRejectedError(failure.code, failure.message)
            return replies  # type: ignore[return-value]

    def _collect(self, pending: dict[int, _Pending]) -> list[tuple[int, c.Reply]]:
        """Read until at least one pending request is answered; resend on timeouts."""
        done = self._drain(pending)  # replies read while writing
        while not done:
            data = self._read()
            if data:
                self._receive(data)
                done = self._drain(pending)
                if done:
                    break
            now = time.perf_counter()
            for seq, item in pending.items():
                if now < item.deadline:
                    continue
                if item.attempts > self.retries:
                    self.stats.timeouts += 1
                    raise LinkTimeoutError(
                        f"no reply to {type(item.command).__name__} (seq {seq}) from "
                        f"{self.url or 'the device'} after {item.attempts} attempts of "
                        f"{self.timeout:g} s"
                    )
                item.attempts += 1
                item.sent = now
                item.deadline = now + self.timeout
                self.stats.retries += 1
                self._write(item.wire)
        return done

    def _drain(self, pending: dict[int, _Pending]) -> list[tuple[int, c.Reply]]:
        done: list[tuple[int, c.Reply]] = []
        while (event := self._conn.next_event()) is not NEED_DATA:
            if isinstance(event, Rejected):
                self.stats.rejected += 1
                continue
            assert isinstance(event, Received)
            self.stats.frames_received += 1
            item = pending.get(event.seq)
            if item is None or any(seq == event.seq for seq, _ in done):
                self.stats.stale += 1
                continue
            reply = event.message
            assert isinstance(reply, c.Reply)
            if not codec.is_reply_to(item.command, reply):
                raise LinkError(
                    f"protocol violated: {type(reply).__name__} is no reply to "
                    f"{type(item.command).__name__} (seq {event.seq})"
                )
            if isinstance(reply, c.ErrorReply):
                self.stats.device_errors += 1
            self.stats.rtt.append(time.perf_counter() - item.sent)
            done.append((event.seq, reply))
        return done

    # ------------------------------------------------------------------ generic requests

    def send(self, command: c.Command) -> c.Reply:
        """Send one command and return its reply.

        Raises
        ------
        DeviceRejectedError
            The device answered with an ``ErrorReply``.
        LinkTimeoutError
            No reply after all retries.
        """
        return self._exchange([command])[0]

    def send_many(self, commands: Sequence[c.Command]) -> list[c.Reply]:
        """Send commands pipelined (``window`` in flight) and return their replies in order.

        Only for commands whose order does not matter (loads to distinct places, reads):
        a retried command may be executed after the ones sent behind it.
        """
        return self._exchange(commands, self.window)

    def _expect(self, reply: c.Reply, kind: type[Any]) -> Any:
        if not isinstance(reply, kind):  # pragma: no cover - checked by is_reply_to
            raise LinkError(f"expected {kind.__name__}, got {type(reply).__name__}")
        return reply

    def _profile(self) -> Profile:
        if self.profile is None:
            self.identify()
        assert self.profile is not None
        return self.profile

    # ------------------------------------------------------------------ one method per command

    def identify(self) -> c.IdentifyReply:
        """Ask the device who it is; updates ``identity``, ``profile`` and the payload limit."""
        with self._lock:
            reply = self._expect(self.send(c.Identify()), c.IdentifyReply)
            if not isinstance(reply.profile, Profile):  # pragma: no cover - codec builds one
                raise LinkError("IDENTIFY reply without a profile")
            self.identity = reply
            self.profile = reply.profile
            self._conn.max_payload = reply.profile.max_payload
            return reply  # type: ignore[no-any-return]

    def reset(self, width: int = 0, height: int = 0) -> None:
        """Reset the device; a non-zero size configures a new frame size (SPEC.md §1)."""
        with self._lock:
            self.send(c.Reset(width, height))
            if width and height:
                self.profile = self._profile().with_size(width, height)
            else:
                self.identify()  # a 0 kept the device's current width or height: ask

    def status(self) -> c.StatusReply:
        return self._expect(self.send(c.Status()), c.StatusReply)  # type: ignore[no-any-return]

    def commit(self) -> int:
        """Commit the staged state; returns the first frame that shows it."""
        return int(self._expect(self.send(c.Commit()), c.CommitReply).frame)

    def trigger_pass(self, processor: int) -> int:
        """Run one pass of ``processor``; returns the frame during which it ran."""
        return int(self._expect(self.send(c.TriggerPass(processor)), c.PassReply).frame)

    def set_selector(
        self, processor: int, path: int, source: c.Source, index: int = 0, index2: int = 0
    ) -> None:
        self.send(c.SetSelector(processor, path, c.Source(source), index, index2))

    def set_alu(self, processor: int, op: c.AluOp, shift: int = 0) -> None:
        self.send(c.SetAlu(processor, c.AluOp(op), shift))

    def set_routing(
        self, processor: int, route: c.Route, channel: int = 0, bank: int = 0
    ) -> None:
        self.send(c.SetRouting(processor, c.Route(route), channel, bank))

    def set_display(
        self, mode: c.DisplayMode, processor: int = 0, banks: Sequence[int] = (0, 0, 0)
    ) -> None:
        b = tuple(int(x) for x in banks)
        if len(b) != 3:
            raise ValueError("set_display needs three banks (R, G, B)")
        self.send(c.SetDisplay(c.DisplayMode(mode), processor, (b[0], b[1], b[2])))

    def bank_checksum(self, bank: int) -> int:
        """CRC-32 of the whole of ``bank`` as the device holds it."""
        return int(self._expect(self.send(c.BankChecksum(bank)), c.ChecksumReply).crc)

    # ------------------------------------------------------------------ bulk transfers

    def _chunk(self, kind: type[Any]) -> int:
        return codec.max_data(kind, self._profile().max_payload)

    def load_bank(
        self, bank: int, data: bytes | bytearray | memoryview | np.ndarray, *,
        offset: int = 0, verify: bool = True,
    ) -> None:
        """Write ``data`` into ``bank`` from byte ``offset``, in pipelined chunks.

        With ``verify`` (which needs the whole bank, ``offset`` 0) the device's
        BANK_CHECKSUM must equal the CRC-32 of ``data``; on a mismatch the bank is loaded
        once more, then ``LinkError`` is raised.
        """
        view = _byte_view(data)
        with self._lock:
            size = self._profile().width * self._profile().height
            if verify and (offset != 0 or len(view) != size):
                raise ValueError(
                    f"verify needs the whole bank ({size} bytes from offset 0), "
                    f"got {len(view)} bytes at offset {offset}"
                )
            step = self._chunk(c.LoadBank)
            chunks = [
                c.LoadBank(bank, offset + start, bytes(view[start : start + step]))
                for start in range(0, len(view), step)
            ]
            self.send_many(chunks)
            if not verify:
                return
            expected = zlib.crc32(view)
            got = self.bank_checksum(bank)
            if got != expected:  # once more, in case a chunk was damaged after its ACK
                self.send_many(chunks)
                got = self.bank_checksum(bank)
            if got != expected:
                raise LinkError(
                    f"bank {bank} checksum 0x{got:08X} != 0x{expected:08X} of the data sent, "
                    "after loading it twice"
                )

    def read_bank(self, bank: int, offset: int = 0, length: int | None = None) -> bytes:
        """Read ``length`` bytes (default: to the end) of ``bank`` from ``offset``."""
        with self._lock:
            size = self._profile().width * self._profile().height
            length = size - offset if length is None else length
            step = self._chunk(c.BankData)
            requests = [c.ReadBank(bank, offset + start, min(step, length - start))
                        for start in range(0, length, step)]
            out = bytearray(length)
            for request, reply in zip(requests, self.send_many(requests), strict=True):
                data = self._expect(reply, c.BankData)
                if (data.bank, data.offset, len(data.data)) != (
                    request.bank, request.offset, request.length
                ):
                    raise LinkError(f"BANK_DATA does not match {request!r}")
                start = request.offset - offset
                out[start : start + request.length] = data.data
            return bytes(out)

    def read_frame(self) -> np.ndarray:
        """The displayed frame as an ``(height, width, 3)`` uint8 array.

        The frame is read in chunks; if the chunks come from different video frames, the
        result is checked against STATUS's CRC of the displayed frame and read again if the
        picture changed meanwhile.
        """
        with self._lock:
            profile = self._profile()
            h, w = profile.height, profile.width
            length = h * w * 3
            step = self._chunk(c.FrameData)
            requests = [c.ReadFrame(start, min(step, length - start))
                        for start in range(0, length, step)]
            for _ in range(self.retries + 1):
                out = bytearray(length)
                frames = set()
                for request, reply in zip(requests, self.send_many(requests), strict=True):
                    data = self._expect(reply, c.FrameData)
                    if (data.offset, len(data.data)) != (request.offset, request.length):
                        raise LinkError(f"FRAME_DATA does not match {request!r}")
                    out[request.offset : request.offset + request.length] = data.data
                    frames.add(data.frame)
                if len(frames) <= 1 or self.status().frame_crc == zlib.crc32(out):
                    self.last_frame_number = max(frames) if frames else None
                    return np.frombuffer(out, dtype=np.uint8).reshape(h, w, 3)
            raise LinkError("the displayed frame kept changing while it was read")

    def load_lut(
        self, kind: c.LutKind, processor: int, index: int, values: Any, offset: int = 0
    ) -> None:
        """Stage LUT entries ``offset ..`` of one LUT.

        ``values``: integers, int16 range for ``LutKind.INPUT``, 0..255 for
        ``LutKind.OUTPUT``; values outside it raise ``ValueError`` (they are not wrapped).
        """
        kind = c.LutKind(kind)
        array = np.asarray(values)
        if array.ndim != 1 or not (array.size == 0 or np.issubdtype(array.dtype, np.integer)):
            raise ValueError("LUT values must be a 1-D sequence of integers")
        wire_dtype: np.dtype[Any]
        if kind == c.LutKind.INPUT:
            lo, hi, wire_dtype = -32768, 32767, np.dtype("<i2")
        else:
            lo, hi, wire_dtype = 0, 255, np.dtype("u1")
        if array.size and (array.min() < lo or array.max() > hi):
            raise ValueError(f"{kind.name} LUT values must lie in {lo}..{hi}")
        raw = array.astype(wire_dtype).tobytes()
        per_chunk = self._chunk(c.LoadLut) // wire_dtype.itemsize
        step = per_chunk * wire_dtype.itemsize
        chunks = [
            c.LoadLut(kind, processor, index, offset + start // wire_dtype.itemsize,
                      raw[start : start + step])
            for start in range(0, len(raw), step)
        ]
        self.send_many(chunks)


def _native_fd(port: Any) -> int | None:
    """The descriptor of a native POSIX serial port (a tty or pty), else ``None``.

    pyserial's own ``write`` copies the rest of the buffer after every partial write and
    its ``read`` copies twice; on the descriptor (opened non-blocking by pyserial) the link
    moves bulk data without either.  URL handlers (``socket://``, ``loop://`` ...) keep
    going through pyserial.
    """
    posix = getattr(serial, "serialposix", None)
    if posix is None or not isinstance(port, posix.Serial):
        return None
    try:
        fd = port.fileno()
    except (AttributeError, OSError, serial.SerialException):
        return None
    return fd if isinstance(fd, int) else None


def _byte_view(data: bytes | bytearray | memoryview | np.ndarray) -> memoryview:
    """The bytes of ``data`` without copying; arrays must be uint8."""
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ValueError(f"bank data must be uint8, not {data.dtype}")
        data = np.ascontiguousarray(data)
    view = memoryview(data)  # type: ignore[arg-type]
    return view.cast("B") if view.format != "B" or view.ndim != 1 else view
