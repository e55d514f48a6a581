"""The serial mouse protocols a trackball speaks, sans-I/O: events to bytes and back.

The byte layouts are in TRACKBALL.md (with worked examples the tests check).  They are the
ones Linux's ``sermouse`` driver and gpm decode:

- ``MICROSOFT``: 3 bytes at 1200 baud 7N1; the first carries the sync bit 0x40; +y is down.
- ``LOGITECH``: the Microsoft packet and a 4th byte holding the middle button (0x20).
- ``MOUSESYSTEMS``: 5 bytes at 1200 baud 8N1; header ``0b10000LMR`` with the buttons
  inverted (0 = pressed), then two (dx, dy) pairs whose sums are the move; +y is up.

::

    decoder = MouseDecoder()              # protocol detected from the stream
    decoder.receive_data(data_from_the_port)
    while (event := decoder.next_event()) is not NEED_DATA:
        handle(event)                     # a MouseEvent, dy positive up
    decoder.idle()                        # after a quiet line (see ``MouseDecoder.idle``)

Nothing here raises on received bytes: bytes that fit no packet are counted in
``MouseDecoder.garbage`` and dropped, and the decoder finds the next packet by its sync bit
(Microsoft family) or header pattern (Mouse Systems).
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass
from typing import Final

from .connection import NEED_DATA, NeedData
from .errors import EncodeError

__all__ = [
    "MouseProtocol",
    "MouseEvent",
    "MouseDecoder",
    "NEED_DATA",
    "NeedData",
    "encode",
    "packets",
    "identification",
    "max_delta",
    "byte_format",
    "BAUD_RATE",
    "PACKET_SIZE",
]

BAUD_RATE: Final = 1200  #: every protocol here runs at 1200 baud


class MouseProtocol(enum.Enum):
    """A serial mouse protocol; the value is its short command-line name."""

    MICROSOFT = "ms"
    LOGITECH = "logitech"
    MOUSESYSTEMS = "mousesystems"


#: Bytes per packet (Logitech: the Microsoft 3 plus its 4th byte).
PACKET_SIZE: Final = {
    MouseProtocol.MICROSOFT: 3,
    MouseProtocol.LOGITECH: 4,
    MouseProtocol.MOUSESYSTEMS: 5,
}
_MAX_DELTA: Final = {
    MouseProtocol.MICROSOFT: 127,  # 8-bit two's complement, kept symmetric (dy is negated)
    MouseProtocol.LOGITECH: 127,
    MouseProtocol.MOUSESYSTEMS: 240,  # two bytes of at most 120: never a header (0x80-0x87)
}
_MSC_BYTE_MAX: Final = 120
_SYNC: Final = 0x40
_LOGI_MIDDLE: Final = 0x20


def max_delta(protocol: MouseProtocol) -> int:
    """The largest |dx| and |dy| one packet of ``protocol`` carries."""
    return _MAX_DELTA[protocol]


def byte_format(protocol: MouseProtocol) -> tuple[int, str, int]:
    """``(data bits, parity, stop bits)`` of the line: 7N1 for the Microsoft family, 8N1
    for Mouse Systems."""
    return (8, "N", 1) if protocol is MouseProtocol.MOUSESYSTEMS else (7, "N", 1)


def identification(protocol: MouseProtocol) -> bytes:
    """What the mouse sends when the host raises RTS: ``M`` (Microsoft), ``M3`` (Logitech
    3-button); Mouse Systems mice send nothing."""
    return {
        MouseProtocol.MICROSOFT: b"M",
        MouseProtocol.LOGITECH: b"M3",
        MouseProtocol.MOUSESYSTEMS: b"",
    }[protocol]


@dataclass(frozen=True, slots=True)
class MouseEvent:
    """One packet's worth of motion and the buttons held; ``dy`` is positive *up* whatever
    the protocol's own convention."""

    dx: int = 0
    dy: int = 0
    left: bool = False
    middle: bool = False
    right: bool = False

    def __post_init__(self) -> None:
        for name in ("dx", "dy"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"MouseEvent.{name} must be an int, not {value!r}")
        for name in ("left", "middle", "right"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"MouseEvent.{name} must be a bool")

    @property
    def buttons(self) -> tuple[bool, bool, bool]:
        return self.left, self.middle, self.right


# ---------------------------------------------------------------------- encoding


def _split(value: int, parts: int) -> list[int]:
    """``value`` as ``parts`` integers as equal as can be (larger magnitudes first)."""
    size, rest = divmod(abs(value), parts)
    sign = -1 if value < 0 else 1
    return [sign * (size + (1 if i < rest else 0)) for i in range(parts)]


def packets(protocol: MouseProtocol, event: MouseEvent) -> list[bytes]:
    """The packets that carry ``event``: one, or for a move larger than ``max_delta``
    several, ``n = ceil(max(|dx|, |dy|) / max_delta)``, whose deltas are the move shared as
    evenly as integers allow and which all carry the event's buttons.

    Raises
    ------
    EncodeError
        ``event.middle`` on ``MICROSOFT``, whose packets have no middle button.
    """
    if protocol is MouseProtocol.MICROSOFT and event.middle:
        raise EncodeError("the Microsoft protocol has no middle button (use LOGITECH)")
    limit = _MAX_DELTA[protocol]
    count = max(1, -(-max(abs(event.dx), abs(event.dy)) // limit))
    xs, ys = _split(event.dx, count), _split(event.dy, count)
    return [_packet(protocol, x, y, event) for x, y in zip(xs, ys, strict=True)]


def encode(protocol: MouseProtocol, event: MouseEvent) -> bytes:
    """The wire bytes of ``event`` (several packets for a large move: see ``packets``)."""
    return b"".join(packets(protocol, event))


def _packet(protocol: MouseProtocol, dx: int, dy: int, event: MouseEvent) -> bytes:
    if protocol is MouseProtocol.MOUSESYSTEMS:
        header = 0x80 | (0 if event.left else 4) | (0 if event.middle else 2)
        header |= 0 if event.right else 1
        x1, y1 = int(dx / 2), int(dy / 2)  # each half within 120: never a header byte
        return bytes([header, x1 & 0xFF, y1 & 0xFF, (dx - x1) & 0xFF, (dy - y1) & 0xFF])
    x, y = dx & 0xFF, -dy & 0xFF  # the wire's +y is down
    first = _SYNC | (0x20 if event.left else 0) | (0x10 if event.right else 0)
    first |= ((y >> 6) << 2) | (x >> 6)
    data = bytes([first, x & 0x3F, y & 0x3F])
    if protocol is MouseProtocol.LOGITECH:
        data += bytes([_LOGI_MIDDLE if event.middle else 0])
    return data


# ---------------------------------------------------------------------- decoding


def _signed(byte: int) -> int:
    return byte - 256 if byte & 0x80 else byte


def _is_msc_header(byte: int) -> bool:
    return byte & 0xF8 == 0x80


class _MsParser:
    """The Microsoft / Logitech state machine (bytes masked to 7 bits)."""

    def __init__(self, protocol: MouseProtocol) -> None:
        self.protocol = protocol
        self.buf: list[int] = []
        self.pending: MouseEvent | None = None  # Logitech: waiting for a possible 4th byte
        self.after_packet = False  # the last byte completed a packet (a 4th byte may follow)
        self.middle = False
        self.last = MouseEvent()  # the last event handed out (its buttons)
        self.packets = 0
        self.garbage = 0
        self.ident: bytes | None = None

    def feed(self, raw: int, out: list[MouseEvent]) -> None:
        byte = raw & 0x7F
        if byte & _SYNC:
            self._abort()
            self._flush(out)
            self.after_packet = False
            self.buf = [byte]
            return
        if self.after_packet:
            self.after_packet = False
            if byte & ~_LOGI_MIDDLE:  # not a 4th byte: garbage
                self.garbage += 1
                self._flush(out)
                return
            self._fourth(bool(byte & _LOGI_MIDDLE), out)
            return
        if not self.buf:
            self.garbage += 1
            return
        self.buf.append(byte)
        if len(self.buf) == 3:
            self._complete(out)

    def _abort(self) -> None:
        """A sync byte cut a packet short: an identification, or damage."""
        if not self.buf:
            return
        text = bytes(self.buf)
        if text in (b"M", b"M3"):
            self.ident = text
            if text == b"M3":
                self.protocol = MouseProtocol.LOGITECH
        else:
            self.garbage += len(self.buf)
        self.buf = []

    def _complete(self, out: list[MouseEvent]) -> None:
        first, xb, yb = self.buf
        self.buf = []
        dx = _signed(((first & 0x03) << 6) | xb)
        dy = -_signed(((first & 0x0C) << 4) | yb)
        event = MouseEvent(dx, dy, bool(first & 0x20), self.middle, bool(first & 0x10))
        self.packets += 1
        self.after_packet = True
        if self.protocol is MouseProtocol.LOGITECH:
            self.pending = event
        else:
            self._emit(event, out)

    def _fourth(self, middle: bool, out: list[MouseEvent]) -> None:
        if self.pending is not None:
            event, self.pending = self.pending, None
            self.middle = middle
            self._emit(MouseEvent(event.dx, event.dy, event.left, middle, event.right), out)
            return
        # A 4th byte after a Microsoft packet: the mouse is a Logitech one (as sermouse).
        self.protocol = MouseProtocol.LOGITECH
        if middle != self.middle:
            self.middle = middle
            self._emit(MouseEvent(0, 0, self.last.left, middle, self.last.right), out)

    def _flush(self, out: list[MouseEvent]) -> None:
        if self.pending is not None:
            self._emit(self.pending, out)
            self.pending = None

    def _emit(self, event: MouseEvent, out: list[MouseEvent]) -> None:
        self.last = event
        out.append(event)

    def idle(self, out: list[MouseEvent]) -> None:
        self._flush(out)
        self.after_packet = False


class _MscParser:
    """The Mouse Systems state machine: a header byte always starts a packet."""

    protocol = MouseProtocol.MOUSESYSTEMS

    def __init__(self) -> None:
        self.buf: list[int] = []
        self.packets = 0
        self.garbage = 0
        self.ident: bytes | None = None

    def feed(self, byte: int, out: list[MouseEvent]) -> None:
        if _is_msc_header(byte):
            self.garbage += len(self.buf)  # a packet cut short by a lost byte
            self.buf = [byte]
            return
        if not self.buf:
            self.garbage += 1
            return
        self.buf.append(byte)
        if len(self.buf) == 5:
            head, x1, y1, x2, y2 = self.buf
            self.buf = []
            self.packets += 1
            out.append(
                MouseEvent(
                    _signed(x1) + _signed(x2),
                    _signed(y1) + _signed(y2),
                    not head & 4,
                    not head & 2,
                    not head & 1,
                )
            )

    def idle(self, out: list[MouseEvent]) -> None:
        pass


_Parser = _MsParser | _MscParser

#: Clean packets in a row that decide detection; bytes kept for replay while detecting.
DETECT_PACKETS: Final = 4
_DETECT_LIMIT: Final = 4096
#: An identification decides only within this many bytes of the start (it and the sync
#: byte after it, after a little noise) and with no Mouse Systems header among them;
#: otherwise ``M`` may be chance in another protocol.
_IDENT_WITHIN: Final = 6


class _Candidate:
    """A parser run during detection, with a count of clean packets in a row."""

    def __init__(self, parser: _Parser) -> None:
        self.parser = parser
        self.streak = 0

    def feed(self, byte: int) -> None:
        garbage, packets = self.parser.garbage, self.parser.packets
        self.parser.feed(byte, [])
        if self.parser.garbage != garbage:
            self.streak = 0
        elif self.parser.packets != packets:
            self.streak += 1


class MouseDecoder:
    """Bytes from a serial mouse in, ``MouseEvent``s out, without I/O.

    Parameters
    ----------
    protocol
        The protocol, or ``None`` to detect it from the stream: an identification (``M``,
        ``M3``) decides at once; otherwise the first of the Microsoft family and Mouse
        Systems to decode ``DETECT_PACKETS`` clean packets in a row (Mouse Systems first
        on a tie), and the bytes seen so far are decoded again with the winner, so no
        packet is lost.  A ``MICROSOFT`` decoder turns ``LOGITECH`` at the first 4th byte,
        as Linux's sermouse does.

    Attributes
    ----------
    protocol
        The protocol in use, ``None`` until detected.
    identification
        The last identification seen (``b"M"``, ``b"M3"``) or ``None``.
    """

    def __init__(self, protocol: MouseProtocol | None = None) -> None:
        self._parser: _Parser | None = None
        self._candidates: list[_Candidate] = []
        self._held = bytearray()  # bytes seen while detecting
        self._events: deque[MouseEvent] = deque()
        self._garbage = 0
        if protocol is None:
            self._candidates = [
                _Candidate(_MscParser()),
                _Candidate(_MsParser(MouseProtocol.MICROSOFT)),
            ]
        else:
            self._parser = _new_parser(protocol)

    @property
    def protocol(self) -> MouseProtocol | None:
        return None if self._parser is None else self._parser.protocol

    @property
    def identification(self) -> bytes | None:
        if self._parser is not None:
            return self._parser.ident
        return self._candidates[1].parser.ident

    @property
    def packets(self) -> int:
        """Packets decoded so far."""
        return 0 if self._parser is None else self._parser.packets

    @property
    def garbage(self) -> int:
        """Bytes dropped because they fit no packet (damage, or a wrong protocol)."""
        return self._garbage + (0 if self._parser is None else self._parser.garbage)

    def receive_data(self, data: bytes | bytearray | memoryview) -> None:
        """Take bytes from the line (any amount, packets may be split anywhere)."""
        out: list[MouseEvent] = []
        for byte in bytes(data):
            if self._parser is not None:
                self._parser.feed(byte, out)
            else:
                self._detect(byte, out)
        self._events.extend(out)

    def idle(self) -> None:
        """Say the line has been quiet for a few byte times: a Logitech packet that had no
        4th byte is complete (real Logitech mice send it only while the middle button is
        down, or at its release), and is handed out."""
        if self._parser is not None:
            out: list[MouseEvent] = []
            self._parser.idle(out)
            self._events.extend(out)

    def next_event(self) -> MouseEvent | NeedData:
        """The next decoded event, or ``NEED_DATA``."""
        return self._events.popleft() if self._events else NEED_DATA

    def _detect(self, byte: int, out: list[MouseEvent]) -> None:
        self._held.append(byte)
        for candidate in self._candidates:
            candidate.feed(byte)
        msc, ms = self._candidates
        winner: MouseProtocol | None = None
        if msc.streak >= DETECT_PACKETS:
            winner = MouseProtocol.MOUSESYSTEMS
        elif (
            ms.parser.ident is not None
            and len(self._held) <= _IDENT_WITHIN
            and not any(_is_msc_header(b) for b in self._held)
        ):
            winner = ms.parser.protocol  # a mouse identifies first, when the host opens
        elif ms.streak >= DETECT_PACKETS:
            winner = ms.parser.protocol
        if winner is None:
            if len(self._held) > _DETECT_LIMIT:
                self._garbage += len(self._held) // 2
                del self._held[: len(self._held) // 2]
            return
        held, self._held, self._candidates = bytes(self._held), bytearray(), []
        self._parser = _new_parser(winner)
        for value in held:
            self._parser.feed(value, out)


def _new_parser(protocol: MouseProtocol) -> _Parser:
    if not isinstance(protocol, MouseProtocol):
        raise TypeError(f"protocol must be a MouseProtocol or None, not {protocol!r}")
    return _MscParser() if protocol is MouseProtocol.MOUSESYSTEMS else _MsParser(protocol)
