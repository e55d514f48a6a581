"""The model's exception: a refused command, carrying the protocol's typed error code.

A ``DeviceFault`` is not a crash: the device's endpoint turns it into an ``ErrorReply`` with
the same code and message, and the command that raised it changed nothing (SPEC section 1).
"""

from __future__ import annotations

from protocol.commands import ErrorCode

__all__ = ["DeviceFault"]


class DeviceFault(Exception):
    """The device refused a command; ``code`` says why in the protocol's terms."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message
