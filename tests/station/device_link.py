"""An in-process device behind the real ``station.transport.link.Link``: no pty, no server process.

``EndpointPort`` is a pyserial-like port (see ``fake_device.PipePort``) whose far end is a
``devicesim.endpoint.Endpoint`` (the protocol server's pure core, *fast* timing): what is
written runs through it in the writer's thread and its replies wait for the link's reader
thread, as bytes on a line would.  So sessions, the runner, the station and its compiler are
tested on the whole protocol path, deterministically, in milliseconds; ``link.stats`` counts
the real bytes on the wire.

The port also decodes, on the side, every command frame written to it into ``commands``
(what reached the device, in order), so tests can assert on what an update sent.
"""

from __future__ import annotations

from collections.abc import Callable

from devicesim.core import Device
from devicesim.endpoint import Endpoint
from protocol import codec
from protocol import commands as c
from protocol.framing import FrameDecoder
from protocol.profile import Profile, get_profile
from station.transport.link import Link

from .fake_device import PipePort


class _Tap:
    """Every command frame written to the device's ports, decoded only when asked for."""

    def __init__(self, max_payload: int) -> None:
        self._decoder = FrameDecoder(max_payload)
        self._written: list[bytes] = []
        self._commands: list[c.Command] = []

    def record(self, data: bytes) -> None:
        self._written.append(data)

    @property
    def commands(self) -> list[c.Command]:
        for data in self._written:
            self._decoder.feed(data)
            while (frame := self._decoder.next_frame()) is not None:
                message = codec.decode_payload(frame.opcode, frame.payload, frame.seq)
                assert isinstance(message, c.Command)
                self._commands.append(message)
        self._written.clear()
        return self._commands


class EndpointPort(PipePort):
    """A serial port whose other end is an ``Endpoint`` in this process."""

    def __init__(self, endpoint: Endpoint, tap: _Tap | None = None) -> None:
        super().__init__(self._through)
        self.endpoint = endpoint
        self.tap = tap or _Tap(endpoint.connection.max_payload)

    def _through(self, data: bytes) -> bytes:
        self.tap.record(data)
        out = self.endpoint.receive(data)
        while getattr(self.endpoint, "backlog", 0):  # bounded endpoints keep the rest
            out += self.endpoint.receive(b"")
        return out

    @property
    def commands(self) -> list[c.Command]:
        """Every command written so far, decoded, in order."""
        return self.tap.commands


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
    record, IDENTIFY included).  ``reconnect()`` opens a new port to the same device (a new
    session), as after a cable was pulled.
    """

    def __init__(
        self,
        profile: str | Profile = "gmr270",
        *,
        engine: str = "fast",
        size: tuple[int, int] | None = None,
        timeout: float = 5.0,
    ) -> None:
        prof = get_profile(profile) if isinstance(profile, str) else profile
        if size is not None:
            prof = prof.with_size(*size)
        self.device = Device(prof, engine)
        self.endpoint = Endpoint(self.device)
        self.port = EndpointPort(self.endpoint)
        tap = self.port.tap

        def reopen(url: str) -> EndpointPort:
            self.port = EndpointPort(self.endpoint, tap)
            return self.port

        super().__init__(self.port, url="endpoint://", timeout=timeout, opener=reopen)
        try:
            self.identify()
        except BaseException:
            self.close()
            raise

    @property
    def commands(self) -> list[c.Command]:
        return self.port.commands

    def close(self) -> None:
        super().close()
        self.device.close()


def record_batches(link: Link) -> list[list[type]]:
    """From now on, the command types of every batch ``link`` sends and waits for."""
    seen: list[list[type]] = []
    exchange = link._exchange
    call: Callable[..., list[c.Reply]] = exchange.call

    def recording(commands: list[c.Command], window: int = 1) -> list[c.Reply]:
        seen.append([type(command) for command in commands])
        return call(commands, window)

    exchange.call = recording  # type: ignore[method-assign]
    return seen
