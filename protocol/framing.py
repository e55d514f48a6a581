"""Frames on the wire: a checked header+payload, COBS-encoded between 0x00 delimiters.

Layout (SPEC.md section 2)::

    0x00 | COBS( seq:u16 | opcode:u8 | session:u32 | payload | crc32:u32 ) | 0x00   command
    0x00 | COBS( seq:u16 | opcode:u8 | payload | crc32:u32 ) | 0x00                 reply

A command (opcode bit 7 clear) carries the host's session token in its header, so every
command says which session it belongs to without any payload layout changing.

COBS removes every 0x00 from the frame, so a 0x00 always means "frame boundary": after
garbage, a dropped or a flipped byte, at most the damaged frame is lost and the decoder is
back in step at the next delimiter.  The decoder never buffers more than one frame's worth
of bytes: a longer run without a delimiter is dropped as it arrives.

Speed: delimiters are found with ``bytes.find``, COBS and CRC run in C, and a frame is
copied a fixed small number of times whatever its size.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

from cobs import cobs

from .crc import crc32, crc32_parts
from .errors import CrcError, EncodeError, FramingError, PayloadError

__all__ = [
    "DELIMITER",
    "HEADER_SIZE",
    "SESSION_SIZE",
    "CRC_SIZE",
    "OVERHEAD",
    "COMMAND_OVERHEAD",
    "REPLY_BIT",
    "DEFAULT_MAX_PAYLOAD",
    "Frame",
    "is_command_opcode",
    "encode_frame",
    "max_encoded_size",
    "FrameDecoder",
]

DELIMITER = b"\x00"
HEADER_SIZE = 3  #: seq u16 + opcode u8
SESSION_SIZE = 4  #: the session token u32 a command carries after its opcode
CRC_SIZE = 4
OVERHEAD = HEADER_SIZE + CRC_SIZE  #: bytes of a decoded reply frame that are not payload
COMMAND_OVERHEAD = OVERHEAD + SESSION_SIZE  #: the same for a command frame
REPLY_BIT = 0x80  #: set in every reply opcode, clear in every command opcode
DEFAULT_MAX_PAYLOAD = 65536

_HEADER = struct.Struct("<HB")
_COMMAND_HEADER = struct.Struct("<HBI")
_SESSION = struct.Struct("<I")
_CRC = struct.Struct("<I")


def is_command_opcode(opcode: int) -> bool:
    """Whether a frame with ``opcode`` goes host to device (and so carries a session)."""
    return not opcode & REPLY_BIT


@dataclass(frozen=True, slots=True)
class Frame:
    """A frame whose CRC has been checked; the payload is not interpreted yet."""

    seq: int
    opcode: int
    payload: bytes
    crc: int = 0  #: the frame's CRC-32, which identifies a retransmission of the same frame
    session: int | None = None  #: a command's session token; ``None`` for a reply


def encode_frame(seq: int, opcode: int, parts: Iterable[bytes] = (), *, session: int = 0) -> bytes:
    """The wire bytes of one frame whose payload is the concatenation of ``parts``.

    A command frame (``opcode`` bit 7 clear) carries ``session`` in its header; a reply
    frame has no session field and ``session`` must stay 0.  Taking the payload in parts
    lets a bank chunk go from its buffer into the frame with one copy instead of first
    being glued to its small header.

    Raises
    ------
    EncodeError
        ``session`` is not a u32, or is given for a reply.
    """
    if is_command_opcode(opcode):
        if not 0 <= session <= 0xFFFFFFFF:
            raise EncodeError(f"session={session} not in 0..2**32-1")
        header = _COMMAND_HEADER.pack(seq, opcode, session)
    elif session:
        raise EncodeError(f"a reply (opcode 0x{opcode:02X}) carries no session")
    else:
        header = _HEADER.pack(seq, opcode)
    raw_parts = [header, *parts]
    raw_parts.append(_CRC.pack(crc32_parts(raw_parts)))
    return b"".join((DELIMITER, cobs.encode(b"".join(raw_parts)), DELIMITER))


def max_encoded_size(max_payload: int) -> int:
    """Largest COBS-encoded frame (between delimiters) for payloads up to ``max_payload``
    (a command's, whose header is the longer)."""
    raw = COMMAND_OVERHEAD + max_payload
    return raw + raw // 254 + 1  # COBS adds at most one byte per 254, plus one


class FrameDecoder:
    """Splits a byte stream into CRC-checked frames (sans-I/O: ``feed``, then ``next_frame``).

    Parameters
    ----------
    max_payload
        Largest payload accepted.  A run of bytes between delimiters that could only decode
        to a longer frame is discarded as it arrives, before it is stored.
    """

    def __init__(self, max_payload: int = DEFAULT_MAX_PAYLOAD) -> None:
        self._pending: deque[bytes | bytearray | FramingError] = deque()
        self._queued = 0  # bytes (an error marker counts 1) in _pending
        self._partial = bytearray()
        self._discarding = False
        self.max_payload = max_payload

    @property
    def max_payload(self) -> int:
        return self._max_payload

    @max_payload.setter
    def max_payload(self, value: int) -> None:
        if value < 0:
            raise ValueError("max_payload must be >= 0")
        self._max_payload = value
        self._max_encoded = max_encoded_size(value)

    @property
    def buffered(self) -> int:
        """Bytes held for a frame not yet complete (never more than one frame's worth)."""
        return len(self._partial)

    @property
    def queued(self) -> int:
        """Bytes of complete frames split off but not yet taken by ``next_frame`` (a frame
        discarded as too long counts 1): 0 means everything complete has been handed out."""
        return self._queued

    def feed(self, data: bytes | bytearray | memoryview) -> None:
        """Add received bytes; complete frames are queued for ``next_frame``."""
        if isinstance(data, memoryview):
            data = data.tobytes()
        end = len(data)
        start = 0
        limit = self._max_encoded
        while start < end:
            i = data.find(0, start)
            stop = end if i < 0 else i
            if self._discarding:
                pass  # still inside an over-long run: drop it
            elif len(self._partial) + (stop - start) > limit:
                self._partial = bytearray()
                self._discarding = True
                self._pending.append(
                    FramingError(f"more than {limit} bytes without a delimiter; discarded")
                )
                self._queued += 1
            elif i < 0:
                self._partial += memoryview(data)[start:]
            elif self._partial:
                self._partial += memoryview(data)[start:i]
                self._pending.append(self._partial)
                self._queued += len(self._partial)
                self._partial = bytearray()
            elif i > start:
                self._pending.append(data[start:i])
                self._queued += i - start
            if i < 0:
                return
            self._discarding = False  # a delimiter ends any run
            start = i + 1

    def next_frame(self) -> Frame | None:
        """The next complete frame, or ``None`` when more bytes are needed.

        Raises
        ------
        FramingError, CrcError, PayloadError
            The next frame is damaged or too long; it is consumed, so calling again goes on
            with the frame after it.
        """
        if not self._pending:
            return None
        item = self._pending.popleft()
        if isinstance(item, FramingError):
            self._queued -= 1
            raise item
        self._queued -= len(item)
        try:
            raw = cobs.decode(item)
        except cobs.DecodeError as exc:
            raise FramingError(f"COBS: {exc}") from None
        size = len(raw)
        if size < OVERHEAD:
            raise FramingError(f"frame of {size} bytes is shorter than a header and CRC")
        body = memoryview(raw)[: size - CRC_SIZE]
        (expected,) = _CRC.unpack_from(raw, size - CRC_SIZE)
        if crc32(body) != expected:
            raise CrcError(f"CRC mismatch in a frame of {size} bytes")
        seq, opcode = _HEADER.unpack_from(raw)
        session: int | None = None
        start = HEADER_SIZE
        if is_command_opcode(opcode):
            if size < COMMAND_OVERHEAD:
                raise FramingError(
                    f"command frame of {size} bytes is shorter than a header, session and CRC"
                )
            (session,) = _SESSION.unpack_from(raw, HEADER_SIZE)
            start += SESSION_SIZE
        payload_size = size - CRC_SIZE - start
        if payload_size > self._max_payload:
            raise PayloadError(
                f"payload of {payload_size} bytes exceeds the limit {self._max_payload}",
                seq,
                opcode,
            )
        return Frame(seq, opcode, raw[start : size - CRC_SIZE], expected, session)
