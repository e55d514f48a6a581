"""A sans-I/O protocol endpoint in the style of h11: bytes in, events out, messages to bytes.

::

    conn = Connection("device")
    conn.receive_data(data_from_the_line)
    while (event := conn.next_event()) is not NEED_DATA:
        if isinstance(event, Received):      # a new command: run it, then
            line.write(conn.send(event.seq, reply))
        elif isinstance(event, Duplicate):   # a retransmitted command already answered
            line.write(event.reply)          # the recorded reply; do not run it again
        elif isinstance(event, Rejected):    # damaged or illegal frame
            if (code := event.error_code) is not None:   # seq trusted (CRC good)
                line.write(conn.send(event.seq, ErrorReply(code, str(event.error))))

A ``"device"`` connection accepts commands and sends replies; a ``"host"`` connection the
reverse.  Nothing here raises on received bytes: every damaged, unknown or out-of-direction
frame becomes a ``Rejected`` event holding a ``DecodeError``.  The device side keeps the
record of its last ``history`` replies (SPEC.md section 2, "Retransmission"), so a host
that retries with the same sequence number gets the same reply and the command runs once.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Final, Literal

from . import commands as c
from .codec import REPLY_BIT, decode_payload, encode
from .commands import Command, ErrorCode, Reply
from .errors import DecodeError, EncodeError, PayloadError, UnknownOpcodeError
from .framing import DEFAULT_MAX_PAYLOAD, FrameDecoder

__all__ = [
    "Connection", "Role", "Event", "Received", "Rejected", "Duplicate", "NEED_DATA",
    "NeedData", "DEFAULT_HISTORY",
]

Role = Literal["host", "device"]
DEFAULT_HISTORY: Final = 64  #: replies a device remembers (SPEC.md section 2)


class NeedData:
    """Sentinel type: no complete frame is buffered; feed more bytes."""

    _instance: NeedData | None = None

    def __new__(cls) -> NeedData:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "NEED_DATA"


NEED_DATA: Final = NeedData()


@dataclass(frozen=True, slots=True)
class Received:
    """A valid message: a command (device role) or a reply (host role)."""

    seq: int
    message: Command | Reply


@dataclass(frozen=True, slots=True)
class Duplicate:
    """Device role: a retransmission of a command already answered; resend ``reply``."""

    seq: int
    message: Command
    reply: bytes  #: the wire bytes sent the first time


@dataclass(frozen=True, slots=True)
class Rejected:
    """A frame that cannot be delivered; ``error`` says why."""

    error: DecodeError

    @property
    def seq(self) -> int | None:
        """The frame's sequence number if its CRC was good, else ``None``."""
        return self.error.seq

    @property
    def error_code(self) -> ErrorCode | None:
        """The code a device answers with, or ``None`` when it must stay silent (the frame's
        bytes cannot be trusted, so neither can its sequence number)."""
        if self.error.seq is None:
            return None
        if isinstance(self.error, UnknownOpcodeError):
            return ErrorCode.UNKNOWN_OPCODE
        return ErrorCode.BAD_PAYLOAD


Event = Received | Duplicate | Rejected


class Connection:
    """One end of the link, without I/O.

    Parameters
    ----------
    role
        ``"device"`` (decodes commands, sends replies) or ``"host"`` (the reverse).
    max_payload
        Largest payload accepted or sent; the profile's ``max_payload``.  Settable, e.g.
        once the host has read the profile.
    history
        Device role: how many replies are kept to answer retransmissions.
    """

    def __init__(
        self, role: Role, *, max_payload: int = DEFAULT_MAX_PAYLOAD,
        history: int = DEFAULT_HISTORY,
    ) -> None:
        if role not in ("host", "device"):
            raise ValueError(f"role must be 'host' or 'device', not {role!r}")
        self.role: Role = role
        self._decoder = FrameDecoder(max_payload)
        self._history_size = history
        # device role: seq -> (frame crc, command opcode) of commands delivered, not answered
        self._open: dict[int, tuple[int, int]] = {}
        # device role: seq -> (frame crc, reply wire bytes), oldest first
        self._history: OrderedDict[int, tuple[int, bytes]] = OrderedDict()
        self.bytes_received = 0
        self.bytes_sent = 0
        self.frames_received = 0
        self.frames_sent = 0
        self.frames_rejected = 0
        self.duplicates = 0

    @property
    def max_payload(self) -> int:
        return self._decoder.max_payload

    @max_payload.setter
    def max_payload(self, value: int) -> None:
        self._decoder.max_payload = value

    def receive_data(self, data: bytes | bytearray | memoryview) -> None:
        """Buffer received bytes (at most one incomplete frame is kept)."""
        self.bytes_received += len(data)
        self._decoder.feed(data)

    def next_event(self) -> Event | NeedData:
        """The next event, or ``NEED_DATA``.  Never raises on received bytes."""
        try:
            frame = self._decoder.next_frame()
            if frame is None:
                return NEED_DATA
            is_reply = bool(frame.opcode & REPLY_BIT)
            if is_reply != (self.role == "host"):
                what = "a reply" if is_reply else "a command"
                raise UnknownOpcodeError(
                    f"opcode 0x{frame.opcode:02X} is {what}, not accepted by a {self.role}",
                    frame.seq, frame.opcode,
                )
            message = decode_payload(frame.opcode, frame.payload, frame.seq)
        except DecodeError as exc:
            self.frames_rejected += 1
            return Rejected(exc)
        except Exception as exc:  # defensive: a bug must not let line noise crash a server
            self.frames_rejected += 1
            return Rejected(PayloadError(f"undecodable frame: {exc!r}"))
        self.frames_received += 1
        if self.role == "device":
            assert isinstance(message, Command)
            return self._device_event(frame.seq, frame.crc, frame.opcode, message)
        return Received(frame.seq, message)

    def _device_event(self, seq: int, crc: int, opcode: int, message: Command) -> Event:
        if isinstance(message, c.Identify):
            self._history.clear()  # a new session: older sequence numbers mean nothing now
        else:
            recorded = self._history.get(seq)
            if recorded is not None and recorded[0] == crc:
                self.duplicates += 1
                return Duplicate(seq, message, recorded[1])
        self._open[seq] = (crc, opcode)
        return Received(seq, message)

    def send(self, seq: int, message: Command | Reply) -> bytes:
        """The wire bytes of ``message`` with sequence number ``seq``.

        A device's reply to a command it received is recorded for retransmissions; a bare
        ``Ack()`` gets the opcode of the command ``seq`` refers to.

        Raises
        ------
        EncodeError
            The message is illegal, too long, or goes the wrong way for this role.
        """
        if self.role == "host":
            if not isinstance(message, Command):
                raise EncodeError(f"a host sends commands, not {type(message).__name__}")
            wire = encode(seq, message, max_payload=self.max_payload)
        else:
            if not isinstance(message, Reply):
                raise EncodeError(f"a device sends replies, not {type(message).__name__}")
            opened = self._open.get(seq)
            reply_to = opened[1] if opened is not None else None
            wire = encode(seq, message, reply_to=reply_to, max_payload=self.max_payload)
            if opened is not None:
                del self._open[seq]
                self._remember(seq, opened[0], wire)
        self.bytes_sent += len(wire)
        self.frames_sent += 1
        return wire

    def _remember(self, seq: int, crc: int, wire: bytes) -> None:
        self._history.pop(seq, None)
        self._history[seq] = (crc, wire)
        while len(self._history) > self._history_size:
            self._history.popitem(last=False)
