"""Requests in flight over one port: what ``Link`` sends through, and how it waits.

An ``Exchange`` owns the port and a host-role ``protocol.connection.Connection`` and turns
commands into replies over a line that may be bad (the module docstring of
``station.transport.link`` tells the whole story):

- **One reader per port.** A reader thread feeds the connection and completes the request
  record (the future) waiting for each reply's sequence number.  A reply nobody waits for
  (a late answer to an attempt already answered, or to a chunk given up) is counted and
  discarded, never taken for another request's.
- **Retransmission and loss.** A request not answered in time is resent as the same frame
  (same ``seq``: the device answers it from its record, SPEC.md section 2.4); a reply to a
  later request proves every earlier unanswered one lost, so it is resent at once.
- **Pacing.** Chunk sizes and waits come from a ``Pacer``; a request gives up ``timeout``
  seconds after the time its bytes needed on the line.
- **Shared or exclusive use.** Requests from many threads go out together; IDENTIFY and
  the session checks run alone (``gate``), since they change which session is ours.
"""

from __future__ import annotations

import os
import random
import select
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import ClassVar, Protocol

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
    SessionLostError,
)
from station.transport.bulk import BulkJob
from station.transport.pacing import IN_FLIGHT, MAX_CHUNK, MIN_RTO, Pacer
from station.transport.stats import LinkStats, raw_entry

__all__ = ["Exchange", "Gate", "SerialPort", "RoundTrip", "POLL", "READER_IDLE"]

MAX_BACKOFF = 16.0  #: repeated timeouts of one frame stretch its wait up to this factor
READER_IDLE = 0.25  #: seconds the reader thread outlives the last request
POLL = 0.05  #: the reader's longest blocking read, so it notices ``close`` within this
_GENERATIONS = 1 << 32
_REPLY_OVERHEAD = 24  #: wire bytes of a reply around its data (frame, COBS, header)
_KEEP = 4 * DEFAULT_HISTORY  #: given-up and resent requests remembered for late replies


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


def _local_fd(port: SerialPort) -> int | None:
    """The descriptor of a local serial port (a pty or tty opened by pyserial), else None."""
    fileno = getattr(port, "fileno", None)
    if not callable(fileno) or type(port).__module__ != "serial.serialposix":
        return None
    if not getattr(port, "is_open", False):
        return None
    fd = fileno()
    return fd if isinstance(fd, int) else None


def _read_some(port: SerialPort) -> bytes:
    """What the port holds, waiting up to ``POLL`` for the first byte (``b""`` if none).

    A local port is read straight from its descriptor: one ``select`` and one ``read`` of
    everything waiting.  pyserial's ``read(in_waiting or 1)`` makes an ioctl, then reads
    a reply's first byte alone and the rest on the next turn: two wakeups and two passes
    through the decoder per reply, which showed in the LUT round trip.  ``cancel_read``
    still wakes the wait (pyserial's abort pipe is watched too).
    """
    fd = _local_fd(port)
    if fd is None:
        return port.read(port.in_waiting or 1)
    abort = getattr(port, "pipe_abort_read_r", None)
    watch = [fd] if not isinstance(abort, int) else [fd, abort]
    ready, _, _ = select.select(watch, [], [], POLL)
    if abort in ready:
        os.read(abort, 1000)
        return b""
    if not ready:
        return b""
    data = os.read(fd, 1 << 16)
    if not data:  # pyserial's own words for a line that vanished
        raise serial.SerialException(
            "device reports readiness to read but returned no data "
            "(device disconnected or multiple access on port?)"
        )
    return data


def _write_all(port: SerialPort, data: bytes) -> None:
    """Write a frame: straight to a local port's descriptor when the line takes it whole
    at once (the usual case), through the port's own ``write`` (which waits, and keeps its
    ``write_timeout``) for whatever is left.  pyserial's ``write`` alone adds a ``select``
    after every write, one more system call per round trip."""
    fd = _local_fd(port)
    if fd is not None:
        try:
            done = os.write(fd, data)
        except BlockingIOError:
            done = 0
        if done == len(data):
            return
        data = data[done:]
    port.write(data)


@dataclass(frozen=True)
class RoundTrip:
    """Where one request's round trip went, in microseconds, stage after stage."""

    encode: float  #: the job cut and the frame encoded and queued
    write: float  #: the frame written to the port
    line_and_device: float  #: from written to the reply's bytes read: pty, device, wakeups
    decode: float  #: the reader decoding the reply and handing it over
    wakeup: float  #: from handed over (event set) to the caller running again
    total: float  #: from ``began`` to the caller running again
    start: float = 0.0  #: ``time.perf_counter()`` seconds when it began (not a stage)

    #: the stages, in order (the fields that add up to ``total``)
    STAGES: ClassVar[tuple[str, ...]] = ("encode", "write", "line_and_device", "decode", "wakeup")

    @classmethod
    def of(cls, req: _Request, woken: float) -> RoundTrip:
        """The stages of ``req``, answered and seen by its caller at ``woken``.

        The threads race: the reply may be read before the writer notes its write done,
        and a caller woken by another reply may see this one before its event is set; a
        stage that overlaps the next is counted in the earlier one, so every stage is
        non-negative and they add up to the total.
        """
        us = 1e6
        handed = min(req.handed, woken)
        read_at = min(req.read_at, handed)
        written = min(req.written, read_at)
        return cls(
            encode=(req.sent - req.began) * us,
            write=(written - req.sent) * us,
            line_and_device=(read_at - written) * us,
            decode=(handed - read_at) * us,
            wakeup=(woken - handed) * us,
            total=(woken - req.began) * us,
            start=req.began,
        )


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
    #: perf_counter times of its round trip: encoding began, frame written, reply bytes
    #: read by the reader, reply decoded and handed over (``wake`` set)
    began: float = 0.0
    written: float = 0.0
    read_at: float = 0.0
    handed: float = 0.0


class Gate:
    """Many requests at once, or one thread alone (IDENTIFY: the session changes).

    Re-entrant: the thread that holds it exclusively may enter it again either way, and
    a thread inside ``shared`` may go exclusive once the others have left.
    """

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


def _advances(command: c.Command, reply: c.Reply) -> bool:
    """Whether the device's generation moved on by this reply (SPEC.md 2.6): a state
    change done, or failed half-way (INTERNAL: the device cannot promise no effect)."""
    if not c.changes_state(command):
        return False
    return not isinstance(reply, c.ErrorReply) or reply.code == c.ErrorCode.INTERNAL


class Exchange:
    """Commands out, replies in, over one port at a time; outlives ports (``attach``).

    Parameters
    ----------
    timeout
        Seconds a request may go unanswered beyond the time its bytes need on the line.
    retries
        At most this many resends of one frame (``None``: only the timeout bounds them).
    line_rate
        Bytes per second of a real line, the ceiling of the measured rate (see ``Pacer``).

    The estimates (``pacer``'s service times) and ``stats`` go on across ports.
    """

    def __init__(self, *, timeout: float, retries: int | None, line_rate: float | None) -> None:
        self.timeout = timeout
        self.retries = retries
        self.pacer = Pacer(line_rate)
        self.stats = LinkStats()
        #: when a list: one ``RoundTrip`` per request answered first time (benchmarks)
        self.trace: list[RoundTrip] | None = None
        self.gate = Gate()
        self._lock = threading.Lock()  # pending requests, counters, estimates
        self._write_lock = threading.Lock()  # one frame on the line at a time
        self._conn_lock = threading.Lock()  # the sans-I/O connection
        self._slots = threading.Semaphore(IN_FLIGHT)
        self._wakes = threading.local()  #: each calling thread's wake-up event
        self._seq = random.randrange(0x10000)  # unlike any earlier session's numbers
        self.closed = True

    # ------------------------------------------------------------------ ports

    def attach(self, port: SerialPort, url: str) -> None:
        """Start using ``port``: a fresh connection, line estimates and session state."""
        self.port = port
        self.url = url
        self._conn = Connection("host")
        self._pending: dict[int, _Request] = {}
        #: requests given up (a late ACK still counts for the generation)
        self._abandoned: OrderedDict[int, _Request] = OrderedDict()
        #: requests answered after a timeout: a second reply proves the timeout spurious
        self._resent: OrderedDict[int, _Request] = OrderedDict()
        self._gone: str | None = None
        self._token: int | None = None  #: the session our own IDENTIFY opened
        self._generation = 0
        self._uncertain = 0  #: state-changing commands given up: done or not, we cannot know
        self._tx = 0  #: frames written, in line order
        self._moved = 0  #: bytes written and read, for the line rate
        self.pacer.new_line()
        self.stats.chunk = MAX_CHUNK
        self._stopping = threading.Event()
        self._reader: threading.Thread | None = None
        self.closed = False
        try:
            port.timeout = POLL
        except (AttributeError, ValueError, serial.SerialException):
            pass

    def close(self) -> None:
        """Stop the reader, close the port, fail whatever still waits (idempotent)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
        self._stopping.set()
        cancel = getattr(self.port, "cancel_read", None)
        if callable(cancel):
            try:
                cancel()
            except (OSError, serial.SerialException):
                pass
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=5 * POLL + 1.0)
        self._reader = None
        try:
            self.port.close()
        except (OSError, serial.SerialException):
            pass
        self._fail_pending(LinkError("the link is closed"))

    def configure(self, profile: Profile, frame_period: float) -> None:
        """The device is known: its payload limit caps chunks; ``frame_period`` > 0 (faithful
        timing) lengthens the wait for commands that wait for the vertical blank."""
        self._conn.max_payload = profile.max_payload
        with self._lock:
            self.pacer.frame_period = frame_period
            self.pacer.limit(profile.max_payload)
            self.stats.chunk = self.pacer.chunk

    @property
    def max_payload(self) -> int:
        return self._conn.max_payload

    # ------------------------------------------------------------------ session, generation

    @property
    def session(self) -> int | None:
        """The session token the connection stamps on commands (``None`` before IDENTIFY)."""
        return self._conn.session

    @property
    def generation(self) -> int:
        """The device's generation as we expect it: the last synced plus our acknowledged
        state changes."""
        return self._generation

    def begin_check(self) -> tuple[int, int]:
        """Mark the start of a burst whose first command is a STATUS (``rebase`` then).

        Returns the prediction now: our generation and the count of given-up changes.  The
        requests given up so far are forgotten: the STATUS resolves them (they ran before
        it or never), so a late reply to one must not move the prediction again.
        """
        with self._lock:
            self._abandoned.clear()
            return self._generation, self._uncertain

    def rebase(self, generation: int, mark: tuple[int, int]) -> bool:
        """A STATUS sent first in a burst (``mark`` from ``begin_check``) reported
        ``generation``: whether our own commands account for it.  Either way the prediction
        goes on from it, plus the changes of the burst acknowledged since ``mark``."""
        before, uncertain = mark
        with self._lock:
            known = (generation - before) % _GENERATIONS <= uncertain
            mine = (self._generation - before) % _GENERATIONS
            self._generation = (generation + mine) % _GENERATIONS
            self._uncertain = max(0, self._uncertain - uncertain)
        return known

    def next_seq(self) -> int:
        """The sequence number the next request gets (exact while no other thread sends)."""
        with self._lock:
            seq = (self._seq + 1) & 0xFFFF
            while seq in self._pending:
                seq = (seq + 1) & 0xFFFF
            return seq

    @property
    def losses(self) -> int:
        """Frames sent again or cut again so far: while it stays the same, every frame went
        once and the device ran the commands in the order they were sent."""
        return self.stats.retries + self.stats.resplits

    def one_frame(self, command: c.Command) -> bool:
        """Whether ``command`` would leave as a single frame now (not cut into chunks)."""
        job = BulkJob(command)
        return job.size == 0 or job.size <= self._chunk_for(job)

    def sync(self, generation: int) -> bool:
        """Take the device's ``generation`` as ours; whether our own commands account for
        it (given-up ones were either done by now or lost for good)."""
        with self._lock:
            ahead = (generation - self._generation) % _GENERATIONS
            known = ahead <= self._uncertain
            self._generation, self._uncertain = generation % _GENERATIONS, 0
            self._abandoned.clear()
        return known

    # ------------------------------------------------------------------ the reader thread

    def _ensure_reader(self) -> None:
        """Start the reader thread if it is not running (lock held).

        The reader runs while requests wait and ``READER_IDLE`` seconds more: the device
        never speaks unasked, and an idle link that does not read leaves a line shared
        with another host (one that ignores the lock) to that host, where a second reader
        would take its bytes and pyserial would call the race a disconnect.
        """
        if self._reader is None:
            self._reader = threading.Thread(
                target=self._read_loop,
                args=(self.port, self._stopping),
                name=f"link reader {self.url or 'port'}",
                daemon=True,
            )
            self._reader.start()

    def _read_loop(self, port: SerialPort, stopping: threading.Event) -> None:
        """Feed received bytes to the connection and hand replies to their requests."""
        idle_since = time.perf_counter()
        while not stopping.is_set():
            try:
                data = _read_some(port)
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
                    self._receive(data, now)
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

    def _receive(self, data: bytes, read_at: float = 0.0) -> None:
        events: list[Received] = []
        rejected: list[int | None] = []
        with self._conn_lock:
            self._conn.receive_data(data)
            while (event := self._conn.next_event()) is not NEED_DATA:
                if isinstance(event, Rejected):
                    rejected.append(event.seq)
                elif isinstance(event, Received):
                    events.append(event)
        now = time.perf_counter()
        wall = time.time()
        with self._lock:
            log = self.stats.log
            for seq in rejected:
                log.append((wall, False, seq, None, 0))
            for event in events:
                assert isinstance(event.message, c.Reply)
                log.append(raw_entry(wall, False, event.seq, event.message))
            rejected_count = len(rejected)
            self.stats.bytes_received += len(data)
            self._moved += len(data)
            self.stats.rejected += rejected_count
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
                req = self._pending.get(event.seq)
                if req is not None:
                    req.read_at = read_at
                self._deliver(event.seq, event.message, now)
        if foreign:  # another host's IDENTIFY reply read off a shared line: not our session
            with self._conn_lock:
                self._conn.session = self._token

    def _deliver(self, seq: int, reply: c.Reply, now: float) -> None:
        """A reply for ``seq`` (lock held)."""
        req = self._pending.pop(seq, None)
        if req is not None:
            req.handed = time.perf_counter()  # before ``reply``: a caller seeing it sees this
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
                _remember(self._resent, req)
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
        self.pacer.stalled(now - req.issued)
        if req.shrank:
            self.pacer.unshrink(self._conn.max_payload)
            self.stats.chunk = self.pacer.chunk

    def _advance(self) -> None:
        self._generation = (self._generation + 1) % _GENERATIONS

    def _measure(self, req: _Request, now: float) -> None:
        """Round trip, line rate and the command kind's service time (lock held)."""
        self.stats.rtt.append(now - req.sent)
        self.pacer.delivered(
            type(req.command),
            now=now,
            sent=req.sent,
            issued=req.issued,
            moved=self._moved - req.mark,
            transfer=self._transfer_time(req),
            first_attempt=req.attempts == 1,
        )

    def _lose(self, reason: str) -> None:
        """The device is gone: remember why (the first reason) and fail every request."""
        with self._lock:
            self._gone = self._gone or reason
        self._fail_pending(DeviceGoneError(f"device gone: {reason}"))

    def _fail_pending(self, error: LinkError) -> None:
        with self._lock:
            for req in self._pending.values():
                if req.reply is None and req.error is None:
                    req.error = error
                req.wake.set()

    # ------------------------------------------------------------------ pacing

    def _transfer_time(self, req: _Request) -> float:
        return self.pacer.transfer_time(req.command, len(req.wire), _REPLY_OVERHEAD)

    def _chunk_for(self, job: BulkJob) -> int:
        if job.size == 0:
            return 0
        return self.pacer.chunk_for(codec.max_data(job.kind, self._conn.max_payload))

    def _shrink(self, req: _Request) -> bool:
        """A chunk was lost: smaller chunks (lock held); whether they became smaller."""
        if not req.cut or not self.pacer.shrink(req.sent, time.perf_counter()):
            return False
        self.stats.chunk = self.pacer.chunk
        self.stats.chunk_min = min(self.stats.chunk_min, self.pacer.chunk)
        return True

    def _grow(self, req: _Request) -> None:
        if req.cut and req.attempts == 1:
            self.pacer.grow(self._conn.max_payload)
            self.stats.chunk = self.pacer.chunk

    # ------------------------------------------------------------------ requests

    def call(self, commands: Sequence[c.Command], window: int = 1) -> list[c.Reply]:
        """Send ``commands`` (``window`` frames in flight) and return their replies."""
        return [job.result() for job in self.jobs(commands, window)]

    def jobs(self, commands: Sequence[c.Command], window: int) -> list[BulkJob]:
        """Like ``call``, but the finished jobs (a bulk read's frames are in them)."""
        jobs = [BulkJob(cmd) for cmd in commands]
        with self.gate.shared():
            self._run(jobs, window)
        return jobs

    def _check_usable(self) -> None:
        if self.closed:
            raise LinkError("the link is closed")
        if self._gone is not None:
            raise DeviceGoneError(f"device gone: {self._gone} (reconnect to go on)")

    def _run(self, jobs: Sequence[BulkJob], window: int) -> None:
        """Send every job's parts, ``window`` in flight, until all are answered.

        An ``ErrorReply`` raises ``DeviceRejectedError`` once the parts in flight are
        answered (so none of this batch is left to arrive later); STALE_SESSION raises
        ``SessionLostError`` at once.
        """
        self._check_usable()
        wake = getattr(self._wakes, "event", None)
        if wake is None:  # one per thread, reused: a request's future is its (req, event)
            wake = self._wakes.event = threading.Event()
        wake.clear()
        inflight: dict[int, _Request] = {}
        failure: c.ErrorReply | None = None
        todo = deque(jobs)
        try:
            while True:
                while failure is None and todo and len(inflight) < self.pacer.window(window):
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
                        if self.trace is not None and req.attempts == 1:
                            self.trace.append(RoundTrip.of(req, now))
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

    def _issue(self, job: BulkJob, wake: threading.Event) -> _Request:
        began = time.perf_counter()
        start, length = job.next_part(self._chunk_for(job))
        # a part that is the whole command is the command itself (no copy of its data)
        command = job.command if start == 0 and length == job.size else job.part(start, length)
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
        req.began = began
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
                ahead = self.pacer.schedule(now, transfer)
                # a caller who allows little time gets several attempts within it
                wait = min(
                    self.pacer.service_time(type(req.command)) * req.backoff,
                    max(MIN_RTO / 5, self.timeout / 8),
                )
                req.deadline = now + 2 * (ahead + transfer) + wait
                if req.attempts == 1:
                    req.give_up = now + self.timeout + 2 * (ahead + transfer)
            try:
                _write_all(self.port, req.wire)
            except serial.SerialTimeoutException:
                return  # the device does not read: the frame is as good as lost
            except (OSError, serial.SerialException, ValueError) as exc:
                reason = f"serial write to {self.url or 'the port'} failed: {exc}"
                self._lose(reason)
                raise DeviceGoneError(f"device gone: {reason}") from None
            req.written = time.perf_counter()
            with self._lock:
                self.stats.log.append(raw_entry(time.time(), True, req.seq, req.command))
                self.stats.bytes_sent += len(req.wire)
                self.stats.frames_sent += 1
                self._moved += len(req.wire)

    def _retire(self, req: _Request, given_up: bool) -> None:
        """Forget a request; one given up may still be answered late (lock not held)."""
        with self._lock:
            if self._pending.pop(req.seq, None) is not None and given_up:
                _remember(self._abandoned, req)
                if c.changes_state(req.command):
                    self._uncertain += 1
        self._slots.release()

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
            resplit = req.cut and req.length > self.pacer.chunk
            if over:
                self.stats.timeouts += 1
                reason = (
                    f"no reply to {type(req.command).__name__} (seq {req.seq}) from "
                    f"{self.url or 'the device'} after {req.attempts} attempts in "
                    f"{now - req.issued:.3g} s"
                )
                self._gone = self._gone or reason
            elif resplit:
                self.stats.resplits += 1
            else:
                self.stats.retries += 1
        if over:
            raise LinkTimeoutError(reason)
        if resplit:
            return True
        self._transmit(req)
        return False


def _remember(record: OrderedDict[int, _Request], req: _Request) -> None:
    """Keep ``req`` for a late reply, forgetting the oldest beyond ``_KEEP``."""
    record[req.seq] = req
    while len(record) > _KEEP:
        record.popitem(last=False)
