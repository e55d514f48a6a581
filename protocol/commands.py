"""Every command and reply of the protocol, as frozen dataclasses that validate themselves.

The semantics of each command are specified in ``SPEC.md`` (section "Device model"); the
byte layout of each payload is specified there too and implemented in ``codec``.  A
dataclass checks only what it can know alone (field ranges of the wire format); the device
checks the rest against its profile and answers with an ``ErrorReply``.

What each command *is* to both ends (does it change state, is it staged, does it wait for
the vertical blank ...) is one table, ``FACTS``, in the style of h11's ``_state.py``: the
device endpoint schedules by it and the host predicts the state generation by it, so the
rules live in one place instead of in ``isinstance`` chains on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import ClassVar

from .errors import EncodeError
from .profile import Profile

__all__ = [
    "Opcode",
    "ErrorCode",
    "Source",
    "AluOp",
    "Route",
    "DisplayMode",
    "LutKind",
    "Command",
    "Reply",
    "Identify",
    "Reset",
    "Status",
    "LoadBank",
    "ReadBank",
    "BankChecksum",
    "LoadLut",
    "SetSelector",
    "SetAlu",
    "SetRouting",
    "SetDisplay",
    "Commit",
    "TriggerPass",
    "ReadFrame",
    "ReadFrameZ",
    "IdentifyReply",
    "Ack",
    "StatusReply",
    "BankData",
    "ChecksumReply",
    "CommitReply",
    "PassReply",
    "FrameData",
    "FrameZData",
    "ErrorReply",
    "Wait",
    "CommandFacts",
    "FACTS",
    "facts",
    "changes_state",
    "waits_for_vblank",
]


class Opcode(IntEnum):
    """Command opcodes; a reply to command ``op`` has opcode ``op | 0x80``."""

    IDENTIFY = 0x01
    RESET = 0x02
    STATUS = 0x03
    LOAD_BANK = 0x10
    READ_BANK = 0x11
    BANK_CHECKSUM = 0x12
    LOAD_LUT = 0x20
    SET_SELECTOR = 0x30
    SET_ALU = 0x31
    SET_ROUTING = 0x32
    SET_DISPLAY = 0x33
    COMMIT = 0x40
    TRIGGER_PASS = 0x41
    READ_FRAME = 0x50
    READ_FRAME_Z = 0x51
    ERROR = 0x7F  #: reply only: the command was refused


class ErrorCode(IntEnum):
    """Typed reasons a device refuses a command (carried by ``ErrorReply``)."""

    UNKNOWN_OPCODE = 1  #: the opcode is not a command this device knows
    BAD_PAYLOAD = 2  #: payload length or layout does not match the opcode
    OUT_OF_RANGE = 3  #: an index, offset or length lies outside the profile's limits
    UNSUPPORTED = 4  #: valid command the profile does not offer (e.g. bank pairs)
    BAD_STATE = 5  #: the command is not valid in the current configuration
    INTERNAL = 6  #: the device failed; it cannot promise the command had no effect
    STALE_SESSION = 7  #: the command's session token is not the device's current session


class Source(IntEnum):
    """What an input path reads (SET_SELECTOR)."""

    BANK = 0  #: bank ``index`` through an input LUT of ``input_lut_entries``
    PREVIOUS = 1  #: output channel ``index`` (0=R,1=G,2=B) of the previous processor
    BANK_PAIR = 2  #: banks ``index`` (high byte) and ``index2`` (low byte), pair LUT


class AluOp(IntEnum):
    ADD = 0  #: A + B
    SUB = 1  #: A - B


class Route(IntEnum):
    """Where a processor's output goes when it is evaluated."""

    DISPLAY = 0  #: nowhere but the live display (if the display shows this processor)
    WRITEBACK = 1  #: a triggered pass writes output channel ``channel`` into bank ``bank``


class DisplayMode(IntEnum):
    LIVE = 0  #: show processor ``processor``'s R, G, B output, recomputed from live state
    BANKS = 1  #: show banks ``banks[0..2]`` as R, G, B


class LutKind(IntEnum):
    INPUT = 0  #: input LUT of (processor, path ``index``): signed 16-bit values
    OUTPUT = 1  #: output LUT of (processor, channel ``index``): unsigned 8-bit values


# --------------------------------------------------------------------------- commands


@dataclass(frozen=True)
class Command:
    """Base of every command; ``OPCODE`` is the opcode of each concrete class."""

    OPCODE: ClassVar[Opcode]


@dataclass(frozen=True)
class Reply:
    """Base of every reply."""


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise EncodeError(what)


def _u8(v: int, name: str) -> None:
    _check(0 <= v <= 0xFF, f"{name}={v} not in 0..255")


def _u32(v: int, name: str) -> None:
    _check(0 <= v <= 0xFFFFFFFF, f"{name}={v} not in 0..2**32-1")


@dataclass(frozen=True)
class Identify(Command):
    """Ask for the device's identity and profile."""

    OPCODE: ClassVar[Opcode] = Opcode.IDENTIFY


@dataclass(frozen=True)
class Reset(Command):
    """Clear banks, LUTs and configuration; a ``width``/``height`` of 0 keeps the current one."""

    OPCODE: ClassVar[Opcode] = Opcode.RESET

    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        _check(0 <= self.width <= 0xFFFF and 0 <= self.height <= 0xFFFF, "size not in 0..65535")


@dataclass(frozen=True)
class Status(Command):
    """Ask for frame counter, displayed-frame CRC and pending state."""

    OPCODE: ClassVar[Opcode] = Opcode.STATUS


@dataclass(frozen=True)
class LoadBank(Command):
    """Write ``data`` into bank ``bank`` at byte ``offset`` (row-major, width * height)."""

    OPCODE: ClassVar[Opcode] = Opcode.LOAD_BANK

    bank: int
    offset: int
    data: bytes

    def __post_init__(self) -> None:
        _u8(self.bank, "bank")
        _u32(self.offset, "offset")


@dataclass(frozen=True)
class ReadBank(Command):
    """Read ``length`` bytes of bank ``bank`` from byte ``offset``."""

    OPCODE: ClassVar[Opcode] = Opcode.READ_BANK

    bank: int
    offset: int
    length: int

    def __post_init__(self) -> None:
        _u8(self.bank, "bank")
        _u32(self.offset, "offset")
        _u32(self.length, "length")


@dataclass(frozen=True)
class BankChecksum(Command):
    """Ask for the CRC-32 of the whole of bank ``bank``."""

    OPCODE: ClassVar[Opcode] = Opcode.BANK_CHECKSUM

    bank: int

    def __post_init__(self) -> None:
        _u8(self.bank, "bank")


@dataclass(frozen=True)
class LoadLut(Command):
    """Stage entries ``offset ..`` of one LUT; ``data`` is little-endian (int16 or uint8)."""

    OPCODE: ClassVar[Opcode] = Opcode.LOAD_LUT

    kind: LutKind
    processor: int
    index: int  #: path (INPUT) or channel (OUTPUT)
    offset: int
    data: bytes

    def __post_init__(self) -> None:
        _u8(self.processor, "processor")
        _u8(self.index, "index")
        _u32(self.offset, "offset")
        if self.kind == LutKind.INPUT:
            _check(len(self.data) % 2 == 0, "input LUT data must be whole int16 values")


@dataclass(frozen=True)
class SetSelector(Command):
    """Stage what input path ``path`` of processor ``processor`` reads."""

    OPCODE: ClassVar[Opcode] = Opcode.SET_SELECTOR

    processor: int
    path: int
    source: Source
    index: int = 0
    index2: int = 0

    def __post_init__(self) -> None:
        for name in ("processor", "path", "index", "index2"):
            _u8(getattr(self, name), name)


@dataclass(frozen=True)
class SetAlu(Command):
    """Stage the ALU of a processor: ``sat13((A op B) >> shift)``."""

    OPCODE: ClassVar[Opcode] = Opcode.SET_ALU

    processor: int
    op: AluOp
    shift: int = 0

    def __post_init__(self) -> None:
        _u8(self.processor, "processor")
        _check(0 <= self.shift <= 15, f"shift={self.shift} not in 0..15")


@dataclass(frozen=True)
class SetRouting(Command):
    """Stage where a processor's output goes."""

    OPCODE: ClassVar[Opcode] = Opcode.SET_ROUTING

    processor: int
    route: Route
    channel: int = 0
    bank: int = 0

    def __post_init__(self) -> None:
        for name in ("processor", "channel", "bank"):
            _u8(getattr(self, name), name)


@dataclass(frozen=True)
class SetDisplay(Command):
    """Stage what the video output shows."""

    OPCODE: ClassVar[Opcode] = Opcode.SET_DISPLAY

    mode: DisplayMode
    processor: int = 0
    banks: tuple[int, int, int] = (0, 0, 0)

    def __post_init__(self) -> None:
        _u8(self.processor, "processor")
        _check(len(self.banks) == 3, "display needs three banks")
        for b in self.banks:
            _u8(b, "bank")


@dataclass(frozen=True)
class Commit(Command):
    """Make everything staged visible together at the next vertical blank."""

    OPCODE: ClassVar[Opcode] = Opcode.COMMIT


@dataclass(frozen=True)
class TriggerPass(Command):
    """Evaluate processor ``processor`` once over the frame and route its output."""

    OPCODE: ClassVar[Opcode] = Opcode.TRIGGER_PASS

    processor: int

    def __post_init__(self) -> None:
        _u8(self.processor, "processor")


@dataclass(frozen=True)
class ReadFrame(Command):
    """Read ``length`` bytes of the displayed RGB frame (row-major, 3 bytes a pixel)."""

    OPCODE: ClassVar[Opcode] = Opcode.READ_FRAME

    offset: int
    length: int

    def __post_init__(self) -> None:
        _u32(self.offset, "offset")
        _u32(self.length, "length")


@dataclass(frozen=True)
class ReadFrameZ(Command):
    """Read ``length`` bytes from ``offset`` of the zlib stream of the displayed RGB frame.

    The stream is the frame's READ_FRAME bytes compressed once per picture (SPEC.md 3.16),
    so a host reads it in chunks like any bulk read and a 786 KB picture of a few flat
    areas crosses the line in a fraction of its size.
    """

    OPCODE: ClassVar[Opcode] = Opcode.READ_FRAME_Z

    offset: int
    length: int

    def __post_init__(self) -> None:
        _u32(self.offset, "offset")
        _u32(self.length, "length")


# --------------------------------------------------------------------------- replies


@dataclass(frozen=True)
class IdentifyReply(Reply):
    """Identity and profile, and the new session this IDENTIFY opened (SPEC.md 2.5)."""

    device: str
    version: str
    timing: str  #: "faithful" or "fast"
    profile: Profile
    session: int  #: the new session token, non-zero; every later command must carry it
    generation: int  #: the device's state generation now

    def __post_init__(self) -> None:
        _check(1 <= self.session <= 0xFFFFFFFF, f"session={self.session} not in 1..2**32-1")
        _u32(self.generation, "generation")


@dataclass(frozen=True)
class Ack(Reply):
    """The command was done (or staged).

    ``command`` is the opcode of the command acknowledged: it gives the reply its opcode
    (``command | 0x80``) and is filled in when an Ack is decoded.  It does not take part in
    equality, so ``Ack() == Ack(command=Opcode.RESET)``; a device may build a bare ``Ack()``
    and let ``Connection.send`` fill in the command it is replying to.
    """

    command: Opcode | None = field(default=None, compare=False)


@dataclass(frozen=True)
class StatusReply(Reply):
    frame: int  #: number of the frame now displayed (counts vertical blanks)
    frame_crc: int  #: CRC-32 of the displayed RGB frame
    pending: bool  #: staged changes not yet committed
    committing: bool  #: changes (a commit, bank writes, a reset) wait for the next blank
    errors: int  #: frames rejected plus commands refused, so far
    session: int  #: the device's current session token (0: no IDENTIFY yet)
    generation: int  #: the device's state generation (SPEC.md 2.6)

    def __post_init__(self) -> None:
        for name in ("frame", "frame_crc", "errors", "session", "generation"):
            _u32(getattr(self, name), name)


@dataclass(frozen=True)
class BankData(Reply):
    bank: int
    offset: int
    data: bytes


@dataclass(frozen=True)
class ChecksumReply(Reply):
    crc: int


@dataclass(frozen=True)
class CommitReply(Reply):
    frame: int  #: the first frame that shows the committed state


@dataclass(frozen=True)
class PassReply(Reply):
    frame: int  #: the frame during which the pass ran


@dataclass(frozen=True)
class FrameData(Reply):
    frame: int
    offset: int
    data: bytes


@dataclass(frozen=True)
class FrameZData(Reply):
    """A slice of the displayed frame's zlib stream, with what tells pictures apart.

    ``total`` and ``frame_crc`` name the picture the slice comes from: slices of one
    stream all carry the same pair, and the inflated stream's CRC-32 is ``frame_crc``.
    ``data`` is ``stream[offset : offset + length]``, shorter at the stream's end.
    """

    frame: int  #: number of the frame displayed when the slice was taken
    frame_crc: int  #: CRC-32 of the frame's RGB bytes (STATUS ``frame_crc``)
    total: int  #: length of the whole compressed stream, in bytes
    offset: int
    data: bytes

    def __post_init__(self) -> None:
        for name in ("frame", "frame_crc", "total", "offset"):
            _u32(getattr(self, name), name)


@dataclass(frozen=True)
class ErrorReply(Reply):
    code: ErrorCode
    message: str


# --------------------------------------------------------------------------- facts


class Wait(Enum):
    """When a command runs in faithful timing (SPEC.md section 1, "Passes and timing")."""

    NONE = "none"  #: as soon as every command before it has run
    FRAME = "frame"  #: at the next vertical blank; it runs during the frame that follows
    SHOWN = "shown"  #: once the displayed frame shows every change made before it


@dataclass(frozen=True, slots=True)
class CommandFacts:
    """What one command is to both ends of the link.

    ``changes_state``
        A successful run advances the state generation by 1 (SPEC.md 2.6).
    ``staged``
        It writes the staged state only; COMMIT makes it live.
    ``writes_picture``
        It may change the displayed picture without a commit (bank memory, a reset): the
        change shows from the next vertical blank.
    ``reads_picture``
        Its reply reports the displayed frame (in fast timing a blank comes first if the
        picture has changes waiting).
    ``faithful_wait``
        When it runs in faithful timing.
    ``blank_after_in_fast``
        In fast timing a vertical blank follows it before its reply.
    ``opens_session``
        Accepted whatever session it carries; it starts a new session.
    """

    changes_state: bool = False
    staged: bool = False
    writes_picture: bool = False
    reads_picture: bool = False
    faithful_wait: Wait = Wait.NONE
    blank_after_in_fast: bool = False
    opens_session: bool = False


_STAGED = CommandFacts(changes_state=True, staged=True)
_READ = CommandFacts()

#: The one table of per-command facts, by opcode.
FACTS: dict[Opcode, CommandFacts] = {
    Opcode.IDENTIFY: CommandFacts(opens_session=True),
    Opcode.RESET: CommandFacts(changes_state=True, writes_picture=True),
    Opcode.STATUS: CommandFacts(reads_picture=True),
    Opcode.LOAD_BANK: CommandFacts(changes_state=True, writes_picture=True),
    Opcode.READ_BANK: _READ,
    Opcode.BANK_CHECKSUM: _READ,
    Opcode.LOAD_LUT: _STAGED,
    Opcode.SET_SELECTOR: _STAGED,
    Opcode.SET_ALU: _STAGED,
    Opcode.SET_ROUTING: _STAGED,
    Opcode.SET_DISPLAY: _STAGED,
    Opcode.COMMIT: CommandFacts(changes_state=True, blank_after_in_fast=True),
    Opcode.TRIGGER_PASS: CommandFacts(
        changes_state=True,
        writes_picture=True,
        faithful_wait=Wait.FRAME,
        blank_after_in_fast=True,
    ),
    Opcode.READ_FRAME: CommandFacts(reads_picture=True, faithful_wait=Wait.SHOWN),
    Opcode.READ_FRAME_Z: CommandFacts(reads_picture=True, faithful_wait=Wait.SHOWN),
}


def facts(command: Command | Opcode) -> CommandFacts:
    """The facts of a command (or of a command opcode)."""
    return FACTS[command if isinstance(command, Opcode) else command.OPCODE]


def changes_state(command: Command | Opcode) -> bool:
    """Whether running ``command`` successfully advances the device's state generation."""
    return facts(command).changes_state


def waits_for_vblank(command: Command | Opcode) -> bool:
    """Whether ``command`` may wait for a vertical blank in faithful timing (a host allows
    it a frame period or two more before it times out)."""
    return facts(command).faithful_wait is not Wait.NONE
