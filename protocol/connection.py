"""A sans-I/O protocol endpoint in the style of h11: bytes in, events out, messages to bytes.

::

    conn = Connection("device")
    conn.receive_data(data_from_the_line)
    while (event := conn.next_event()) is not NEED_DATA:
        if isinstance(event, Received):      # a new command: run it, then
            line.write(conn.answer(event, reply))
        elif isinstance(event, Duplicate):   # a retransmitted command already answered
            line.write(event.reply)          # the recorded reply; do not run it again
        elif isinstance(event, Rejected):    # damaged, illegal or stale frame
            if (code := event.error_code) is not None:   # seq trusted (CRC good)
                line.write(conn.answer(event, ErrorReply(code, str(event.error))))

A ``"device"`` connection accepts commands and sends replies; a ``"host"`` connection the
reverse.  Nothing here raises on received bytes: every damaged, unknown, out-of-direction
or stale frame becomes a ``Rejected`` event holding a ``DecodeError``.

Sessions (SPEC.md 2.5): the device side opens a new session, with a new random token, at
every IDENTIFY it decodes, and rejects a later command whose header carries another token
(``StaleSessionError``, answered ``STALE_SESSION``) before anything else looks at it, so a
command from a host whose session has ended never runs, not even as a retransmission.  The
host side learns the token from the ``IdentifyReply`` it decodes and stamps it on every
command it encodes afterwards.

Retransmissions (SPEC.md 2.4): the device side keeps the replies to its last ``history``
commands, each keyed by the command's ``(seq, CRC)``; a frame equal to a recorded one is
handed back as a ``Duplicate`` with its recorded reply, and a repeat of a command that is
still being run (delivered, not answered yet) is dropped, since its one reply will come.
"""

from __future__ import annotations

import secrets
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, Literal

from . import commands as c
from .codec import decode_payload, encode
from .commands import Command, ErrorCode, Opcode, Reply
from .errors import (
    DecodeError,
    EncodeError,
    PayloadError,
    StaleSessionError,
    UnknownOpcodeError,
)
from .framing import DEFAULT_MAX_PAYLOAD, REPLY_BIT, FrameDecoder

__all__ = [
    "Connection",
    "Role",
    "Event",
    "Received",
    "Rejected",
    "Duplicate",
    "NEED_DATA",
    "NeedData",
    "DEFAULT_HISTORY",
    "new_session_token",
]

Role = Literal["host", "device"]
DEFAULT_HISTORY: Final = 64  #: replies a device remembers (SPEC.md section 2.4)


def new_session_token() -> int:
    """A random non-zero u32 (the default source of a device's session tokens)."""
    while True:
        token = secrets.randbits(32)
        if token:
            return token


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
    """A valid message: a command (device role) or a reply (host role).

    ``session`` is, at a device, the session the command belongs to (for IDENTIFY, the new
    one it opened; ``None`` before the first IDENTIFY); at a host it is ``None``.  ``crc``
    is the frame's CRC, which with ``seq`` identifies the command (``Connection.answer``).
    """

    seq: int
    message: Command | Reply
    session: int | None = None
    crc: int = field(default=0, compare=False)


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
        if isinstance(self.error, StaleSessionError):
            return ErrorCode.STALE_SESSION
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
    new_session
        Device role: where session tokens come from (a non-zero u32 each call); random by
        default, injectable so tests and simulations are reproducible.
    """

    def __init__(
        self,
        role: Role,
        *,
        max_payload: int = DEFAULT_MAX_PAYLOAD,
        history: int = DEFAULT_HISTORY,
        new_session: Callable[[], int] = new_session_token,
    ) -> None:
        if role not in ("host", "device"):
            raise ValueError(f"role must be 'host' or 'device', not {role!r}")
        self.role: Role = role
        self._decoder = FrameDecoder(max_payload)
        self._history_size = history
        self._new_session = new_session
        self._session: int | None = None
        # device role: (seq, crc) -> command opcode of commands delivered, not answered,
        # in the order they came
        self._open: OrderedDict[tuple[int, int], int] = OrderedDict()
        # device role: (seq, crc) -> reply wire bytes, oldest first
        self._history: OrderedDict[tuple[int, int], bytes] = OrderedDict()
        self.bytes_received = 0
        self.bytes_sent = 0
        self.frames_received = 0
        self.frames_sent = 0
        self.frames_rejected = 0
        self.duplicates = 0  #: device role: retransmissions answered from the record or dropped

    # ----------------------------------------------------------------- properties

    @property
    def max_payload(self) -> int:
        return self._decoder.max_payload

    @max_payload.setter
    def max_payload(self, value: int) -> None:
        self._decoder.max_payload = value

    @property
    def session(self) -> int | None:
        """The session token: at a host, the one learnt from the last ``IdentifyReply``
        (stamped on every command sent); at a device, the current one.  ``None`` before
        the first IDENTIFY (commands then carry 0)."""
        return self._session

    @session.setter
    def session(self, value: int | None) -> None:
        if value is not None and not 1 <= value <= 0xFFFFFFFF:
            raise ValueError(f"session={value} not in 1..2**32-1")
        self._session = value

    @property
    def backlog(self) -> int:
        """Bytes of complete frames received but not yet returned by ``next_event``."""
        return self._decoder.queued

    @property
    def in_flight(self) -> int:
        """Device role: commands delivered and not answered yet."""
        return len(self._open)

    @property
    def recorded(self) -> int:
        """Device role: replies held in the retransmission record."""
        return len(self._history)

    # ----------------------------------------------------------------- receiving

    def receive_data(self, data: bytes | bytearray | memoryview) -> None:
        """Buffer received bytes (at most one incomplete frame is kept)."""
        self.bytes_received += len(data)
        self._decoder.feed(data)

    def next_event(self) -> Event | NeedData:
        """The next event, or ``NEED_DATA``.  Never raises on received bytes."""
        while True:
            try:
                frame = self._decoder.next_frame()
                if frame is None:
                    return NEED_DATA
                is_reply = bool(frame.opcode & REPLY_BIT)
                if is_reply != (self.role == "host"):
                    what = "a reply" if is_reply else "a command"
                    raise UnknownOpcodeError(
                        f"opcode 0x{frame.opcode:02X} is {what}, not accepted by a {self.role}",
                        frame.seq,
                        frame.opcode,
                    )
                if frame.session is not None and frame.opcode != Opcode.IDENTIFY:
                    self._check_session(frame.seq, frame.opcode, frame.session)
                message = decode_payload(frame.opcode, frame.payload, frame.seq)
            except DecodeError as exc:
                self.frames_rejected += 1
                return Rejected(exc)
            except Exception as exc:  # defensive: a bug must not let line noise crash a server
                self.frames_rejected += 1
                return Rejected(PayloadError(f"undecodable frame: {exc!r}"))
            self.frames_received += 1
            if self.role == "host":
                if isinstance(message, c.IdentifyReply):
                    self._session = message.session  # stamped on every later command
                return Received(frame.seq, message)
            assert isinstance(message, Command)
            event = self._device_event(frame.seq, frame.crc, frame.opcode, message)
            if event is not None:
                return event

    def _check_session(self, seq: int, opcode: int, session: int) -> None:
        current = self._session or 0
        if session != current:
            raise StaleSessionError(
                f"session {session:#010x} is not the current session {current:#010x}",
                seq,
                opcode,
                session,
            )

    def _device_event(self, seq: int, crc: int, opcode: int, message: Command) -> Event | None:
        key = (seq, crc)
        if isinstance(message, c.Identify):
            # a new session: older sequence numbers and tokens mean nothing now
            self._history.clear()
            previous = self._session
            token = self._new_session()
            while token == previous or not 1 <= token <= 0xFFFFFFFF:
                token = self._new_session()
            self._session = token
        else:
            recorded = self._history.get(key)
            if recorded is not None:
                self.duplicates += 1
                return Duplicate(seq, message, recorded)
            if key in self._open:  # a repeat of a command still running: one reply will come
                self.duplicates += 1
                return None
        self._open[key] = opcode
        return Received(seq, message, self._session, crc)

    # ----------------------------------------------------------------- sending

    def send(self, seq: int, message: Command | Reply) -> bytes:
        """The wire bytes of ``message`` with sequence number ``seq``.

        A host stamps its session on the command.  A device's reply answers the oldest
        command with ``seq`` not answered yet (devices answer in order), is recorded for
        retransmissions, and a bare ``Ack()`` gets that command's opcode; with no such
        command the reply is sent unrecorded (use ``answer`` to reply to a rejected frame).

        Raises
        ------
        EncodeError
            The message is illegal, too long, or goes the wrong way for this role.
        """
        if self.role == "host":
            if not isinstance(message, Command):
                raise EncodeError(f"a host sends commands, not {type(message).__name__}")
            wire = encode(seq, message, max_payload=self.max_payload, session=self._session or 0)
            return self._sent(wire)
        key = next((k for k in self._open if k[0] == seq), None)
        return self._reply(seq, key, message)

    def answer(self, event: Received | Rejected, reply: Reply) -> bytes:
        """Device role: the wire bytes of ``reply`` to exactly this event's frame.

        The reply to a ``Received`` command is recorded under the command's ``(seq, CRC)``;
        the reply to a ``Rejected`` frame is not (SPEC.md 2.4).

        Raises
        ------
        EncodeError
            The reply is illegal or too long, or the event has no trusted ``seq``.
        """
        if self.role != "device":
            raise EncodeError("only a device answers events")
        if isinstance(event, Received):
            key: tuple[int, int] | None = (event.seq, event.crc)
            seq = event.seq
        else:
            if event.seq is None:
                raise EncodeError("a frame whose CRC failed has no trusted seq to answer")
            key, seq = None, event.seq
        return self._reply(seq, key, reply)

    def _reply(self, seq: int, key: tuple[int, int] | None, message: Command | Reply) -> bytes:
        if not isinstance(message, Reply):
            raise EncodeError(f"a device sends replies, not {type(message).__name__}")
        opcode = self._open.get(key) if key is not None else None
        wire = encode(seq, message, reply_to=opcode, max_payload=self.max_payload)
        if key is not None and opcode is not None:
            del self._open[key]
            self._remember(key, wire)
        return self._sent(wire)

    def _sent(self, wire: bytes) -> bytes:
        self.bytes_sent += len(wire)
        self.frames_sent += 1
        return wire

    def _remember(self, key: tuple[int, int], wire: bytes) -> None:
        self._history.pop(key, None)
        self._history[key] = wire
        while len(self._history) > self._history_size:
            self._history.popitem(last=False)
