"""The protocol endpoint: bytes from the line in, reply bytes out, the ``Device`` in between.

Pure and deterministic like the device: no clock, no I/O.  The server owns the clock and
calls ``tick()`` at every tick of the video clock; tests call ``vblank()`` by hand.

What each command is (does it change state, wait for the blank, write the picture ...) comes
from one table, ``protocol.commands.FACTS``; this module only applies it.

Timing (SPEC section 1, "Frames" and "Passes and timing"):

``"fast"``
    A vertical blank happens as soon as something needs one: right after a COMMIT (which
    then shows at once) and after a TRIGGER_PASS, before a READ_FRAME or STATUS while
    changes wait to be shown, and at a clock ``tick()`` while changes wait.  Nothing waits.
``"faithful"``
    Vertical blanks come from the clock only.  COMMIT is answered at once with the frame
    that will show it.  TRIGGER_PASS waits for the next blank, runs during the frame that
    follows and is answered at the blank after that (a pass costs one frame).  READ_FRAME
    waits until the displayed frame shows every change made before it.  A waiting command
    holds every command behind it, so replies always leave in the order the commands came.

A frame number names one picture: the displayed frame is the picture computed at the last
blank, and bank writes, passes and resets show from the next blank (until then the endpoint
keeps the displayed frame, ``frame_rgbx()``).  ``picture`` counts the blanks at which the
displayed picture may have changed, so the server publishes only then.

Sessions and retransmissions are the ``Connection``'s (SPEC 2.4, 2.5): a stale command
arrives as a ``Rejected`` event and is refused; a repeat of an answered command arrives as a
``Duplicate`` and gets its recorded reply; a repeat of a command still held is dropped.
Every refusal, duplicate and reply leaves in its place in the order of the stream.

Back-pressure (SPEC 2.7): ``receive(data, max_output=n)`` stops running commands once ``n``
reply bytes are due and leaves the rest buffered (``backlog``); in faithful timing at most
``MAX_HELD`` commands wait, and past that no further frame is even decoded, so the server,
which stops reading the line while ``backlog`` is high, pushes back on the host.
"""

from __future__ import annotations

import zlib
from collections import deque
from collections.abc import Callable
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from protocol import commands as c
from protocol.codec import deflate_frame, max_data
from protocol.commands import Opcode, Wait
from protocol.connection import (
    DEFAULT_HISTORY,
    Connection,
    Duplicate,
    NeedData,
    Received,
    Rejected,
    new_session_token,
)
from protocol.errors import EncodeError

from .core import Device
from .core.device import rgb_from_rgbx
from .errors import DeviceFault

__all__ = [
    "Endpoint",
    "Timing",
    "TIMINGS",
    "HISTORY",
    "MAX_HELD",
    "DEVICE_NAME",
    "DEVICE_VERSION",
]

Timing = Literal["faithful", "fast"]
TIMINGS: tuple[Timing, ...] = ("faithful", "fast")
HISTORY: Final = DEFAULT_HISTORY  #: replies kept for retransmissions (SPEC.md section 2.4)
MAX_HELD: Final = 64  #: faithful timing: commands held before decoding pauses (SPEC 2.7)
DEVICE_NAME = "devicesim GMR-270 emulator"
DEVICE_VERSION = "1.2"  #: 1.2: READ_FRAME_Z
_MAX_INTERNAL = 32  # internal-error reports kept for the server to log
_U32 = 0xFFFFFFFF

_Item = Received | Rejected | Duplicate
U8 = NDArray[np.uint8]


class Endpoint:
    """Feeds a device-role ``Connection`` and runs each command on ``device``.

    Parameters
    ----------
    device
        The emulated display processor; the endpoint does not close it.
    timing
        ``"fast"`` or ``"faithful"`` (see the module docstring).
    new_session
        Where session tokens come from (random by default; inject for reproducible runs).
    """

    MAX_HELD: Final = MAX_HELD

    def __init__(
        self,
        device: Device,
        timing: Timing = "fast",
        *,
        new_session: Callable[[], int] = new_session_token,
    ) -> None:
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, not {timing!r}")
        self.device = device
        self.timing: Timing = timing
        self.connection = Connection(
            "device",
            max_payload=device.profile.max_payload,
            history=HISTORY,
            new_session=new_session,
        )
        self._queue: deque[_Item] = deque()  # decoded, not yet answered, in stream order
        self._running: tuple[Received, int] | None = None  # faithful: a pass and its frame
        self._at_blank = False  # faithful: a blank just happened; a held pass may start
        self._out: list[bytes] = []
        self._out_size = 0
        self._shown: U8 | None = None  # the displayed frame, kept while changes wait
        self._unshown = False  # bank memory or a reset changed since the last blank
        self._rgb: tuple[U8, memoryview, int | None] | None = None  # RGB bytes and CRC
        self._z: tuple[memoryview, bytes] | None = None  # RGB bytes and their zlib stream
        self.deflated = 0  #: frames compressed for READ_FRAME_Z (once per picture read)
        self.refused = 0  #: commands answered with an ErrorReply after decoding
        self.vblanks = 0  #: vertical blanks so far (from the clock or, fast, on demand)
        self.generation = 0  #: the state generation (SPEC 2.6), what STATUS reports
        self.picture = 0  #: blanks at which the displayed picture may have changed
        #: unexpected exceptions (device bugs) answered as INTERNAL; the server logs them
        self.internal_errors: deque[str] = deque(maxlen=_MAX_INTERNAL)
        self._handlers: dict[Opcode, Callable[[c.Command, Received], c.Reply]] = {
            Opcode.IDENTIFY: self._identify,
            Opcode.RESET: self._reset,
            Opcode.STATUS: self._status,
            Opcode.LOAD_BANK: self._load_bank,
            Opcode.READ_BANK: self._read_bank,
            Opcode.BANK_CHECKSUM: self._bank_checksum,
            Opcode.LOAD_LUT: self._load_lut,
            Opcode.SET_SELECTOR: self._set_selector,
            Opcode.SET_ALU: self._set_alu,
            Opcode.SET_ROUTING: self._set_routing,
            Opcode.SET_DISPLAY: self._set_display,
            Opcode.COMMIT: self._commit,
            Opcode.TRIGGER_PASS: self._pass_now,
            Opcode.READ_FRAME: self._read_frame,
            Opcode.READ_FRAME_Z: self._read_frame_z,
        }

    # ----------------------------------------------------------------- public interface

    @property
    def rejected(self) -> int:
        """Frames dropped or refused by the protocol layer (damaged, unknown, malformed,
        stale)."""
        return self.connection.frames_rejected

    @property
    def errors(self) -> int:
        """What STATUS reports: rejected frames plus refused commands."""
        return self.rejected + self.refused

    @property
    def session(self) -> int:
        """The current session token (0 before the first IDENTIFY)."""
        return self.connection.session or 0

    @property
    def frame_number(self) -> int:
        """The number of the displayed frame."""
        return self.device.frame_number

    @property
    def held(self) -> int:
        """Commands (and answers to send in their place) decoded and not yet answered."""
        return len(self._queue) + (self._running is not None)

    @property
    def backlog(self) -> int:
        """Work buffered and not yet done: bytes of complete frames not yet decoded plus
        held commands.  0 means every complete frame received has been answered."""
        return self.connection.backlog + self.held

    @property
    def changes_waiting(self) -> bool:
        """Changes wait for the next blank to show (STATUS ``committing``)."""
        return self._unshown or self.device.committing

    def receive(self, data: bytes, *, max_output: int | None = None) -> bytes:
        """Take bytes from the line; return the replies now due, as wire bytes.

        With ``max_output``, commands stop running once that many reply bytes are due (the
        last reply may pass it); the rest stays buffered and ``receive(b"")`` goes on."""
        if data:
            self.connection.receive_data(data)
        self._pump(max_output)
        return self._flush()

    def vblank(self, *, max_output: int | None = None) -> bytes:
        """The video clock's vertical blank: finish the running pass, apply a requested
        commit, count the frame, then run held commands until one must wait again.
        Returns the replies now due."""
        if self._running is not None:
            event, frame = self._running
            self._running = None
            self._execute(event, pass_frame=frame)
        self._blank()
        self._at_blank = True
        self._pump(max_output)
        return self._flush()

    def tick(self, *, max_output: int | None = None) -> bytes:
        """One tick of the server's video clock: in faithful timing the vertical blank; in
        fast timing a blank only if changes wait to be shown (so bank loads reach the video
        output within a tick).  Returns the replies now due."""
        if self.timing == "faithful":
            return self.vblank(max_output=max_output)
        if self.changes_waiting:
            self._blank()
        self._pump(max_output)
        return self._flush()

    def frame_rgbx(self) -> U8:
        """The displayed frame as (height, width, 4) RGBX, X = 0 (what the video carries)."""
        return self._shown if self._shown is not None else self.device.frame_rgbx()

    def frame_bytes(self) -> memoryview:
        """The displayed frame's RGB bytes (READ_FRAME's), made once per picture."""
        return self._frame_rgb()[1]

    def frame_crc(self) -> int:
        """CRC-32 of the displayed frame's RGB bytes (STATUS ``frame_crc``)."""
        rgbx, data, crc = self._frame_rgb()
        if crc is None:
            crc = zlib.crc32(data)
            self._rgb = (rgbx, data, crc)
        return crc

    def frame_stream(self) -> bytes:
        """The displayed frame's zlib stream (READ_FRAME_Z's), made once per picture."""
        data = self.frame_bytes()
        if self._z is None or self._z[0] is not data:
            self._z = (data, deflate_frame(data))
            self.deflated += 1
        return self._z[1]

    # ----------------------------------------------------------------- scheduling

    def _flush(self) -> bytes:
        out, self._out, self._out_size = self._out, [], 0
        return b"".join(out)

    def _emit(self, wire: bytes) -> None:
        self._out.append(wire)
        self._out_size += len(wire)

    def _frame_rgb(self) -> tuple[U8, memoryview, int | None]:
        rgbx = self.frame_rgbx()
        if self._rgb is None or self._rgb[0] is not rgbx:
            rgb = self.device.frame_rgb() if self._shown is None else rgb_from_rgbx(rgbx)
            self._rgb = (rgbx, rgb.data.cast("B"), None)  # no copy
        return self._rgb

    def _blank(self) -> None:
        changed = self.device.vblank() or self._unshown  # a commit took effect, or banks
        self._unshown = False
        self._shown = None
        self.vblanks += 1
        if changed:
            self.picture += 1

    def _pin(self) -> None:
        """Keep the displayed frame before a change that shows only from the next blank."""
        if self._shown is None:
            self._shown = self.device.frame_rgbx()

    def _pump(self, max_output: int | None) -> None:
        """Answer queued items in order and decode more frames, until an item must wait,
        ``max_output`` reply bytes are due, or no complete frame is left."""
        conn = self.connection
        while max_output is None or self._out_size < max_output:
            if self._queue and self._step(self._queue[0]):
                self._queue.popleft()
                continue
            if self.held >= MAX_HELD:
                break  # the head waits and enough wait behind it: decoding pauses
            event = conn.next_event()
            if isinstance(event, NeedData):
                break
            if isinstance(event, Rejected) and event.error_code is None:
                continue  # damaged: nothing of it is trusted, nothing is answered
            self._queue.append(event)
        else:
            return  # output limit: the blank's work goes on at the next call
        self._at_blank = False

    def _step(self, item: _Item) -> bool:
        """Answer the head of the queue if it may run now; False if it must wait."""
        if self._running is not None:
            return False  # faithful: everything waits for the pass, even an answer
        if isinstance(item, Duplicate):
            self._emit(item.reply)
            return True
        if isinstance(item, Rejected):
            code = item.error_code
            assert code is not None
            self._reply(item, c.ErrorReply(code, str(item.error)))
            return True
        command = item.message
        assert isinstance(command, c.Command)
        facts = c.facts(command)
        if self.timing == "fast":
            if facts.reads_picture and self.changes_waiting:
                self._blank()  # the picture it reports first shows every change
            self._execute(item)
            return True
        if facts.faithful_wait is Wait.SHOWN and self.changes_waiting:
            return False
        if facts.faithful_wait is Wait.FRAME:
            if not self._at_blank:
                return False
            self._start_pass(item)
            return True
        self._execute(item)
        return True

    def _start_pass(self, event: Received) -> None:
        command = event.message
        assert isinstance(command, c.TriggerPass)
        count = self.device.profile.processors
        if not 0 <= command.processor < count:  # refused at once, costing no frame
            self.refused += 1
            self._reply(
                event,
                c.ErrorReply(
                    c.ErrorCode.OUT_OF_RANGE, f"processor {command.processor} not in 0..{count - 1}"
                ),
            )
            return
        self._running = (event, self.device.frame_number)
        self._at_blank = False  # one pass a frame

    # ----------------------------------------------------------------- execution

    def _reply(self, event: Received | Rejected, reply: c.Reply) -> None:
        try:
            wire = self.connection.answer(event, reply)
        except EncodeError as exc:  # a reply that cannot be encoded is a device bug
            seq = event.seq
            self.internal_errors.append(f"seq {seq}: cannot encode {reply!r:.200}: {exc}")
            self.refused += 1
            wire = self.connection.answer(event, c.ErrorReply(c.ErrorCode.INTERNAL, str(exc)))
        self._emit(wire)

    def _execute(self, event: Received, pass_frame: int | None = None) -> None:
        command = event.message
        assert isinstance(command, c.Command)
        facts = c.facts(command)
        try:
            if facts.writes_picture and not (
                self.timing == "fast" and facts.blank_after_in_fast or pass_frame is not None
            ):
                self._pin()  # no blank follows at once: keep the frame on display
            if pass_frame is not None:
                reply = self._pass_done(command, pass_frame)
            else:
                reply = self._handlers[command.OPCODE](command, event)
        except DeviceFault as fault:
            reply = c.ErrorReply(fault.code, fault.message)
        except Exception as exc:  # a device bug must not take the server down
            self.internal_errors.append(f"seq {event.seq}: {command!r:.200}: {exc!r}")
            reply = c.ErrorReply(c.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
            if facts.changes_state:  # it may have changed the state half-way: say so
                self.generation = (self.generation + 1) & _U32
                self._unshown = True
        else:
            if facts.changes_state:
                self.generation = (self.generation + 1) & _U32
        if isinstance(reply, c.ErrorReply):  # frames the protocol rejected are counted there
            self.refused += 1
        elif self.timing == "fast" and facts.blank_after_in_fast:
            self._blank()  # before the reply leaves: the host then finds it on display
        self._reply(event, reply)

    # One handler per command: run it on the device and build its successful reply.

    def _identify(self, command: c.Command, event: Received) -> c.Reply:
        assert event.session is not None  # the Connection opened it
        return c.IdentifyReply(
            DEVICE_NAME,
            DEVICE_VERSION,
            self.timing,
            self.device.profile,
            event.session,
            self.generation,
        )

    def _reset(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.Reset)
        self.device.reset(command.width, command.height)
        self._unshown = True
        return c.Ack()

    def _status(self, command: c.Command, event: Received) -> c.Reply:
        dev = self.device
        return c.StatusReply(
            frame=dev.frame_number & _U32,
            frame_crc=self.frame_crc(),
            pending=dev.pending,
            committing=self.changes_waiting,
            errors=self.errors & _U32,
            session=self.session,
            generation=self.generation,
        )

    def _load_bank(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.LoadBank)
        self.device.load_bank(command.bank, command.offset, command.data)
        if command.data:
            self._unshown = True
        return c.Ack()

    def _read_bank(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.ReadBank)
        self._check_reply_size(c.BankData, command.length)
        data = self.device.read_bank(command.bank, command.offset, command.length)
        return c.BankData(command.bank, command.offset, data)

    def _bank_checksum(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.BankChecksum)
        return c.ChecksumReply(self.device.bank_checksum(command.bank))

    def _load_lut(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.LoadLut)
        self.device.load_lut(
            command.kind, command.processor, command.index, command.offset, command.data
        )
        return c.Ack()

    def _set_selector(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.SetSelector)
        self.device.set_selector(
            command.processor, command.path, command.source, command.index, command.index2
        )
        return c.Ack()

    def _set_alu(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.SetAlu)
        self.device.set_alu(command.processor, command.op, command.shift)
        return c.Ack()

    def _set_routing(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.SetRouting)
        self.device.set_routing(command.processor, command.route, command.channel, command.bank)
        return c.Ack()

    def _set_display(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.SetDisplay)
        self.device.set_display(command.mode, command.processor, command.banks)
        return c.Ack()

    def _commit(self, command: c.Command, event: Received) -> c.Reply:
        self.device.commit()
        # fast: the blank that follows shows it; faithful: the clock's next blank does
        return c.CommitReply((self.device.frame_number + 1) & _U32)

    def _pass_now(self, command: c.Command, event: Received) -> c.Reply:
        """Fast timing: the pass runs during the current frame; a blank follows it."""
        return self._pass_done(command, self.device.frame_number)

    def _pass_done(self, command: c.Command, frame: int) -> c.Reply:
        assert isinstance(command, c.TriggerPass)
        self.device.trigger_pass(command.processor)
        self._unshown = True
        return c.PassReply(frame & _U32)

    def _read_frame(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.ReadFrame)
        self._check_reply_size(c.FrameData, command.length)
        data = self.frame_bytes()
        end = command.offset + command.length
        if end > len(data):
            raise DeviceFault(
                c.ErrorCode.OUT_OF_RANGE,
                f"bytes {command.offset}..{end} outside the frame of {len(data)} bytes",
            )
        return c.FrameData(
            self.device.frame_number & _U32, command.offset, bytes(data[command.offset : end])
        )

    def _read_frame_z(self, command: c.Command, event: Received) -> c.Reply:
        assert isinstance(command, c.ReadFrameZ)
        self._check_reply_size(c.FrameZData, command.length)
        stream = self.frame_stream()  # a slice at or past its end is empty (SPEC 3.16)
        end = command.offset + command.length
        return c.FrameZData(
            self.device.frame_number & _U32,
            self.frame_crc(),
            len(stream),
            command.offset,
            stream[command.offset : end],
        )

    def _check_reply_size(
        self, kind: type[c.BankData] | type[c.FrameData] | type[c.FrameZData], length: int
    ) -> None:
        limit = max_data(kind, self.connection.max_payload)
        if length > limit:
            raise DeviceFault(
                c.ErrorCode.OUT_OF_RANGE, f"length {length} exceeds {limit} bytes a reply carries"
            )
