"""An in-process device behind the real ``station.link.Link``: no pty, no server process.

``EndpointPort`` is the pyserial-like port ``Link`` accepts (``write``, ``read``,
``in_waiting``, ``timeout``, ``close``); what is written goes through a
``devicesim.endpoint.Endpoint`` (the protocol server's pure core, *fast* timing) and its
replies are read back. So sessions, the runner and the station are tested on the whole
protocol path, deterministically, in milliseconds.
"""

from __future__ import annotations

from devicesim.core import Device
from devicesim.endpoint import Endpoint
from protocol.profile import get_profile
from station.link import Link


class EndpointPort:
    """A serial port whose other end is an ``Endpoint`` in this process."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.timeout: float | None = 0.01
        self._rx = bytearray()
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def write(self, data: bytes) -> int:
        self._rx += self.endpoint.receive(bytes(data))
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
    """``Link`` to an in-process ``Device``; ``.device`` gives tests the device itself."""

    def __init__(self, profile: str = "gmr270") -> None:
        self.device = Device(get_profile(profile))
        super().__init__(EndpointPort(Endpoint(self.device)), url="endpoint://")
        self.identify()

    def close(self) -> None:
        super().close()
        self.device.close()
