"""The protocol's exception tree, so callers can tell a damaged frame from a local mistake.

``ProtocolError``
    ``DecodeError`` - bytes from the other end cannot be turned into a message:
        ``FramingError`` (COBS damage, a frame too short or too long),
        ``CrcError`` (the frame's CRC-32 does not match),
        ``UnknownOpcodeError`` (CRC good, opcode not one this role accepts),
        ``PayloadError`` (CRC good, payload does not match the opcode's layout),
        ``StaleSessionError`` (CRC good, a command carries a session token that is not
        the device's current one: SPEC.md section 2.5).
    ``EncodeError`` - a message built locally cannot be put on the wire.

A ``DecodeError`` raised after the CRC was checked carries the frame's ``seq`` and
``opcode`` so a device can still answer with an ``ErrorReply`` for that sequence number.
"""

from __future__ import annotations

__all__ = [
    "ProtocolError",
    "DecodeError",
    "FramingError",
    "CrcError",
    "UnknownOpcodeError",
    "PayloadError",
    "StaleSessionError",
    "EncodeError",
]


class ProtocolError(Exception):
    """Base of every protocol error."""


class DecodeError(ProtocolError):
    """Received bytes do not form a valid message.

    ``seq`` and ``opcode`` are known (not ``None``) only once the CRC has been checked,
    because before that no byte of the frame can be trusted.
    """

    def __init__(self, message: str, seq: int | None = None, opcode: int | None = None) -> None:
        super().__init__(message)
        self.seq = seq
        self.opcode = opcode


class FramingError(DecodeError):
    """COBS decoding failed, or the frame is shorter than a header or longer than the limit."""


class CrcError(DecodeError):
    """The CRC-32 over sequence number, opcode and payload does not match."""


class UnknownOpcodeError(DecodeError):
    """The opcode is not one the receiving role accepts (a command for a device, a reply for
    a host)."""


class PayloadError(DecodeError):
    """The payload's length or contents do not fit the opcode's layout."""


class StaleSessionError(DecodeError):
    """A command whose session token is not the device's current session: it comes from a
    host whose session has ended (another IDENTIFY, a restart), so it must never run."""

    def __init__(self, message: str, seq: int, opcode: int, session: int) -> None:
        super().__init__(message, seq, opcode)
        self.session = session


class EncodeError(ProtocolError, ValueError):
    """A message built locally is illegal (a field out of range, a payload too long)."""
