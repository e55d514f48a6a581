"""Messages to payloads and back: the byte layout of every command and reply (SPEC.md §3).

Fixed-size messages are described by one table (``_LAYOUTS``: struct format and field
converters); the few with variable parts (bank and LUT data, strings, the profile) have
small hand-written functions.  Decoding checks the payload length against the layout before
unpacking, converts enum fields and lets the dataclasses validate ranges; any failure is a
``PayloadError`` carrying the frame's sequence number and opcode.

Public functions
----------------
``encode(seq, message, *, reply_to=None, max_payload=None, session=0) -> bytes``
    a whole wire frame, delimiters included (a command carries ``session``).
``decode(wire) -> (seq, message)`` and ``decode_envelope(wire) -> (seq, session, message)``
    exactly one wire frame back to its message (for tests, tools and SPEC examples).
``encode_payload(message, *, reply_to=None) -> (opcode, parts)`` and
``decode_payload(opcode, payload, seq=None) -> message``: the layer below.
``deflate_frame(rgb) -> stream`` and ``inflate_frame(stream, size) -> rgb``
    the zlib stream READ_FRAME_Z carries; inflating never makes more than ``size`` bytes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from typing import Any

from . import commands as c
from .commands import Command, Opcode, Reply
from .errors import DecodeError, EncodeError, FramingError, PayloadError, UnknownOpcodeError
from .framing import REPLY_BIT, FrameDecoder, encode_frame
from .profile import Profile

__all__ = [
    "REPLY_BIT",
    "COMMAND_TYPES",
    "REPLY_TYPES",
    "DATA_HEADER",
    "PROFILE_INT_FIELDS",
    "reply_opcode",
    "encode",
    "decode",
    "decode_envelope",
    "encode_payload",
    "decode_payload",
    "encode_profile",
    "max_data",
    "is_reply_to",
    "FRAME_Z_LEVEL",
    "deflate_frame",
    "inflate_frame",
]

#: Command opcode -> command class.
COMMAND_TYPES: dict[int, type[Command]] = {
    Opcode.IDENTIFY: c.Identify,
    Opcode.RESET: c.Reset,
    Opcode.STATUS: c.Status,
    Opcode.LOAD_BANK: c.LoadBank,
    Opcode.READ_BANK: c.ReadBank,
    Opcode.BANK_CHECKSUM: c.BankChecksum,
    Opcode.LOAD_LUT: c.LoadLut,
    Opcode.SET_SELECTOR: c.SetSelector,
    Opcode.SET_ALU: c.SetAlu,
    Opcode.SET_ROUTING: c.SetRouting,
    Opcode.SET_DISPLAY: c.SetDisplay,
    Opcode.COMMIT: c.Commit,
    Opcode.TRIGGER_PASS: c.TriggerPass,
    Opcode.READ_FRAME: c.ReadFrame,
    Opcode.READ_FRAME_Z: c.ReadFrameZ,
}
_OPCODE_OF: dict[type[Command], Opcode] = {t: Opcode(op) for op, t in COMMAND_TYPES.items()}

#: Command opcode -> the class of its successful reply (``ErrorReply`` can answer any).
REPLY_TYPES: dict[int, type[Reply]] = {
    Opcode.IDENTIFY: c.IdentifyReply,
    Opcode.RESET: c.Ack,
    Opcode.STATUS: c.StatusReply,
    Opcode.LOAD_BANK: c.Ack,
    Opcode.READ_BANK: c.BankData,
    Opcode.BANK_CHECKSUM: c.ChecksumReply,
    Opcode.LOAD_LUT: c.Ack,
    Opcode.SET_SELECTOR: c.Ack,
    Opcode.SET_ALU: c.Ack,
    Opcode.SET_ROUTING: c.Ack,
    Opcode.SET_DISPLAY: c.Ack,
    Opcode.COMMIT: c.CommitReply,
    Opcode.TRIGGER_PASS: c.PassReply,
    Opcode.READ_FRAME: c.FrameData,
    Opcode.READ_FRAME_Z: c.FrameZData,
}
#: Reply classes with a single opcode (``Ack`` takes its opcode from the command).
_UNIQUE_REPLY_OPCODE: dict[type[Reply], int] = {
    t: op for op, t in REPLY_TYPES.items() if t is not c.Ack
} | {c.ErrorReply: Opcode.ERROR}

#: Bytes in front of the data of each message that carries bulk data.
DATA_HEADER: dict[type[Command] | type[Reply], int] = {
    c.LoadBank: 5,
    c.LoadLut: 7,
    c.BankData: 5,
    c.FrameData: 8,
    c.FrameZData: 16,
}

#: The integer fields of a ``Profile`` in wire order (each a u32; SPEC.md §3, IDENTIFY).
PROFILE_INT_FIELDS: tuple[str, ...] = (
    "width",
    "height",
    "max_width",
    "max_height",
    "frame_rate_mhz",
    "banks",
    "processors",
    "paths",
    "input_lut_entries",
    "input_lut_bits",
    "pair_lut_entries",
    "alu_bits",
    "output_luts",
    "output_lut_entries",
    "output_bits",
    "max_payload",
)
_PROFILE_INTS = struct.Struct("<B" + "I" * len(PROFILE_INT_FIELDS))


def reply_opcode(command_opcode: int) -> int:
    """The opcode of a successful reply to ``command_opcode``."""
    return command_opcode | REPLY_BIT


def is_reply_to(command: Command, reply: Reply) -> bool:
    """Whether ``reply`` is a kind of reply ``command`` can get (its own, or an error)."""
    if isinstance(reply, c.ErrorReply):
        return True
    op = _OPCODE_OF[type(command)]
    if not isinstance(reply, REPLY_TYPES[op]):
        return False
    return not isinstance(reply, c.Ack) or reply.command in (None, op)


def max_data(message_type: type[Command] | type[Reply], max_payload: int) -> int:
    """Most data bytes one ``LoadBank``/``LoadLut``/``BankData``/``FrameData`` may carry."""
    return max_payload - DATA_HEADER[message_type]


# --------------------------------------------------------------------------- compressed frames

#: zlib level of READ_FRAME_Z streams (SPEC.md 3.16).  On a rendered Jacksboro frame
#: (786,432 bytes) level 1 makes 150 KB in 7 ms, level 6 121 KB in 28 ms, level 9 110 KB in
#: 80 ms: 6 saves 2.5 s of a 115200-baud line over 1 for 21 ms once per picture.
FRAME_Z_LEVEL = 6


def deflate_frame(rgb: bytes | bytearray | memoryview) -> bytes:
    """The zlib stream (RFC 1950) of a frame's RGB bytes, as READ_FRAME_Z carries it."""
    return zlib.compress(rgb, FRAME_Z_LEVEL)


def inflate_frame(stream: bytes | bytearray | memoryview, size: int) -> bytes:
    """The ``size`` RGB bytes a READ_FRAME_Z stream holds; never more are made.

    Raises
    ------
    PayloadError
        The stream is not zlib, would inflate beyond ``size`` bytes (a bomb, or a frame of
        another size), ends early, or has bytes after its end.
    """
    op = Opcode.READ_FRAME_Z | REPLY_BIT
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(stream, size)
    except zlib.error as exc:
        raise PayloadError(f"compressed frame is not a zlib stream: {exc}", None, op) from None
    if inflater.unconsumed_tail or (
        not inflater.eof and len(out) == size and inflater.decompress(b"", 1)
    ):
        raise PayloadError(f"compressed frame inflates beyond {size} bytes: refused", None, op)
    if not inflater.eof or len(out) != size:
        raise PayloadError(
            f"compressed frame holds {len(out)} bytes{'' if inflater.eof else ' so far'} "
            f"and ends {'there' if inflater.eof else 'early'}; the frame has {size}",
            None,
            op,
        )
    if inflater.unused_data:
        raise PayloadError(
            f"{len(inflater.unused_data)} bytes after the end of the compressed frame", None, op
        )
    return out


# --------------------------------------------------------------------------- fixed layouts

_Conv = Callable[[int], Any]


def _ident(v: int) -> int:
    return v


# type -> (struct, [(field, converter)]).  Enum converters reject unknown values.
_LAYOUTS: dict[type[Any], tuple[struct.Struct, tuple[tuple[str, _Conv], ...]]] = {
    c.Identify: (struct.Struct("<"), ()),
    c.Reset: (struct.Struct("<HH"), (("width", _ident), ("height", _ident))),
    c.Status: (struct.Struct("<"), ()),
    c.ReadBank: (struct.Struct("<BII"), (("bank", _ident), ("offset", _ident), ("length", _ident))),
    c.BankChecksum: (struct.Struct("<B"), (("bank", _ident),)),
    c.SetSelector: (
        struct.Struct("<BBBBB"),
        (
            ("processor", _ident),
            ("path", _ident),
            ("source", c.Source),
            ("index", _ident),
            ("index2", _ident),
        ),
    ),
    c.SetAlu: (struct.Struct("<BBB"), (("processor", _ident), ("op", c.AluOp), ("shift", _ident))),
    c.SetRouting: (
        struct.Struct("<BBBB"),
        (("processor", _ident), ("route", c.Route), ("channel", _ident), ("bank", _ident)),
    ),
    c.Commit: (struct.Struct("<"), ()),
    c.TriggerPass: (struct.Struct("<B"), (("processor", _ident),)),
    c.ReadFrame: (struct.Struct("<II"), (("offset", _ident), ("length", _ident))),
    c.ReadFrameZ: (struct.Struct("<II"), (("offset", _ident), ("length", _ident))),
    c.ChecksumReply: (struct.Struct("<I"), (("crc", _ident),)),
    c.CommitReply: (struct.Struct("<I"), (("frame", _ident),)),
    c.PassReply: (struct.Struct("<I"), (("frame", _ident),)),
    c.Ack: (struct.Struct("<"), ()),
}
# Messages whose fixed head is followed by a ``data`` field running to the end.
_DATA_LAYOUTS: dict[type[Any], tuple[struct.Struct, tuple[tuple[str, _Conv], ...]]] = {
    c.LoadBank: (struct.Struct("<BI"), (("bank", _ident), ("offset", _ident))),
    c.LoadLut: (
        struct.Struct("<BBBI"),
        (("kind", c.LutKind), ("processor", _ident), ("index", _ident), ("offset", _ident)),
    ),
    c.BankData: (struct.Struct("<BI"), (("bank", _ident), ("offset", _ident))),
    c.FrameData: (struct.Struct("<II"), (("frame", _ident), ("offset", _ident))),
    c.FrameZData: (
        struct.Struct("<IIII"),
        (("frame", _ident), ("frame_crc", _ident), ("total", _ident), ("offset", _ident)),
    ),
}
_DISPLAY = struct.Struct("<BBBBB")
_STATUS = struct.Struct("<IIBIII")
_SESSION_GENERATION = struct.Struct("<II")
_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_FLAG_PENDING = 0x01
_FLAG_COMMITTING = 0x02


# --------------------------------------------------------------------------- encoding


def _pack(layout: struct.Struct, values: tuple[Any, ...]) -> bytes:
    try:
        return layout.pack(*values)
    except struct.error as exc:
        raise EncodeError(f"field out of range: {exc}") from None


def _str_bytes(text: str, name: str) -> bytes:
    if not isinstance(text, str):
        raise EncodeError(f"{name} must be a str, not {type(text).__name__}")
    raw = text.encode("utf-8")
    if len(raw) > 0xFFFF:
        raise EncodeError(f"{name} is {len(raw)} bytes of UTF-8; at most 65535")
    return _U16.pack(len(raw)) + raw


def _data(message: Any) -> bytes:
    data = message.data
    if isinstance(data, bytes):
        return data
    if isinstance(data, bytearray):
        return bytes(data)
    raise EncodeError(f"data must be bytes, not {type(data).__name__}")


def encode_profile(profile: Profile) -> bytes:
    """The wire form of a profile: ``name`` (u16 length + UTF-8), then a count and u32s."""
    if not isinstance(profile, Profile):
        raise EncodeError(f"profile must be a Profile, not {type(profile).__name__}")
    values = tuple(getattr(profile, f) for f in PROFILE_INT_FIELDS)
    return _str_bytes(profile.name, "profile name") + _pack(
        _PROFILE_INTS, (len(PROFILE_INT_FIELDS), *values)
    )


def encode_payload(
    message: Command | Reply, *, reply_to: int | None = None
) -> tuple[int, tuple[bytes, ...]]:
    """The opcode and payload parts of ``message``.

    ``reply_to`` is the opcode of the command a bare ``Ack()`` answers (an ``Ack`` with its
    ``command`` set does not need it).
    """
    kind = type(message)
    if isinstance(message, Command):
        if kind not in _OPCODE_OF:
            raise EncodeError(f"{kind.__name__} is not a protocol command")
        opcode: int = _OPCODE_OF[kind]
    elif isinstance(message, c.Ack):
        command = message.command if message.command is not None else reply_to
        if command is None or REPLY_TYPES.get(command) is not c.Ack:
            raise EncodeError(f"an Ack needs the opcode of an acknowledged command, not {command}")
        opcode = reply_opcode(command)
    elif kind in _UNIQUE_REPLY_OPCODE:
        opcode = reply_opcode(_UNIQUE_REPLY_OPCODE[kind])
    else:
        raise EncodeError(f"{kind.__name__} is not a protocol message")

    if kind in _LAYOUTS:
        layout, fields = _LAYOUTS[kind]
        return opcode, (_pack(layout, tuple(getattr(message, f) for f, _ in fields)),)
    if kind in _DATA_LAYOUTS:
        layout, fields = _DATA_LAYOUTS[kind]
        head = _pack(layout, tuple(getattr(message, f) for f, _ in fields))
        return opcode, (head, _data(message))
    if isinstance(message, c.SetDisplay):
        return opcode, (_pack(_DISPLAY, (message.mode, message.processor, *message.banks)),)
    if isinstance(message, c.StatusReply):
        flags = (_FLAG_PENDING if message.pending else 0) | (
            _FLAG_COMMITTING if message.committing else 0
        )
        return opcode, (
            _pack(
                _STATUS,
                (
                    message.frame,
                    message.frame_crc,
                    flags,
                    message.errors,
                    message.session,
                    message.generation,
                ),
            ),
        )
    if isinstance(message, c.IdentifyReply):
        return opcode, (
            _pack(_SESSION_GENERATION, (message.session, message.generation)),
            _str_bytes(message.device, "device"),
            _str_bytes(message.version, "version"),
            _str_bytes(message.timing, "timing"),
            encode_profile(message.profile),
        )
    if isinstance(message, c.ErrorReply):
        return opcode, (_pack(_U8, (message.code,)), _str_bytes(message.message, "message"))
    raise EncodeError(f"no layout for {kind.__name__}")  # pragma: no cover - table complete


def encode(
    seq: int,
    message: Command | Reply,
    *,
    reply_to: int | None = None,
    max_payload: int | None = None,
    session: int = 0,
) -> bytes:
    """One whole wire frame (both delimiters included) carrying ``message``.

    A command carries ``session`` in its header (SPEC.md 2.1); a reply carries none.

    Raises
    ------
    EncodeError
        ``seq`` is not a u16, a field does not fit its wire type, the payload is longer
        than ``max_payload`` (when given), or a reply is given a session.
    """
    if not (isinstance(seq, int) and 0 <= seq <= 0xFFFF):
        raise EncodeError(f"seq={seq!r} not in 0..65535")
    opcode, parts = encode_payload(message, reply_to=reply_to)
    if max_payload is not None:
        size = sum(len(p) for p in parts)
        if size > max_payload:
            raise EncodeError(f"payload of {size} bytes exceeds the limit {max_payload}")
    return encode_frame(seq, opcode, parts, session=session)


# --------------------------------------------------------------------------- decoding


class _Reader:
    """Reads the variable-length parts of a payload, failing with ``PayloadError``."""

    def __init__(self, payload: bytes, seq: int | None, opcode: int) -> None:
        self.payload, self.pos, self.seq, self.opcode = payload, 0, seq, opcode

    def fail(self, what: str) -> PayloadError:
        return PayloadError(f"opcode 0x{self.opcode:02X}: {what}", self.seq, self.opcode)

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.payload):
            raise self.fail(f"payload of {len(self.payload)} bytes is too short")
        out = self.payload[self.pos : self.pos + n]
        self.pos += n
        return out

    def string(self, name: str) -> str:
        (n,) = _U16.unpack(self.take(2))
        try:
            return self.take(n).decode("utf-8")
        except UnicodeDecodeError:
            raise self.fail(f"{name} is not valid UTF-8") from None

    def end(self) -> None:
        if self.pos != len(self.payload):
            raise self.fail(f"{len(self.payload) - self.pos} unexpected trailing bytes")


def _read_profile(reader: _Reader) -> Profile:
    name = reader.string("profile name")
    values = _PROFILE_INTS.unpack(reader.take(_PROFILE_INTS.size))
    if values[0] != len(PROFILE_INT_FIELDS):
        raise reader.fail(f"profile has {values[0]} fields, expected {len(PROFILE_INT_FIELDS)}")
    return Profile(name, **dict(zip(PROFILE_INT_FIELDS, values[1:], strict=True)))


def _fields(values: tuple[Any, ...], fields: tuple[tuple[str, _Conv], ...]) -> dict[str, Any]:
    return {name: conv(v) for (name, conv), v in zip(fields, values, strict=True)}


def _build(kind: type[Any], payload: bytes, reader: _Reader) -> Any:
    if kind in _LAYOUTS:
        layout, fields = _LAYOUTS[kind]
        if len(payload) != layout.size:
            raise reader.fail(f"payload is {len(payload)} bytes, expected {layout.size}")
        return kind(**_fields(layout.unpack(payload), fields))
    if kind in _DATA_LAYOUTS:
        layout, fields = _DATA_LAYOUTS[kind]
        if len(payload) < layout.size:
            raise reader.fail(f"payload is {len(payload)} bytes, at least {layout.size} needed")
        values = _fields(layout.unpack_from(payload), fields)
        return kind(**values, data=payload[layout.size :])
    if kind is c.SetDisplay:
        if len(payload) != _DISPLAY.size:
            raise reader.fail(f"payload is {len(payload)} bytes, expected {_DISPLAY.size}")
        mode, processor, r, g, b = _DISPLAY.unpack(payload)
        return c.SetDisplay(c.DisplayMode(mode), processor, (r, g, b))
    if kind is c.StatusReply:
        if len(payload) != _STATUS.size:
            raise reader.fail(f"payload is {len(payload)} bytes, expected {_STATUS.size}")
        frame, crc, flags, errors, session, generation = _STATUS.unpack(payload)
        if flags & ~(_FLAG_PENDING | _FLAG_COMMITTING):
            raise reader.fail(f"unknown status flags 0x{flags:02X}")
        return c.StatusReply(
            frame,
            crc,
            bool(flags & _FLAG_PENDING),
            bool(flags & _FLAG_COMMITTING),
            errors,
            session,
            generation,
        )
    if kind is c.IdentifyReply:
        session, generation = _SESSION_GENERATION.unpack(reader.take(_SESSION_GENERATION.size))
        device = reader.string("device")
        version = reader.string("version")
        timing = reader.string("timing")
        profile = _read_profile(reader)
        reader.end()
        return c.IdentifyReply(device, version, timing, profile, session, generation)
    if kind is c.ErrorReply:
        code = c.ErrorCode(reader.take(1)[0])
        message = reader.string("message")
        reader.end()
        return c.ErrorReply(code, message)
    raise reader.fail("no layout")  # pragma: no cover - table complete


def decode_payload(opcode: int, payload: bytes, seq: int | None = None) -> Command | Reply:
    """The message with ``opcode`` and ``payload`` (a command or a reply).

    Raises
    ------
    UnknownOpcodeError
        No command or reply has this opcode.
    PayloadError
        The payload does not match the opcode's layout or a field is out of range.
    """
    if opcode & REPLY_BIT:
        command = opcode & ~REPLY_BIT
        kind: type[Any] | None = (
            c.ErrorReply if command == Opcode.ERROR else REPLY_TYPES.get(command)
        )
    else:
        kind = COMMAND_TYPES.get(opcode)
    if kind is None:
        raise UnknownOpcodeError(f"unknown opcode 0x{opcode:02X}", seq, opcode)
    reader = _Reader(payload, seq, opcode)
    try:
        message = _build(kind, payload, reader)
    except DecodeError:
        raise
    except (ValueError, TypeError, struct.error) as exc:  # enum values, dataclass checks
        raise reader.fail(str(exc)) from None
    if kind is c.Ack:
        message = c.Ack(command=Opcode(opcode & ~REPLY_BIT))
    return message  # type: ignore[no-any-return]


def decode(wire: bytes, *, max_payload: int | None = None) -> tuple[int, Command | Reply]:
    """``(seq, message)`` of exactly one wire frame (leading delimiter optional).

    Raises
    ------
    DecodeError
        The bytes are not exactly one valid frame.
    """
    seq, _, message = decode_envelope(wire, max_payload=max_payload)
    return seq, message


def decode_envelope(
    wire: bytes, *, max_payload: int | None = None
) -> tuple[int, int | None, Command | Reply]:
    """``(seq, session, message)`` of exactly one wire frame; ``session`` is ``None`` for
    a reply.

    Raises
    ------
    DecodeError
        The bytes are not exactly one valid frame.
    """
    decoder = FrameDecoder(max_payload if max_payload is not None else 1 << 32)
    decoder.feed(wire)
    if not wire.endswith(b"\x00"):
        raise FramingError("a wire frame must end with the 0x00 delimiter")
    frame = decoder.next_frame()
    if frame is None:
        raise FramingError("no frame in the bytes given")
    if decoder.next_frame() is not None:
        raise FramingError("more than one frame in the bytes given")
    return frame.seq, frame.session, decode_payload(frame.opcode, frame.payload, frame.seq)
