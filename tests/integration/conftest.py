"""Fixtures of the integration tests: real ``devicesim serve`` processes behind real ptys."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial

from protocol import commands as c
from protocol.connection import NEED_DATA, Connection, Received
from station.transport.device_process import DeviceProcess
from station.transport.link import Link


@pytest.fixture(scope="module", params=["fast", "faithful"])
def server(request: pytest.FixtureRequest) -> Iterator[DeviceProcess]:
    """One server per timing, shared by a module's tests (each test opens its own link)."""
    with DeviceProcess.start(profile="gmr270", timing=request.param) as proc:
        yield proc
        assert proc.alive, proc.stderr_text()
        errors = proc.stderr_text()
    assert "internal error" not in errors, errors


@pytest.fixture
def link(server: DeviceProcess) -> Iterator[Link]:
    with Link.open(server.port, timeout=2.0) as lnk:
        lnk.reset()
        yield lnk


class RawHost:
    """A bare host on the line: exact frames out, decoded replies in (for injecting
    duplicates, garbage and damaged frames that a ``Link`` would never send)."""

    def __init__(self, port: str) -> None:
        self.port = serial.Serial(port, timeout=0.02)
        self.port.reset_input_buffer()
        self.conn = Connection("host")
        self.seq = 1000

    def wire(self, command: c.Command, seq: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        return self.conn.send(seq, command)

    def write(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def replies(
        self, count: int, timeout: float = 2.0, settle: float = 0.1
    ) -> list[tuple[int, c.Reply]]:
        """At least ``count`` replies (waiting up to ``timeout``), then whatever else comes
        within ``settle`` seconds, so that an extra reply is not missed."""
        out: list[tuple[int, c.Reply]] = []
        deadline = time.monotonic() + timeout
        quiet_until: float | None = None
        while time.monotonic() < (quiet_until or deadline):
            data = self.port.read(self.port.in_waiting or 1)
            if data:
                self.conn.receive_data(data)
                while (event := self.conn.next_event()) is not NEED_DATA:
                    assert isinstance(event, Received), event
                    assert isinstance(event.message, c.Reply)
                    out.append((event.seq, event.message))
            if len(out) >= count and quiet_until is None:
                quiet_until = time.monotonic() + settle
        return out

    def call(self, command: c.Command) -> c.Reply:
        self.write(self.wire(command))
        ((seq, reply),) = self.replies(1, settle=0.0)
        assert seq == self.seq
        return reply

    def close(self) -> None:
        self.port.close()


@pytest.fixture
def raw(server: DeviceProcess) -> Iterator[RawHost]:
    host = RawHost(server.port)
    try:
        host.call(c.Identify())
        host.call(c.Reset())
        yield host
    finally:
        host.close()
