"""The protocol endpoint: bytes from the line in, reply bytes out, the ``Device`` in between.

Pure and deterministic like the device: no clock, no I/O.  The server owns the clock and
calls ``vblank()`` at every vertical blank of the video output; tests call it by hand.

Timing (SPEC section 1, "Passes and timing"):

``"fast"``
    A vertical blank happens as soon as a command needs one: COMMIT requests and applies at
    once; TRIGGER_PASS gets a frame of its own (a blank, then the pass).  Nothing ever
    waits, so ``receive`` answers every command it completes and ``vblank`` is never needed
    (the server's clock then only publishes frames).
``"faithful"``
    COMMIT is answered at once with the frame that will show it, and takes effect at the
    next ``vblank()``.  TRIGGER_PASS waits for the next blank, runs during the frame that
    follows and is answered at the blank after that (a pass costs one frame).  READ_FRAME
    while a commit waits is held until the commit is displayed, so that ``commit`` then
    ``read_frame`` gives the committed picture in both timings.  A held command holds every
    command behind it, so replies always leave in the order the commands came.

The bytes of banks and frames are the same in both timings (the device snapshots the staged
state when COMMIT arrives); only frame numbers differ.

Retransmissions: ``protocol.connection.Connection`` keeps the record of the last
``HISTORY`` replies and hands a repeated frame back as a ``Duplicate`` with its recorded
reply, so a retried pass with write-back runs once.  A repeat of a command that is still
held (not answered yet) is dropped here: its one reply comes when it is done.

Damaged frames (bad CRC, framing) are dropped without a reply; a frame with a good CRC but
an unknown opcode or a bad payload is answered with an ``ErrorReply``.  Both count in
STATUS ``errors``, as do commands the device refuses (``DeviceFault``).
"""

from __future__ import annotations

from collections import deque
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from protocol import commands as c
from protocol.codec import max_data
from protocol.connection import (
    DEFAULT_HISTORY,
    NEED_DATA,
    Connection,
    Duplicate,
    Received,
    Rejected,
)
from protocol.errors import EncodeError

from .core import Device
from .errors import DeviceFault

__all__ = ["Endpoint", "Timing", "TIMINGS", "HISTORY", "DEVICE_NAME", "DEVICE_VERSION"]

Timing = Literal["faithful", "fast"]
TIMINGS: tuple[Timing, ...] = ("faithful", "fast")
HISTORY = DEFAULT_HISTORY  #: replies kept for retransmissions (SPEC.md section 2.4)
DEVICE_NAME = "devicesim GMR-270 emulator"
DEVICE_VERSION = "1.0"
_MAX_INTERNAL = 32  # internal-error reports kept for the server to log


class Endpoint:
    """Feeds a device-role ``Connection`` and runs each command on ``device``.

    Parameters
    ----------
    device
        The emulated display processor; the endpoint does not close it.
    timing
        ``"fast"`` or ``"faithful"`` (see the module docstring).
    """

    def __init__(self, device: Device, timing: Timing = "fast") -> None:
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, not {timing!r}")
        self.device = device
        self.timing: Timing = timing
        self.connection = Connection(
            "device", max_payload=device.profile.max_payload, history=HISTORY
        )
        self._held: deque[tuple[int, c.Command]] = deque()
        self._running: tuple[int, c.TriggerPass, int] | None = None  # seq, pass, its frame
        self._out: list[bytes] = []
        self.refused = 0  #: commands answered with an ErrorReply
        self.vblanks = 0  #: vertical blanks so far (from the clock or, fast, on demand)
        self.generation = 0  #: changes whenever the displayed frame may have changed
        self._frame_cache: tuple[int, memoryview] | None = None
        #: unexpected exceptions (device bugs) answered as INTERNAL; the server logs them
        self.internal_errors: deque[str] = deque(maxlen=_MAX_INTERNAL)

    # ----------------------------------------------------------------- public interface

    @property
    def rejected(self) -> int:
        """Frames dropped or refused by the protocol layer (damaged, unknown, malformed)."""
        return self.connection.frames_rejected

    @property
    def errors(self) -> int:
        """What STATUS reports: rejected frames plus refused commands."""
        return self.rejected + self.refused

    def receive(self, data: bytes) -> bytes:
        """Take bytes from the line; return the replies now due, as wire bytes."""
        conn = self.connection
        conn.receive_data(data)
        while (event := conn.next_event()) is not NEED_DATA:
            if isinstance(event, Received):
                assert isinstance(event.message, c.Command)
                self._command(event.seq, event.message)
            elif isinstance(event, Duplicate):
                self._out.append(event.reply)
            elif isinstance(event, Rejected):
                code = event.error_code
                if code is not None and event.seq is not None:
                    self._reply(event.seq, c.ErrorReply(code, str(event.error)))
        return self._flush()

    def vblank(self) -> bytes:
        """The video clock's vertical blank: finish the running pass, apply a requested
        commit, count the frame, then run held commands until one must wait again.
        Returns the replies now due."""
        if self._running is not None:
            seq, command, frame = self._running
            self._running = None
            self._execute(seq, command, frame)
        self._blank()
        self._drain()
        return self._flush()

    def frame_rgbx(self) -> NDArray[np.uint8]:
        """The displayed frame as (height, width, 4) RGBX, X = 0 (what the video carries)."""
        return self.device.frame_rgbx()

    def frame_bytes(self) -> memoryview:
        """The displayed frame's RGB bytes (READ_FRAME's), cached until it may change."""
        cached = self._frame_cache
        if cached is not None and cached[0] == self.generation:
            return cached[1]
        data = self.device.frame_rgb().data.cast("B")  # no copy
        self._frame_cache = (self.generation, data)
        return data

    # ----------------------------------------------------------------- scheduling

    def _flush(self) -> bytes:
        out, self._out = self._out, []
        return b"".join(out)

    def _blank(self) -> None:
        if self.device.vblank():  # a commit took effect: the picture may change
            self.generation += 1
        self.vblanks += 1

    def _must_wait(self, command: c.Command) -> bool:
        """Faithful timing: whether ``command`` cannot run before the next vertical blank."""
        if self.timing == "fast":
            return False
        if self._held or self._running is not None:
            return True  # keep the order of replies
        if isinstance(command, c.TriggerPass):
            return True
        return isinstance(command, c.ReadFrame) and self.device.committing

    def _command(self, seq: int, command: c.Command) -> None:
        if self._is_held(seq, command):
            return  # a retransmission of a command not answered yet: one reply will come
        if self._must_wait(command):
            self._held.append((seq, command))
        else:
            self._execute(seq, command)

    def _is_held(self, seq: int, command: c.Command) -> bool:
        if self._running is not None and self._running[0] == seq:
            return self._running[1] == command
        return any(s == seq and m == command for s, m in self._held)

    def _drain(self) -> None:
        """Run held commands in order until one must wait for the next blank."""
        while self._held and self._running is None:
            seq, command = self._held[0]
            if isinstance(command, c.TriggerPass):
                self._held.popleft()
                self._running = (seq, command, self.device.frame_number)
            elif isinstance(command, c.ReadFrame) and self.device.committing:
                return
            else:
                self._held.popleft()
                self._execute(seq, command)

    # ----------------------------------------------------------------- execution

    def _reply(self, seq: int, reply: c.Reply) -> None:
        try:
            wire = self.connection.send(seq, reply)
        except EncodeError as exc:  # a reply that cannot be encoded is a device bug
            self.internal_errors.append(f"seq {seq}: cannot encode {reply!r:.200}: {exc}")
            self.refused += 1
            wire = self.connection.send(seq, c.ErrorReply(c.ErrorCode.INTERNAL, str(exc)))
        self._out.append(wire)

    def _execute(self, seq: int, command: c.Command, pass_frame: int | None = None) -> None:
        try:
            reply = self._run(command, pass_frame)
        except DeviceFault as fault:
            reply = c.ErrorReply(fault.code, fault.message)
        except Exception as exc:  # a device bug must not take the server down
            self.internal_errors.append(f"seq {seq}: {command!r:.200}: {exc!r}")
            self.generation += 1  # the state may have changed half-way
            reply = c.ErrorReply(c.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
        if isinstance(reply, c.ErrorReply):  # frames the protocol rejected are counted there
            self.refused += 1
        self._reply(seq, reply)

    def _run(self, command: c.Command, pass_frame: int | None) -> c.Reply:
        """Run one command on the device and build its successful reply."""
        dev = self.device
        if isinstance(command, c.LoadBank):  # the hot path first
            dev.load_bank(command.bank, command.offset, command.data)
            self.generation += 1
            return c.Ack()
        if isinstance(command, c.LoadLut):
            dev.load_lut(command.kind, command.processor, command.index, command.offset,
                         command.data)
            return c.Ack()
        if isinstance(command, c.ReadBank):
            self._check_reply_size(c.BankData, command.length)
            data = dev.read_bank(command.bank, command.offset, command.length)
            return c.BankData(command.bank, command.offset, data)
        if isinstance(command, c.ReadFrame):
            return self._read_frame(command)
        if isinstance(command, c.SetSelector):
            dev.set_selector(command.processor, command.path, command.source, command.index,
                             command.index2)
            return c.Ack()
        if isinstance(command, c.SetAlu):
            dev.set_alu(command.processor, command.op, command.shift)
            return c.Ack()
        if isinstance(command, c.SetRouting):
            dev.set_routing(command.processor, command.route, command.channel, command.bank)
            return c.Ack()
        if isinstance(command, c.SetDisplay):
            dev.set_display(command.mode, command.processor, command.banks)
            return c.Ack()
        if isinstance(command, c.Commit):
            dev.commit()
            if self.timing == "fast":
                self._blank()
                return c.CommitReply(dev.frame_number)
            return c.CommitReply(dev.frame_number + 1)
        if isinstance(command, c.TriggerPass):
            return self._trigger_pass(command, pass_frame)
        if isinstance(command, c.BankChecksum):
            return c.ChecksumReply(dev.bank_checksum(command.bank))
        if isinstance(command, c.Status):
            return c.StatusReply(
                frame=dev.frame_number, frame_crc=dev.frame_crc(), pending=dev.pending,
                committing=dev.committing, errors=self.errors,
            )
        if isinstance(command, c.Reset):
            dev.reset(command.width, command.height)
            self.generation += 1
            return c.Ack()
        if isinstance(command, c.Identify):
            return c.IdentifyReply(DEVICE_NAME, DEVICE_VERSION, self.timing, dev.profile)
        raise DeviceFault(c.ErrorCode.UNKNOWN_OPCODE, f"{type(command).__name__} not supported")

    def _trigger_pass(self, command: c.TriggerPass, pass_frame: int | None) -> c.Reply:
        dev = self.device
        if pass_frame is None:  # fast timing: the pass gets a frame of its own, now
            count = dev.profile.processors
            if not 0 <= command.processor < count:  # refuse before counting a frame
                raise DeviceFault(
                    c.ErrorCode.OUT_OF_RANGE,
                    f"processor {command.processor} not in 0..{count - 1}",
                )
            self._blank()
            pass_frame = dev.frame_number
        dev.trigger_pass(command.processor)
        self.generation += 1
        return c.PassReply(pass_frame)

    def _read_frame(self, command: c.ReadFrame) -> c.Reply:
        self._check_reply_size(c.FrameData, command.length)
        data = self.frame_bytes()
        end = command.offset + command.length
        if end > len(data):
            raise DeviceFault(
                c.ErrorCode.OUT_OF_RANGE,
                f"bytes {command.offset}..{end} outside the frame of {len(data)} bytes",
            )
        return c.FrameData(self.device.frame_number, command.offset,
                           bytes(data[command.offset:end]))

    def _check_reply_size(self, kind: type[c.BankData] | type[c.FrameData], length: int) -> None:
        limit = max_data(kind, self.connection.max_payload)
        if length > limit:
            raise DeviceFault(
                c.ErrorCode.OUT_OF_RANGE, f"length {length} exceeds {limit} bytes a reply carries"
            )
