"""The display-processor protocol, sans-I/O: bytes in, events out (see SPEC.md).

``codec.encode`` / ``codec.decode`` turn messages (``commands``) into wire frames and back;
``connection.Connection`` is the stateful endpoint both sides use; ``errors`` holds the
exception tree; ``profile`` describes what a device offers.
"""

from .codec import decode, encode
from .connection import NEED_DATA, Connection, Duplicate, Received, Rejected
from .errors import (
    CrcError,
    DecodeError,
    EncodeError,
    FramingError,
    PayloadError,
    ProtocolError,
    StaleSessionError,
    UnknownOpcodeError,
)
from .profile import PROFILES, Profile, get_profile

__all__ = [
    "encode", "decode", "Connection", "Received", "Rejected", "Duplicate", "NEED_DATA",
    "ProtocolError", "DecodeError", "CrcError", "FramingError", "UnknownOpcodeError",
    "PayloadError", "StaleSessionError", "EncodeError", "Profile", "PROFILES", "get_profile",
]
