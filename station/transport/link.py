"""The host's link to the display processor: commands over a serial line that may be bad.

``Link.open(url)`` opens a port with pyserial's ``serial_for_url`` (a device path,
``loop://``, ``socket://``, ``rfc2217://`` ...), exclusively, identifies the device and then
offers one method per command.  All bytes go through a host-role
``protocol.connection.Connection``; this module moves them and keeps time:

- **One reader per port.** A reader thread owns the receiving side (pyserial's
  ``ReaderThread`` and ``Protocol`` split): it feeds the connection and hands each reply to
  the request waiting for its sequence number.  It runs while requests wait (and
  ``READER_IDLE`` seconds more), stops on ``close``, and an idle link holds no thread.  A
  reply nobody waits for (a late answer to an attempt already answered, or to a chunk given
  up) is counted and discarded, never taken for another request's.  Requests may come from
  several threads at once; frames leave whole, one writer at a time.
- **Retransmission.** A request not answered within its timeout is sent again as the *same
  frame* (same ``seq``: the device answers it from its record, SPEC.md section 2.4, so a
  pass runs once).  The device answers in order, so a reply to a later request means every
  earlier unanswered one was lost: it is sent again at once, without waiting.
- **Adaptive transfer.** Bulk data (bank and LUT loads, bank and frame reads) is cut into
  chunks whose size halves on a loss and grows by ``CHUNK_STEP`` on each success, between
  ``MAX_CHUNK`` and ``MIN_CHUNK`` (TCP's and ZMODEM's additive increase, multiplicative
  decrease), so a noisy line settles at chunks that mostly get through.  A chunk lost while
  much larger than the current size is cut again (new sequence numbers; loading or reading
  the same bytes twice is harmless).  Timeouts follow from the bytes ahead on the line, the
  line's measured rate (at most the baud rate of a real port, 115200 baud = 11.5 KB/s) and
  each command's measured service time; a request gives up ``timeout`` seconds after the
  time its bytes needed, not after a count of resends.
- **Sessions.** The device hands out a session token at every IDENTIFY (the connection
  stamps it on every later command) and counts state changes in a generation.  The link
  predicts the generation from what it had acknowledged, so ``device_changed()`` (one
  STATUS) tells whether anyone else drove, reset or restarted the device.  A command
  refused as STALE_SESSION raises ``SessionLostError``.
- **Failure.** EIO, a hang-up or a device that stops answering raise ``DeviceGoneError``
  once; later calls fail at once until ``reconnect()``.
"""

from __future__ import annotations

import os
import random
import stat
import statistics
import threading
import time
import zlib
from collections import OrderedDict, deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import serial

from protocol import codec
from protocol import commands as c
from protocol.connection import DEFAULT_HISTORY, NEED_DATA, Connection, Received, Rejected
from protocol.profile import Profile
from station.errors import (
    DeviceGoneError,
    DeviceRejectedError,
    LinkError,
    LinkTimeoutError,
    PortBusyError,
    SessionLostError,
)
from station.transport.bulk import BulkJob
from station.transport.pacing import (
    CHUNK_STEP,
    IN_FLIGHT,
    MAX_CHUNK,
    MIN_CHUNK,
    MIN_RTO,
    Pacer,
)

__all__ = [
    "Link",
    "LinkStats",
    "SerialPort",
    "DEFAULT_TIMEOUT",
    "DEFAULT_RETRIES",
    "DEFAULT_WINDOW",
    "MAX_CHUNK",
    "MIN_CHUNK",
    "CHUNK_STEP",
    "READER_IDLE",
]

DEFAULT_TIMEOUT = 5.0  #: seconds a request may go unanswered (beyond its transfer time)
DEFAULT_RETRIES = 100_000  #: resends of one frame; the timeout is what bounds retrying
DEFAULT_WINDOW = 8  #: bulk chunks in flight (more when chunks are small)
MAX_BACKOFF = 16.0  #: repeated timeouts of one frame stretch its wait up to this factor
READER_IDLE = 0.25  #: seconds the reader thread outlives the last request
_POLL = 0.05  #: reader's longest blocking read, so it notices ``close`` within this
_GENERATIONS = 1 << 32
_REPLY_OVERHEAD = 24  #: wire bytes of a reply around its data (frame, COBS, header)
_RTT_KEEP = 4096
_PTY_MAJORS = range(136, 144)  #: Linux Unix98 pty slaves (no baud rate: as fast as memory)


class SerialPort(Protocol):
    """What the link needs of a port: pyserial's ``Serial`` or anything like it.

    ``read`` waits up to ``timeout`` seconds for at least one byte.  A port may also offer
    ``cancel_read()`` (wakes a blocked ``read``), ``write_timeout`` and
    ``reset_input_buffer()``; the link uses them when they are there.
    """

    timeout: float | None

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


Opener = Callable[[str], SerialPort]


@dataclass
class LinkStats:
    """Counters of one link; ``rtt`` keeps the last round-trip times in seconds."""

    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    requests: int = 0
    retries: int = 0  #: frames sent again (after a timeout or a reply that overtook them)
    overtaken: int = 0  #: losses found because a later reply came first (no timeout waited)
    spurious: int = 0  #: timeouts proved needless (the device was busy, not the line bad)
    resplits: int = 0  #: lost chunks cut again into smaller ones
    timeouts: int = 0  #: requests that failed because nothing answered in time
    rejected: int = 0  #: received frames the protocol rejected (damaged, unknown)
    stale: int = 0  #: replies discarded because nobody waited for their sequence number
    device_errors: int = 0  #: ErrorReply answers
    chunk: int = MAX_CHUNK  #: bulk chunk size now
    chunk_min: int = MAX_CHUNK  #: smallest bulk chunk size reached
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
            k: getattr(self, k)
            for k in (
                "bytes_sent",
                "bytes_received",
                "frames_sent",
                "frames_received",
                "requests",
                "retries",
                "overtaken",
                "spurious",
                "resplits",
                "timeouts",
                "rejected",
                "stale",
                "device_errors",
                "errors",
                "chunk",
                "chunk_min",
            )
        }
        for name, value in (("rtt_median_ms", self.rtt_median), ("rtt_p99_ms", self.rtt_p99)):
            out[name] = None if value is None else value * 1e3
        out["rtt_samples"] = len(self.rtt)
        return out


@dataclass(eq=False)
class _Request:
    """One frame waiting for its reply (the future the reader thread completes)."""

    seq: int
    command: c.Command
    wire: bytes
    wake: threading.Event
    job: BulkJob
    start: int
    length: int
    cut: bool  #: a part cut at the chunk size (losses and successes steer the size)
    issued: float
    mark: int  #: bytes the link had moved when it was first sent (for the rate)
    give_up: float = 0.0
    sent: float = 0.0
    deadline: float = 0.0
    tx: int = 0  #: line order of its latest transmission
    first_tx: int = 0
    attempts: int = 0
    backoff: float = 1.0
    overtaken: bool = False
    timeouts: int = 0  #: times it was resent because nothing came in time
    shrank: bool = False  #: its loss made the chunks smaller
    reply: c.Reply | None = None
    error: LinkError | None = None


class _Gate:
    """Many requests at once, or one thread alone (IDENTIFY: the session changes)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._shared = 0
        self._owner: int | None = None
        self._depth = 0
        self._mine = threading.local()

    def _own_shared(self) -> int:
        return int(getattr(self._mine, "count", 0))

    @contextmanager
    def shared(self) -> Iterator[None]:
        me = threading.get_ident()
        with self._cond:
            while self._owner is not None and self._owner != me:
                self._cond.wait()
            self._shared += 1
            self._mine.count = self._own_shared() + 1
        try:
            yield
        finally:
            with self._cond:
                self._shared -= 1
                self._mine.count = self._own_shared() - 1
                self._cond.notify_all()

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        me = threading.get_ident()
        with self._cond:
            if self._owner == me:
                self._depth += 1
            else:
                while self._owner is not None:
                    self._cond.wait()
                self._owner, self._depth = me, 1
                while self._shared - self._own_shared() > 0:
                    self._cond.wait()
        try:
            yield
        finally:
            with self._cond:
                self._depth -= 1
                if self._depth == 0:
                    self._owner = None
                self._cond.notify_all()


# ---------------------------------------------------------------------- the link


class Link:
    """A connection to one display processor.

    Use ``Link.open(url)``; the constructor takes an already open port (see
    ``SerialPort``), starts the reader thread and does not identify.

    Parameters
    ----------
    port
        The open port.
    url
        Where it is (for messages, and for ``reconnect``).
    timeout
        Seconds a request may go unanswered beyond the time its bytes need on the line;
        then ``LinkTimeoutError`` (a ``DeviceGoneError``).  Resends in between are free.
    retries
        At most this many resends of one frame (``None``: only the timeout bounds them).
    window
        Bulk chunks in flight (more when chunks are small).
    line_rate
        Bytes per second of a real line (baud / 10), the ceiling of the measured rate;
        ``None`` for ptys, sockets and in-process ports.
    opener
        Opens a port for ``reconnect`` (``Link.open`` gives the pyserial one).

    Attributes
    ----------
    profile
        The device's ``Profile``, its ``width``/``height`` the frame size now configured.
    identity
        The ``IdentifyReply`` (device name, version, timing, profile, session).
    stats
        ``LinkStats``.
    """

    def __init__(
        self,
        port: SerialPort,
        *,
        url: str = "",
        timeout: float = DEFAULT_TIMEOUT,
        retries: int | None = None,
        window: int = DEFAULT_WINDOW,
        line_rate: float | None = None,
        opener: Opener | None = None,
    ) -> None:
        if timeout <= 0 or (retries is not None and retries < 0) or not 1 <= window <= IN_FLIGHT:
            raise ValueError(f"need timeout > 0, retries >= 0 and 1 <= window <= {IN_FLIGHT}")
        self.url = url
        self.timeout = timeout
        self.retries = retries
        self.window = window
        self._pace = Pacer(line_rate)
        self._opener = opener
        self._lock = threading.Lock()  # pending requests, counters, estimates
        self._write_lock = threading.Lock()  # one frame on the line at a time
        self._conn_lock = threading.Lock()  # the sans-I/O connection
        self._slots = threading.Semaphore(IN_FLIGHT)
        self._gate = _Gate()
        self._seq = random.randrange(0x10000)  # unlike any earlier session's numbers
        self.stats = LinkStats()
        self.identity: c.IdentifyReply | None = None
        self.profile: Profile | None = None
        self.last_frame_number: int | None = None
        self._closed = False
        self._attach(port)

    def _attach(self, port: SerialPort) -> None:
        """Start using ``port``: a fresh connection, estimates and reader thread."""
        self._port = port
        self._conn = Connection("host")
        self._pending: dict[int, _Request] = {}
        #: sequence number -> command of requests given up (a late ACK still counts)
        self._abandoned: OrderedDict[int, _Request] = OrderedDict()
        #: requests answered after a timeout: a second reply proves the timeout spurious
        self._resent: OrderedDict[int, _Request] = OrderedDict()
        self._gone: str | None = None
        self._token: int | None = None  #: the session our own IDENTIFY opened
        self._generation = 0
        self._uncertain = 0  #: state-changing commands given up: done or not, we cannot know
        self._tx = 0  #: frames written, in line order
        self._moved = 0  #: bytes written and read, for the line rate
        self._pace.new_line()
        self.stats.chunk = MAX_CHUNK
        self._stopping = threading.Event()
        self._reader: threading.Thread | None = None
        try:
            port.timeout = _POLL
        except (AttributeError, ValueError, serial.SerialException):
            pass

    def _ensure_reader(self) -> None:
        """Start the reader thread if it is not running (lock held).

        The reader runs while requests wait and a moment longer; an idle link holds no
        thread, so a link nobody closed does not keep one alive.
        """
        if self._reader is None:
            self._reader = threading.Thread(
                target=self._read_loop,
                args=(self._port, self._stopping),
                name=f"link reader {self.url or 'port'}",
                daemon=True,
            )
            self._reader.start()

    # ------------------------------------------------------------------ opening, closing

    @classmethod
    def open(
        cls,
        url: str,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int | None = None,
        window: int = DEFAULT_WINDOW,
        baudrate: int = 115200,
        exclusive: bool = True,
    ) -> Link:
        """Open ``url`` (a path or pyserial URL) exclusively and identify the device.

        Raises
        ------
        PortBusyError
            Another station holds the port.
        LinkError
            The port cannot be opened.
        LinkTimeoutError
            Nothing answered IDENTIFY.
        """

        def opener(target: str) -> SerialPort:
            return _open_port(target, baudrate, exclusive)

        port = opener(url)
        link = cls(
            port,
            url=url,
            timeout=timeout,
            retries=retries,
            window=window,
            line_rate=_line_rate(port, baudrate),
            opener=opener,
        )
        try:
            link.identify()
        except BaseException:
            link.close()
            raise
        return link

    def reconnect(self, url: str | None = None) -> c.IdentifyReply:
        """Close the port, open ``url`` (default: the same one) and identify anew.

        For a device that restarted (same port) or moved (a supervisor hands over the new
        port).  The link's counters go on; what the device holds is whatever it holds now,
        so a controller reloads its state afterwards.

        Raises
        ------
        LinkError
            The link was made from a port without an opener, or the port cannot be opened.
        """
        if self._opener is None:
            raise LinkError("cannot reconnect: this link was made from an open port")
        target = url or self.url
        with self._gate.exclusive():
            self._detach()
            self._closed = False
            self.url = target
            self._attach(self._opener(target))
            return self.identify()

    def _detach(self) -> None:
        """Stop the reader, close the port, fail whatever still waits."""
        self._stopping.set()
        cancel = getattr(self._port, "cancel_read", None)
        if callable(cancel):
            try:
                cancel()
            except (OSError, serial.SerialException):
                pass
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=5 * _POLL + 1.0)
        self._reader = None
        try:
            self._port.close()
        except (OSError, serial.SerialException):
            pass
        self._fail_pending(LinkError("the link is closed"))

    def close(self) -> None:
        """Stop the reader thread and close the port (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._detach()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def session(self) -> int | None:
        """The session token of our IDENTIFY (``None`` before it)."""
        return self._conn.session

    @property
    def generation(self) -> int:
        """The device's generation as we expect it: IDENTIFY's plus our acknowledged changes."""
        return self._generation

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        name = self.identity.device if self.identity else "?"
        return f"<Link {self.url or self._port!r} to {name}{' closed' if self._closed else ''}>"

    # ------------------------------------------------------------------ the reader thread

    def _read_loop(self, port: SerialPort, stopping: threading.Event) -> None:
        """Feed received bytes to the connection and hand replies to their requests."""
        idle_since = time.perf_counter()
        while not stopping.is_set():
            try:
                data = port.read(port.in_waiting or 1)
            except (OSError, serial.SerialException, ValueError, TypeError) as exc:
                with self._lock:
                    self._reader = None
                if not stopping.is_set():
                    self._lose(f"serial read from {self.url or 'the port'} failed: {exc}")
                return
            now = time.perf_counter()
            if data:
                idle_since = now
                try:
                    self._receive(data)
                except Exception as exc:  # a bug must not leave callers waiting forever
                    with self._lock:
                        self._reader = None
                    self._lose(f"link reader failed: {exc!r}")
                    return
                continue
            with self._lock:
                if self._pending:
                    idle_since = now
                elif now - idle_since > READER_IDLE:
                    self._reader = None  # the next request starts a new one
                    return

    def _receive(self, data: bytes) -> None:
        events: list[Received] = []
        rejected = 0
        with self._conn_lock:
            self._conn.receive_data(data)
            while (event := self._conn.next_event()) is not NEED_DATA:
                if isinstance(event, Rejected):
                    rejected += 1
                elif isinstance(event, Received):
                    events.append(event)
        now = time.perf_counter()
        with self._lock:
            self.stats.bytes_received += len(data)
            self._moved += len(data)
            self.stats.rejected += rejected
            self.stats.frames_received += len(events)
            foreign = False
            for event in events:
                assert isinstance(event.message, c.Reply)
                if isinstance(event.message, c.IdentifyReply):
                    req = self._pending.get(event.seq)
                    if req is not None and isinstance(req.command, c.Identify):
                        self._token = event.message.session
                    else:
                        foreign = True
                self._deliver(event.seq, event.message, now)
        if foreign:  # another host's IDENTIFY reply read off a shared line: not our session
            with self._conn_lock:
                self._conn.session = self._token

    def _deliver(self, seq: int, reply: c.Reply, now: float) -> None:
        """A reply for ``seq`` (with the lock held)."""
        req = self._pending.pop(seq, None)
        if req is None:
            self.stats.stale += 1
            late = self._abandoned.pop(seq, None)
            if late is not None and _advances(late.command, reply):
                self._advance()
                self._uncertain = max(0, self._uncertain - 1)
            answered = late or self._resent.pop(seq, None)
            if answered is not None and answered.timeouts and not answered.overtaken:
                self._spurious(answered, now)
            return
        if not codec.is_reply_to(req.command, reply):
            req.error = LinkError(
                f"protocol violated: {type(reply).__name__} is no reply to "
                f"{type(req.command).__name__} (seq {seq})"
            )
        else:
            req.reply = reply
            if isinstance(reply, c.ErrorReply):
                self.stats.device_errors += 1
            if _advances(req.command, reply):
                self._advance()
            self._measure(req, now)
            if req.timeouts:
                self._resent[seq] = req
                while len(self._resent) > 4 * DEFAULT_HISTORY:
                    self._resent.popitem(last=False)
            for other in self._pending.values():  # answered in order: these were lost
                if other.tx < req.first_tx and not other.overtaken:
                    other.overtaken = True
                    other.wake.set()
        req.wake.set()

    def _spurious(self, req: _Request, now: float) -> None:
        """Both the frame and its resend were answered: it was not lost, the device was
        busy (a long pass, a big frame to publish).  Wait longer from now on, and take back
        the smaller chunks its timeout caused (RFC 3708's idea; lock held)."""
        self.stats.spurious += 1
        self._pace.stalled(now - req.issued)
        if req.shrank:
            self._pace.unshrink(self._conn.max_payload)
            self.stats.chunk = self._pace.chunk

    def _advance(self) -> None:
        self._generation = (self._generation + 1) % _GENERATIONS

    def _measure(self, req: _Request, now: float) -> None:
        """Round trip, line rate and the command kind's service time (lock held)."""
        self.stats.rtt.append(now - req.sent)
        self._pace.delivered(
            type(req.command),
            now=now,
            sent=req.sent,
            issued=req.issued,
            moved=self._moved - req.mark,
            transfer=self._transfer_time(req),
            first_attempt=req.attempts == 1,
        )

    def _lose(self, reason: str) -> None:
        """The device is gone: remember why and fail every waiting request."""
        with self._lock:
            if self._gone is None:
                self._gone = reason
        self._fail_pending(DeviceGoneError(f"device gone: {reason}"))

    def _fail_pending(self, error: LinkError) -> None:
        with self._lock:
            for req in self._pending.values():
                if req.reply is None and req.error is None:
                    req.error = error
                req.wake.set()

    # ------------------------------------------------------------------ timing

    @property
    def line_rate(self) -> float | None:
        """Bytes per second of the real line under the link (``None``: not a real line)."""
        return self._pace.line_rate

    def _transfer_time(self, req: _Request) -> float:
        return self._pace.transfer_time(req.command, len(req.wire), _REPLY_OVERHEAD)

    def _chunk_for(self, job: BulkJob) -> int:
        if job.size == 0:
            return 0
        return self._pace.chunk_for(codec.max_data(job.kind, self._conn.max_payload))

    def _shrink(self, req: _Request) -> bool:
        """A chunk was lost: smaller chunks (lock held); whether they became smaller."""
        if not req.cut or not self._pace.shrink(req.sent, time.perf_counter()):
            return False
        self.stats.chunk = self._pace.chunk
        self.stats.chunk_min = min(self.stats.chunk_min, self._pace.chunk)
        return True

    def _grow(self, req: _Request) -> None:
        if req.cut and req.attempts == 1:
            self._pace.grow(self._conn.max_payload)
            self.stats.chunk = self._pace.chunk

    # ------------------------------------------------------------------ requests

    def _check_usable(self) -> None:
        if self._closed:
            raise LinkError("the link is closed")
        if self._gone is not None:
            raise DeviceGoneError(f"device gone: {self._gone} (reconnect to go on)")

    def _issue(self, job: BulkJob, wake: threading.Event) -> _Request:
        start, length = job.next_part(self._chunk_for(job))
        command = job.part(start, length)
        if not self._slots.acquire(timeout=self.timeout):
            job.give_back(start, length)
            raise LinkTimeoutError(f"{IN_FLIGHT} requests in flight for {self.timeout:g} s")
        try:
            with self._lock:
                self._seq = (self._seq + 1) & 0xFFFF
                while self._seq in self._pending:
                    self._seq = (self._seq + 1) & 0xFFFF
                seq = self._seq
                self._abandoned.pop(seq, None)
            with self._conn_lock:
                wire = self._conn.send(seq, command)
        except ValueError as exc:  # EncodeError: a command too long, ...
            self._slots.release()
            job.give_back(start, length)
            raise ValueError(f"cannot send {command!r:.200}: {exc}") from None
        now = time.perf_counter()
        req = _Request(seq, command, wire, wake, job, start, length, job.size > 0, now, self._moved)
        with self._lock:
            self._pending[seq] = req
            self.stats.requests += 1
            self._ensure_reader()
        self._transmit(req)
        return req

    def _transmit(self, req: _Request) -> None:
        """Put ``req``'s frame on the line (again) and set when to give up waiting."""
        with self._write_lock:
            now = time.perf_counter()
            with self._lock:
                self._tx += 1
                req.tx = self._tx
                if req.attempts == 0:
                    req.first_tx = req.tx
                req.attempts += 1
                req.sent = now
                req.overtaken = False
                transfer = self._transfer_time(req)
                ahead = self._pace.schedule(now, transfer)
                # a caller who allows little time gets several attempts within it
                wait = min(
                    self._pace.service_time(type(req.command)) * req.backoff,
                    max(MIN_RTO / 5, self.timeout / 8),
                )
                req.deadline = now + 2 * (ahead + transfer) + wait
                if req.attempts == 1:
                    req.give_up = now + self.timeout + 2 * (ahead + transfer)
            try:
                self._port.write(req.wire)
            except serial.SerialTimeoutException:
                return  # the device does not read: the frame is as good as lost
            except (OSError, serial.SerialException, ValueError) as exc:
                reason = f"serial write to {self.url or 'the port'} failed: {exc}"
                self._lose(reason)
                raise DeviceGoneError(f"device gone: {reason}") from None
            with self._lock:
                self.stats.bytes_sent += len(req.wire)
                self.stats.frames_sent += 1
                self._moved += len(req.wire)

    def _retire(self, req: _Request, given_up: bool) -> None:
        """Forget a request; one given up may still be answered late (lock not held)."""
        with self._lock:
            if self._pending.pop(req.seq, None) is not None and given_up:
                self._abandoned[req.seq] = req
                while len(self._abandoned) > 4 * DEFAULT_HISTORY:
                    self._abandoned.popitem(last=False)
                if c.changes_state(req.command):
                    self._uncertain += 1
        self._slots.release()

    def _run(self, jobs: Sequence[BulkJob], window: int) -> None:
        """Send every job's parts, ``window`` in flight, until all are answered.

        An ``ErrorReply`` raises ``DeviceRejectedError`` once the parts in flight are
        answered (so none of this batch is left to arrive later); STALE_SESSION raises
        ``SessionLostError`` at once.
        """
        self._check_usable()
        wake = threading.Event()
        inflight: dict[int, _Request] = {}
        failure: c.ErrorReply | None = None
        todo = deque(jobs)
        try:
            while True:
                while failure is None and todo and len(inflight) < self._pace.window(window):
                    job = todo[0]
                    if not job.has_parts:
                        todo.popleft()
                        continue
                    req = self._issue(job, wake)
                    inflight[req.seq] = req
                if not inflight:
                    if failure is not None or not todo:
                        break
                    continue
                now = time.perf_counter()
                soonest = min(min(r.deadline, r.give_up) for r in inflight.values())
                wake.wait(max(0.0, soonest - now))
                wake.clear()
                now = time.perf_counter()
                for req in list(inflight.values()):
                    if req.error is not None:
                        raise req.error
                    if req.reply is not None:
                        del inflight[req.seq]
                        self._retire(req, given_up=False)
                        failure = self._answered(req, failure, todo)
                    elif req.overtaken or now >= req.deadline:
                        if self._lost(req, now):
                            del inflight[req.seq]
                            self._retire(req, given_up=True)
                            req.job.give_back(req.start, req.length)
                            if req.job not in todo:
                                todo.appendleft(req.job)
            if failure is not None:
                raise DeviceRejectedError(failure.code, failure.message)
        finally:
            for req in inflight.values():
                self._retire(req, given_up=True)

    def _answered(
        self, req: _Request, failure: c.ErrorReply | None, todo: deque[BulkJob]
    ) -> c.ErrorReply | None:
        reply = req.reply
        assert reply is not None
        if isinstance(reply, c.ErrorReply):
            if reply.code == c.ErrorCode.STALE_SESSION:
                raise SessionLostError(
                    f"the device at {self.url or 'the port'} ended our session (another host "
                    f"identified, or it restarted): {type(req.command).__name__} refused, "
                    "not executed"
                )
            todo.clear()
            return failure or reply
        with self._lock:
            self._grow(req)
        req.job.complete(req.command, req.start, reply)
        return failure

    def _lost(self, req: _Request, now: float) -> bool:
        """``req`` was lost (timed out or overtaken): resend it, or give it back to be cut
        smaller (returns True).  Raises once waiting is over."""
        timed_out = not req.overtaken
        with self._lock:
            req.shrank |= self._shrink(req)
            self.stats.overtaken += not timed_out
            if timed_out:
                req.timeouts += 1
                req.backoff = min(MAX_BACKOFF, req.backoff * 2)
            over = now >= req.give_up or (self.retries is not None and req.attempts > self.retries)
            resplit = req.cut and req.length > self._pace.chunk
        if over:
            with self._lock:
                self.stats.timeouts += 1
            reason = (
                f"no reply to {type(req.command).__name__} (seq {req.seq}) from "
                f"{self.url or 'the device'} after {req.attempts} attempts in "
                f"{now - req.issued:.3g} s"
            )
            with self._lock:
                self._gone = self._gone or reason
            raise LinkTimeoutError(reason)
        if resplit:
            with self._lock:
                self.stats.resplits += 1
            return True
        with self._lock:
            self.stats.retries += 1
        self._transmit(req)
        return False

    def _exchange(self, commands: Sequence[c.Command], window: int = 1) -> list[c.Reply]:
        return [job.result() for job in self._jobs(commands, window)]

    def _jobs(self, commands: Sequence[c.Command], window: int) -> list[BulkJob]:
        jobs = [BulkJob(cmd) for cmd in commands]
        with self._gate.shared():
            self._run(jobs, window)
        return jobs

    # ------------------------------------------------------------------ generic requests

    def send(self, command: c.Command) -> c.Reply:
        """Send one command and return its reply (bulk data goes in adaptive chunks).

        Raises
        ------
        DeviceRejectedError
            The device answered with an ``ErrorReply``.
        SessionLostError
            The device ended our session (STALE_SESSION); the command had no effect.
        DeviceGoneError
            The port failed, or nothing answered in time (``LinkTimeoutError``).
        """
        return self._exchange([command], self.window)[0]

    def send_many(self, commands: Sequence[c.Command]) -> list[c.Reply]:
        """Send commands pipelined and return their replies in order.

        Only for commands whose order does not matter (loads to distinct places, reads):
        a resent command may be executed after the ones sent behind it.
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

    # ------------------------------------------------------------------ sessions

    def identify(self) -> c.IdentifyReply:
        """Ask the device who it is and start a new session; updates ``identity``,
        ``profile``, the payload limit, ``session`` and ``generation``."""
        with self._gate.exclusive():
            for _ in range(3):
                retries = self.stats.retries
                reply = self._expect(self._exchange([c.Identify()])[0], c.IdentifyReply)
                self._generation = int(reply.generation) % _GENERATIONS
                self._uncertain = 0
                self._abandoned.clear()
                if self.stats.retries == retries:
                    break
                # a resent IDENTIFY may have started a later session than the reply we
                # took: make sure the device takes our token
                try:
                    self._exchange([c.Status()])
                except SessionLostError:
                    continue
                break
            if not isinstance(reply.profile, Profile):  # pragma: no cover - codec builds one
                raise LinkError("IDENTIFY reply without a profile")
            self.identity = reply
            self.profile = reply.profile
            faithful = reply.timing == "faithful" and reply.profile.frame_rate > 0
            self._pace.frame_period = 1.0 / reply.profile.frame_rate if faithful else 0.0
            self._conn.max_payload = reply.profile.max_payload
            with self._lock:
                self._pace.limit(reply.profile.max_payload)
                self.stats.chunk = self._pace.chunk
            return reply  # type: ignore[no-any-return]

    def device_changed(self) -> bool:
        """Whether anyone else changed or restarted the device since our last command.

        One STATUS: a session other than ours (another host identified, the device
        restarted: the link identifies anew) or a generation other than the one our
        acknowledged commands predict means what the device holds is not what we sent.
        """
        with self._gate.exclusive():
            try:
                status = self.status()
            except SessionLostError:
                self.identify()
                return True
            if status.session != self.session:
                self.identify()
                return True
            ahead = (int(status.generation) - self._generation) % _GENERATIONS
            known = ahead <= self._uncertain
            # commands given up earlier were either done by now or lost for good
            self._generation, self._uncertain = int(status.generation), 0
            self._abandoned.clear()
            return not known

    # ------------------------------------------------------------------ one method per command

    def reset(self, width: int = 0, height: int = 0) -> None:
        """Reset the device; a non-zero size configures a new frame size (SPEC.md §1)."""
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

    def set_routing(self, processor: int, route: c.Route, channel: int = 0, bank: int = 0) -> None:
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

    def load_bank(
        self,
        bank: int,
        data: bytes | bytearray | memoryview | np.ndarray,
        *,
        offset: int = 0,
        verify: bool = True,
    ) -> None:
        """Write ``data`` into ``bank`` from byte ``offset``, in adaptive pipelined chunks.

        With ``verify`` (which needs the whole bank, ``offset`` 0) the device's
        BANK_CHECKSUM must equal the CRC-32 of ``data``; on a mismatch the bank is loaded
        once more, then ``LinkError`` is raised.
        """
        raw = bytes(_byte_view(data))
        size = self._profile().width * self._profile().height
        if verify and (offset != 0 or len(raw) != size):
            raise ValueError(
                f"verify needs the whole bank ({size} bytes from offset 0), "
                f"got {len(raw)} bytes at offset {offset}"
            )
        command = c.LoadBank(bank, offset, raw)
        self.send(command)
        if not verify:
            return
        expected = zlib.crc32(raw)
        got = self.bank_checksum(bank)
        if got != expected:  # once more, in case a chunk was damaged after its ACK
            self.send(command)
            got = self.bank_checksum(bank)
        if got != expected:
            raise LinkError(
                f"bank {bank} checksum 0x{got:08X} != 0x{expected:08X} of the data sent, "
                "after loading it twice"
            )

    def read_bank(self, bank: int, offset: int = 0, length: int | None = None) -> bytes:
        """Read ``length`` bytes (default: to the end) of ``bank`` from ``offset``."""
        size = self._profile().width * self._profile().height
        length = size - offset if length is None else length
        reply = self._expect(self.send(c.ReadBank(bank, offset, length)), c.BankData)
        return bytes(reply.data)

    def read_frame(self) -> np.ndarray:
        """The displayed frame as an ``(height, width, 3)`` uint8 array.

        The frame is read in chunks; if the chunks come from different video frames, the
        result is checked against STATUS's CRC of the displayed frame and read again if the
        picture changed meanwhile.
        """
        profile = self._profile()
        h, w = profile.height, profile.width
        length = h * w * 3
        for _ in range(4):
            (job,) = self._jobs([c.ReadFrame(0, length)], self.window)
            reply = job.result()
            assert isinstance(reply, c.FrameData)
            if len(job.frames) <= 1 or self.status().frame_crc == zlib.crc32(reply.data):
                self.last_frame_number = max(job.frames) if job.frames else None
                return np.frombuffer(reply.data, dtype=np.uint8).reshape(h, w, 3)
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
        self.send(c.LoadLut(kind, processor, index, offset, array.astype(wire_dtype).tobytes()))


# ---------------------------------------------------------------------- ports


def _advances(command: c.Command, reply: c.Reply) -> bool:
    """Whether the device's generation moved on by this reply (SPEC.md 2.6): a state
    change done, or failed half-way (INTERNAL: the device cannot promise no effect)."""
    if not c.changes_state(command):
        return False
    return not isinstance(reply, c.ErrorReply) or reply.code == c.ErrorCode.INTERNAL


def _open_port(url: str, baudrate: int, exclusive: bool) -> SerialPort:
    """Open ``url`` with pyserial; another holder of an exclusive port is ``PortBusyError``."""
    try:
        port: SerialPort = serial.serial_for_url(
            url, baudrate=baudrate, timeout=_POLL, exclusive=exclusive
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        text = str(exc)
        if "exclusively lock" in text or isinstance(exc.__context__, BlockingIOError):
            raise PortBusyError(f"port busy: {url} is in use by another station") from None
        raise LinkError(f"cannot open serial port {url!r}: {text}") from None
    low_latency = getattr(port, "set_low_latency_mode", None)
    flush = getattr(port, "reset_input_buffer", None)  # bytes of an earlier session
    for call, args in ((low_latency, (True,)), (flush, ())):
        try:
            if callable(call):
                call(*args)
        except (NotImplementedError, OSError, ValueError, serial.SerialException):
            pass  # ptys, sockets and many adapters have no low-latency mode
    return port


def _line_rate(port: SerialPort, baudrate: int) -> float | None:
    """Bytes per second of a real serial line (10 bits a byte), ``None`` for ptys and
    network URLs, whose rate is only measured."""
    if type(port).__module__.endswith("rfc2217"):
        return baudrate / 10
    fileno = getattr(port, "fileno", None)
    if not callable(fileno) or type(port).__module__ != "serial.serialposix":
        return None
    try:
        info = os.fstat(fileno())
    except (OSError, ValueError, serial.SerialException):
        return None
    if not stat.S_ISCHR(info.st_mode) or os.major(info.st_rdev) in _PTY_MAJORS:
        return None
    return baudrate / 10


def _byte_view(data: bytes | bytearray | memoryview | np.ndarray) -> memoryview:
    """The bytes of ``data`` without copying; arrays must be uint8."""
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ValueError(f"bank data must be uint8, not {data.dtype}")
        data = np.ascontiguousarray(data)
    view = memoryview(data)  # type: ignore[arg-type]
    return view.cast("B") if view.format != "B" or view.ndim != 1 else view
