"""The device's exception: a refused command, carrying the protocol's typed error code.

A ``DeviceFault`` is not a crash: the endpoint turns it into an ``ErrorReply`` with the same
code and message, and the command that raised it changed nothing (SPEC section 1).
"""

from __future__ import annotations

from dpmodel.errors import DeviceFault  # the model raises it; one class for both

__all__ = ["DeviceFault"]
