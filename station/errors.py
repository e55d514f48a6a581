"""The station's exceptions: one tree, so the CLI can turn any of them into one line.

``StationError``
    ``LinkError`` (the serial link failed) > ``LinkTimeoutError`` (no reply after retries)
    ``DeviceRejectedError`` (the device answered with an error code)
    ``SceneError`` (a DEM, photograph or bundle is unusable)
    ``PlanError`` (an aspect does not fit the device; the message says what would)
    ``ScriptError`` (a session script is malformed or an expectation failed)
"""

from __future__ import annotations


class StationError(Exception):
    """Base of every error the station reports to a user."""


class LinkError(StationError):
    """The serial link to the device failed (cannot open, closed, protocol violated)."""


class LinkTimeoutError(LinkError):
    """The device did not answer within the timeout, after all retries."""


class DeviceRejectedError(StationError):
    """The device refused a command; ``code`` is the protocol's ``ErrorCode``."""

    def __init__(self, code: object, message: str) -> None:
        super().__init__(f"device refused the command: {getattr(code, 'name', code)}: {message}")
        self.code = code
        self.device_message = message


class SceneError(StationError):
    """A DEM, photograph or scene bundle cannot be used (the message says why)."""


class PlanError(StationError):
    """An aspect cannot be compiled for the device's profile (the message says what would)."""


class ScriptError(StationError):
    """A session script is malformed or one of its expectations failed."""

    def __init__(self, message: str, line: int | None = None) -> None:
        super().__init__(f"line {line}: {message}" if line is not None else message)
        self.line = line
