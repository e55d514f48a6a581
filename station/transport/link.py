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
  STATUS) tells whether anyone else drove, reset or restarted the device; ``update()``
  sends that STATUS in one burst with an update's commands (and its COMMIT, when that
  cannot tear the picture), so an incremental update waits one round trip.  A command
  refused as STALE_SESSION raises ``SessionLostError``.
- **Failure.** EIO, a hang-up or a device that stops answering raise ``DeviceGoneError``
  once; later calls fail at once until ``reconnect()``.
"""

from __future__ import annotations

import os
import stat
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import serial

from protocol import codec
from protocol import commands as c
from protocol.codec import inflate_frame, max_data
from protocol.errors import PayloadError
from protocol.profile import Profile
from station.errors import DeviceRejectedError, LinkError, PortBusyError, SessionLostError
from station.transport.exchange import POLL, READER_IDLE, Exchange, RoundTrip, SerialPort
from station.transport.pacing import CHUNK_STEP, IN_FLIGHT, MAX_CHUNK, MIN_CHUNK
from station.transport.stats import LinkStats, LogEntry

__all__ = [
    "Link",
    "Update",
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
_PTY_MAJORS = range(136, 144)  #: Linux Unix98 pty slaves (no baud rate: as fast as memory)

Opener = Callable[[str], SerialPort]


@dataclass(frozen=True)
class Update:
    """What ``Link.update`` did.

    Attributes
    ----------
    changed
        The session check found the device changed by someone else (or restarted): what
        it holds is unknown, nothing was committed after the burst, and the link holds a
        session again.
    replies
        The commands' replies, in order (empty when ``changed`` came from STALE_SESSION).
    frame
        The first frame that shows the commit (``None`` without one).
    commits
        COMMITs acknowledged: 2 when the burst's commit was made again after a resend.
    check_bytes
        (sent, received): the wire bytes of the session check's STATUS and its reply.
    """

    changed: bool
    replies: list[c.Reply]
    frame: int | None
    commits: int
    check_bytes: tuple[int, int] = (0, 0)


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
        self.window = window
        self._opener = opener
        self._exchange = Exchange(timeout=timeout, retries=retries, line_rate=line_rate)
        self.stats = self._exchange.stats
        self.identity: c.IdentifyReply | None = None
        self.profile: Profile | None = None
        self.last_frame_number: int | None = None
        self._exchange.attach(port, url)

    # ------------------------------------------------------------------ opening, closing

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
        with self._exchange.gate.exclusive():
            self._exchange.close()
            self.url = target
            self._exchange.attach(self._opener(target), target)
            return self.identify()

    def close(self) -> None:
        """Stop the reader thread and close the port (idempotent)."""
        self._exchange.close()

    @property
    def closed(self) -> bool:
        return self._exchange.closed

    @property
    def timeout(self) -> float:
        """Seconds a request may go unanswered beyond the time its bytes need."""
        return self._exchange.timeout

    @property
    def retries(self) -> int | None:
        return self._exchange.retries

    @property
    def line_rate(self) -> float | None:
        """Bytes per second of the real line under the link (``None``: not a real line)."""
        return self._exchange.pacer.line_rate

    @property
    def session(self) -> int | None:
        """The session token of our IDENTIFY (``None`` before it)."""
        return self._exchange.session

    @property
    def generation(self) -> int:
        """The device's generation as we expect it: IDENTIFY's plus our acknowledged changes."""
        return self._exchange.generation

    def protocol_log(self) -> list[LogEntry]:
        """The last frames sent and received, oldest first (``LinkStats.protocol_log``)."""
        return self.stats.protocol_log()

    @contextmanager
    def tracing(self, into: list[RoundTrip]) -> Iterator[list[RoundTrip]]:
        """Within the block, append where each request's round trip went (``RoundTrip``,
        first attempts only) to ``into``: for benchmarks, which look inside the link."""
        before, self._exchange.trace = self._exchange.trace, into
        try:
            yield into
        finally:
            self._exchange.trace = before

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        name = self.identity.device if self.identity else "?"
        where = self.url or self._exchange.port
        return f"<Link {where!r} to {name}{' closed' if self.closed else ''}>"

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
        return self._exchange.call([command], self.window)[0]

    def send_many(self, commands: Sequence[c.Command]) -> list[c.Reply]:
        """Send commands pipelined and return their replies in order.

        Only for commands whose order does not matter (loads to distinct places, reads):
        a resent command may be executed after the ones sent behind it.
        """
        return self._exchange.call(commands, self.window)

    def _expect(self, reply: c.Reply, kind: type[Any]) -> Any:
        if not isinstance(reply, kind):  # pragma: no cover - checked by is_reply_to
            raise LinkError(f"expected {kind.__name__}, got {type(reply).__name__}")
        return reply

    def _profile(self) -> Profile:
        if self.profile is None:
            self.identify()
        assert self.profile is not None
        return self.profile

    def _bank_size(self) -> int:
        profile = self._profile()
        return profile.width * profile.height

    # ------------------------------------------------------------------ sessions

    def identify(self) -> c.IdentifyReply:
        """Ask the device who it is and start a new session; updates ``identity``,
        ``profile``, the payload limit, ``session`` and ``generation``."""
        exchange = self._exchange
        with exchange.gate.exclusive():
            for _ in range(3):
                retries = self.stats.retries
                reply = self._expect(exchange.call([c.Identify()])[0], c.IdentifyReply)
                exchange.sync(int(reply.generation))
                if self.stats.retries == retries:
                    break
                # a resent IDENTIFY may have started a later session than the reply we
                # took: make sure the device takes our token
                try:
                    exchange.call([c.Status()])
                except SessionLostError:
                    continue
                break
            if not isinstance(reply.profile, Profile):  # pragma: no cover - codec builds one
                raise LinkError("IDENTIFY reply without a profile")
            self.identity = reply
            self.profile = reply.profile
            faithful = reply.timing == "faithful" and reply.profile.frame_rate > 0
            exchange.configure(reply.profile, 1.0 / reply.profile.frame_rate if faithful else 0.0)
            return reply  # type: ignore[no-any-return]

    def device_changed(self) -> bool:
        """Whether anyone else changed or restarted the device since our last command.

        One STATUS: a session other than ours (another host identified, the device
        restarted: the link identifies anew) or a generation other than the one our
        acknowledged commands predict means what the device holds is not what we sent.
        """
        with self._exchange.gate.exclusive():
            try:
                status = self.status()
            except SessionLostError:
                self.identify()
                return True
            if status.session != self.session:
                self.identify()
                return True
            return not self._exchange.sync(int(status.generation))

    def update(
        self, commands: Sequence[c.Command], *, check: bool = False, commit: bool = False
    ) -> Update:
        """Send ``commands`` (pipelined, order-free like ``send_many``), optionally after a
        session check and followed by a COMMIT, waiting as few round trips as it can.

        ``check`` puts a STATUS in front of the burst: it runs before the commands, so it
        tells, like ``device_changed``, whether anyone else drove the device since our last
        command; the commands are sent without waiting for it, since a caller told
        ``changed`` rebuilds the device state anyway (their effect on a state that was not
        ours does not matter).  ``commit`` commits what the commands staged.  The COMMIT
        joins the burst when no frame can show half of the update: at most one command,
        sent as one frame (lost, it makes the COMMIT show the old picture, and it is
        committed once more after its resend).  Otherwise, and whenever a frame of the
        burst had to be sent again (the device may then have run the commands in another
        order), the COMMIT follows once every command is acknowledged.  With ``changed``
        nothing is committed after the burst.
        """
        exchange = self._exchange
        with exchange.gate.exclusive():
            batch: list[c.Command] = [c.Status()] if check else []
            batch += commands
            joined = commit and (
                not commands or (len(commands) == 1 and exchange.one_frame(commands[0]))
            )
            if joined:
                batch.append(c.Commit())
            mark = exchange.begin_check() if check else (0, 0)
            losses = exchange.losses
            seq = exchange.next_seq()
            try:
                replies = exchange.call(batch, self.window)
            except SessionLostError:
                if not check:
                    raise
                self.identify()  # someone else's session: ours again, the state unknown
                return Update(True, [], None, 0)
            head, replies = (replies[0], replies[1:]) if check else (None, replies)
            check_bytes = (0, 0)
            if head is not None:
                status = self._expect(head, c.StatusReply)
                check_bytes = (
                    len(codec.encode(seq, c.Status(), session=self.session or 0)),
                    len(codec.encode(seq, status)),
                )
                known = exchange.rebase(int(status.generation), mark)
                if status.session != self.session:
                    self.identify()
                    return Update(True, [], None, 0, check_bytes)
                if not known:
                    return Update(True, replies[: len(commands)], None, 0, check_bytes)
            frame: int | None = None
            commits = 0
            if joined:
                frame = int(self._expect(replies.pop(), c.CommitReply).frame)
                commits = 1
            if commit and (not joined or exchange.losses != losses):
                frame = self.commit()  # ordered now: every command was acknowledged
                commits += 1
            return Update(False, replies, frame, commits, check_bytes)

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
        size = self._bank_size()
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
        size = self._bank_size()
        length = size - offset if length is None else length
        reply = self._expect(self.send(c.ReadBank(bank, offset, length)), c.BankData)
        return bytes(reply.data)

    #: the IDENTIFY of a device that refused READ_FRAME_Z (it gets plain READ_FRAMEs)
    _frame_z_refused_by: c.IdentifyReply | None = None

    def read_frame(self, *, compressed: bool | None = None) -> np.ndarray:
        """The displayed frame as an ``(height, width, 3)`` uint8 array.

        ``compressed`` reads it as READ_FRAME_Z's zlib stream (SPEC.md 3.16), ``False`` as
        plain READ_FRAME bytes; ``None`` (the default) compresses whenever the device's
        IDENTIFY version offers it and it has not refused it.  Either way the frame is read
        in chunks; if the chunks come from different pictures the frame is read again.

        Raises
        ------
        LinkError
            The picture kept changing while it was read, or the device's compressed frame
            is not one of this frame's size (a stream that would inflate beyond it is
            refused, never inflated).
        DeviceRejectedError
            ``compressed=True`` and the device does not know READ_FRAME_Z.
        """
        profile = self._profile()
        h, w = profile.height, profile.width
        length = h * w * 3
        chosen = compressed is not None
        if compressed is None:
            compressed = _offers_frame_z(self.identity) and (
                self._frame_z_refused_by is not self.identity
            )
        if compressed:
            try:
                data = self._read_frame_z(length, profile.max_payload)
            except DeviceRejectedError as exc:
                if chosen or exc.code not in _NOT_OFFERED:
                    raise
                self._frame_z_refused_by = self.identity  # an older device: read it plain
            else:
                return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)
        return self._read_frame_plain(h, w)

    def _read_frame_z(self, length: int, max_payload: int) -> bytes:
        """The frame's RGB bytes read as READ_FRAME_Z slices: one reply's worth first (it
        tells the stream's length), then the rest; again if slices span two pictures or the
        inflated frame does not have the CRC the slices name."""
        first = max_data(c.FrameZData, max_payload)
        for _ in range(4):
            (job,) = self._exchange.jobs([c.ReadFrameZ(0, first)], self.window)
            head = job.result()
            assert isinstance(head, c.FrameZData)
            stream, pictures, frames = head.data, set(job.pictures), set(job.frames)
            if head.total > len(stream):
                rest = c.ReadFrameZ(len(stream), head.total - len(stream))
                (tail,) = self._exchange.jobs([rest], self.window)
                more = tail.result()
                assert isinstance(more, c.FrameZData)
                stream += more.data
                pictures |= tail.pictures
                frames |= tail.frames
            if len(pictures) > 1:
                continue  # the picture changed between slices
            try:
                rgb = inflate_frame(stream, length)
            except PayloadError as exc:
                raise LinkError(f"bad compressed frame from the device: {exc}") from None
            if zlib.crc32(rgb) == head.frame_crc:
                self.last_frame_number = max(frames)
                return rgb
        raise LinkError("the displayed frame kept changing (or failed its CRC) while it was read")

    def _read_frame_plain(self, h: int, w: int) -> np.ndarray:
        """The frame read as plain READ_FRAME chunks, checked against STATUS's CRC of the
        displayed frame when the chunks come from different video frames."""
        length = h * w * 3
        for _ in range(4):
            (job,) = self._exchange.jobs([c.ReadFrame(0, length)], self.window)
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
        fits = array.dtype == wire_dtype or array.dtype == wire_dtype.newbyteorder("=")
        if array.size and not fits and (array.min() < lo or array.max() > hi):
            raise ValueError(f"{kind.name} LUT values must lie in {lo}..{hi}")
        self.send(c.LoadLut(kind, processor, index, offset, array.astype(wire_dtype).tobytes()))


# ---------------------------------------------------------------------- ports


def _open_port(url: str, baudrate: int, exclusive: bool) -> SerialPort:
    """Open ``url`` with pyserial; another holder of an exclusive port is ``PortBusyError``."""
    try:
        port: SerialPort = serial.serial_for_url(
            url, baudrate=baudrate, timeout=POLL, exclusive=exclusive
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


_NOT_OFFERED = (c.ErrorCode.UNKNOWN_OPCODE, c.ErrorCode.UNSUPPORTED)


def _offers_frame_z(identity: c.IdentifyReply | None) -> bool:
    """Whether a device's IDENTIFY version (1.2 on) offers READ_FRAME_Z."""
    if identity is None:
        return False
    try:
        major, minor = (int(part) for part in identity.version.split(".")[:2])
    except ValueError:
        return False
    return (major, minor) >= (1, 2)


def _byte_view(data: bytes | bytearray | memoryview | np.ndarray) -> memoryview:
    """The bytes of ``data`` without copying; arrays must be uint8."""
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ValueError(f"bank data must be uint8, not {data.dtype}")
        data = np.ascontiguousarray(data)
    view = memoryview(data)  # type: ignore[arg-type]
    return view.cast("B") if view.format != "B" or view.ndim != 1 else view
