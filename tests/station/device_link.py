"""An in-process device behind the real ``station.transport.link.Link``: no pty, no server process.

``EndpointPort`` is the pyserial-like port ``Link`` accepts (``write``, ``read``,
``in_waiting``, ``timeout``, ``close``); what is written goes through a
``devicesim.endpoint.Endpoint`` (the protocol server's pure core, *fast* timing) and its
replies are read back. So sessions, the runner, the station and its compiler are tested on
the whole protocol path, deterministically, in milliseconds; ``link.stats`` counts the real
bytes on the wire.

The port also decodes, on the side, every command frame written to it into ``commands``
(what reached the device, in order), so tests can assert on what an update sent.
"""

from __future__ import annotations

from devicesim.core import Device
from devicesim.endpoint import Endpoint
from protocol import codec
from protocol import commands as c
from protocol.framing import FrameDecoder
from protocol.profile import Profile, get_profile
from station.transport.link import Link


class EndpointPort:
    """A serial port whose other end is an ``Endpoint`` in this process.

    ``commands`` is every command frame written, decoded (a tap on the line, decoded only
    when asked for; the endpoint decodes its own copy of the bytes).
    """

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.timeout: float | None = 0.01
        self._rx = bytearray()
        self.is_open = True
        self._commands: list[c.Command] = []
        self._written: list[bytes] = []  # decoded into _commands when asked for
        self._tap = FrameDecoder(endpoint.connection.max_payload)

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    @property
    def commands(self) -> list[c.Command]:
        """Every command written so far, decoded, in order."""
        for data in self._written:
            self._tap.feed(data)
            while (frame := self._tap.next_frame()) is not None:
                message = codec.decode_payload(frame.opcode, frame.payload, frame.seq)
                assert isinstance(message, c.Command)
                self._commands.append(message)
        self._written.clear()
        return self._commands

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self._written.append(data)
        self._rx += self.endpoint.receive(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.is_open = False


class DeviceLink(Link):
    """``Link`` to an in-process ``Device``, identified and ready.

    Parameters
    ----------
    profile
        A profile name or a ``Profile`` (its frame size is the device's).
    engine
        The device's engine: ``"fast"`` or ``"staged"`` (the stage-by-stage reference).
    size
        ``(width, height)``: start the device at this frame size instead of the profile's.

    ``.device`` is the device itself; ``.commands`` the commands that reached it (the port's
    record, IDENTIFY included).
    """

    def __init__(self, profile: str | Profile = "gmr270", *, engine: str = "fast",
                 size: tuple[int, int] | None = None) -> None:
        prof = get_profile(profile) if isinstance(profile, str) else profile
        if size is not None:
            prof = prof.with_size(*size)
        self.device = Device(prof, engine)
        self.port = EndpointPort(Endpoint(self.device))
        super().__init__(self.port, url="endpoint://")
        self.identify()

    @property
    def commands(self) -> list[c.Command]:
        return self.port.commands

    def close(self) -> None:
        super().close()
        self.device.close()
