"""The station's exceptions: one tree, so the CLI can turn any of them into one line.

``StationError``
    ``LinkError`` (the serial link failed)
        ``PortBusyError`` (another station holds the port)
        ``DeviceGoneError`` (the device went away: EIO, hang-up, stopped answering)
            ``LinkTimeoutError`` (no reply within the time the caller allowed)
        ``SessionLostError`` (the device answered STALE_SESSION: another host identified,
        or the device restarted, since our IDENTIFY)
    ``DeviceRejectedError`` (the device answered with an error code)
    ``SceneError`` (a DEM, photograph or bundle is unusable)
    ``PlanError`` (an aspect does not fit the device; ``alternatives`` say what would)
    ``ScriptError`` (a session script is malformed or an expectation failed)
"""

from __future__ import annotations

import enum
from collections.abc import Iterable


class StationError(Exception):
    """Base of every error the station reports to a user."""


class LinkError(StationError):
    """The serial link to the device failed (cannot open, closed, protocol violated)."""


class PortBusyError(LinkError):
    """The port is held by another station (opened exclusively); nothing was sent."""


class DeviceGoneError(LinkError):
    """The device went away (EIO, hang-up) or stopped answering; reconnect to go on.

    The link reports it once, with the cause; every later call fails at once with a
    ``DeviceGoneError`` too, until ``Link.reconnect``.
    """


class LinkTimeoutError(DeviceGoneError):
    """The device did not answer within the time the caller allowed, resends included."""


class SessionLostError(LinkError):
    """The device refused a command as STALE_SESSION: our session ended (another host
    identified or the device restarted), so the command had no effect."""


class DeviceRejectedError(StationError):
    """The device refused a command; ``code`` is the protocol's ``ErrorCode``."""

    def __init__(self, code: object, message: str) -> None:
        super().__init__(f"device refused the command: {getattr(code, 'name', code)}: {message}")
        self.code = code
        self.device_message = message


class SceneError(StationError):
    """A DEM, photograph or scene bundle cannot be used (the message says why)."""


class PlanError(StationError):
    """An aspect cannot be compiled for the device's profile.

    The message is one line for a person; the fields hold the same facts for a program
    (a report, a console offering the next best request, a test).

    Attributes
    ----------
    alternatives : tuple of enum members
        The changes of request that would compile, in the message's order: members of
        the compiler's ``Alternative`` (typed here as plain enums, the errors sitting
        below the compiler). Empty when none would, or none is known.
    banks_needed, banks_available : int or None
        When the banks ran out: what the smallest plan needs, and what the profile has.
    """

    def __init__(
        self,
        message: str,
        *,
        alternatives: Iterable[enum.Enum] = (),
        banks_needed: int | None = None,
        banks_available: int | None = None,
    ) -> None:
        super().__init__(message)
        self.alternatives: tuple[enum.Enum, ...] = tuple(alternatives)
        self.banks_needed = banks_needed
        self.banks_available = banks_available


class ScriptError(StationError):
    """A session script is malformed or one of its expectations failed."""

    def __init__(self, message: str, line: int | None = None) -> None:
        super().__init__(f"line {line}: {message}" if line is not None else message)
        self.line = line
