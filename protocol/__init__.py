"""The display-processor protocol, sans-I/O: bytes in, events out (see SPEC.md).

``codec.encode`` / ``codec.decode`` turn messages (``commands``) into wire frames and back;
``connection.Connection`` is the stateful endpoint both sides use; ``errors`` holds the
exception tree; ``profile`` describes what a device offers.

The names below are imported from their modules when first used, so a program that needs
only ``protocol.profile`` (a command line's ``--profile`` choices) does not pay for the codec.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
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

#: Exported name -> the module that defines it.
_HOME = {
    **dict.fromkeys(("encode", "decode"), "codec"),
    **dict.fromkeys(("Connection", "Received", "Rejected", "Duplicate", "NEED_DATA"), "connection"),
    **dict.fromkeys(
        (
            "ProtocolError",
            "DecodeError",
            "CrcError",
            "FramingError",
            "UnknownOpcodeError",
            "PayloadError",
            "StaleSessionError",
            "EncodeError",
        ),
        "errors",
    ),
    **dict.fromkeys(("Profile", "PROFILES", "get_profile"), "profile"),
}

__all__ = [
    "encode", "decode", "Connection", "Received", "Rejected", "Duplicate", "NEED_DATA",
    "ProtocolError", "DecodeError", "CrcError", "FramingError", "UnknownOpcodeError",
    "PayloadError", "StaleSessionError", "EncodeError", "Profile", "PROFILES", "get_profile",
]  # fmt: skip
assert set(__all__) == set(_HOME)


def __getattr__(name: str) -> object:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'protocol' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{home}", __name__), name)
    globals()[name] = value
    return value
