"""The link through a real pseudo-terminal: bulk transfers, exclusive use, a hang-up."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np
import pytest

from protocol import commands as c
from station.errors import DeviceGoneError, LinkTimeoutError, PortBusyError
from station.transport.exchange import RoundTrip
from station.transport.link import Link

from ..fake_device import TINY, FakeDevice, PtyServer

pytestmark = pytest.mark.integration


Start = Callable[..., tuple[FakeDevice, PtyServer]]


@pytest.fixture
def start() -> Iterator[Start]:
    servers: list[PtyServer] = []

    def run(max_payload: int = TINY.max_payload) -> tuple[FakeDevice, PtyServer]:
        device = FakeDevice(replace(TINY, max_payload=max_payload))
        servers.append(PtyServer(device))
        return device, servers[-1]

    yield run
    for server in servers:
        server.stop()


def test_bulk_transfers_and_resends_over_a_pty(start: Start) -> None:
    device, server = start()
    with Link.open(server.path, timeout=0.5) as link:
        assert link.line_rate is None  # a pty has no baud rate: its rate is measured
        rng = np.random.default_rng(5)
        banks = [rng.integers(0, 256, (32, 64), dtype=np.uint8) for _ in range(3)]
        for i, bank in enumerate(banks):
            link.load_bank(i, bank)
        np.testing.assert_array_equal(link.read_frame(), np.stack(banks, axis=-1))
        assert link.read_bank(1) == banks[1].tobytes()
        device.faults.drop_replies = 1
        assert link.trigger_pass(0) > 0
        assert link.stats.retries >= 1 and device.executed[c.TriggerPass] == 1
        device.faults.drop_replies = 1000
        with pytest.raises(LinkTimeoutError):
            link.commit()


def test_full_size_chunks_over_a_pty(start: Start) -> None:
    _, server = start(max_payload=65536)
    with Link.open(server.path, timeout=5.0) as link:
        link.reset(128, 64)
        data = np.arange(128 * 64, dtype=np.uint32).astype(np.uint8).reshape(64, 128)
        link.load_bank(0, data)
        assert link.read_bank(0) == data.tobytes()
        assert link.stats.retries == 0


def test_a_second_station_finds_the_port_busy(start: Start) -> None:
    _, server = start()
    with Link.open(server.path, timeout=0.5) as link:
        t0 = time.monotonic()
        with pytest.raises(PortBusyError, match="port busy: ") as info:
            Link.open(server.path, timeout=5.0)
        assert time.monotonic() - t0 < 2.0  # at once, not after a timeout
        assert "\n" not in str(info.value)
        assert isinstance(link.status(), c.StatusReply)  # the first station is undisturbed
    with Link.open(server.path, timeout=0.5) as again:  # free once the first has closed
        assert isinstance(again.status(), c.StatusReply)


def test_a_device_that_dies_is_gone_once(start: Start) -> None:
    _, server = start()
    with Link.open(server.path, timeout=0.5) as link:
        link.load_bank(0, bytes(range(256)) * 8)
        server.stop()  # both ends of the pty close: the host's side reads EIO
        with pytest.raises(DeviceGoneError):
            link.status()
        with pytest.raises(DeviceGoneError, match="reconnect"):
            link.status()


def test_traced_round_trips_account_for_their_whole_time(start: Start) -> None:
    """``Link.tracing`` records one ``RoundTrip`` per request answered at its first attempt,
    read straight off the pty; its stages are in order and add up to its total."""
    device, server = start()
    with Link.open(server.path, timeout=0.5) as link:
        link.reset()
        trace: list[RoundTrip] = []
        with link.tracing(trace):
            for i in range(5):
                link.load_lut(c.LutKind.INPUT, 0, 0, np.arange(16) * i)
            device.faults.drop_replies = 1
            link.commit()  # answered at its second attempt: not traced
        link.load_lut(c.LutKind.INPUT, 0, 0, np.arange(16))  # after the block: not traced
        assert len(trace) == 5
        for trip in trace:
            stages = (trip.encode, trip.write, trip.line_and_device, trip.decode, trip.wakeup)
            assert all(s >= 0 for s in stages)
            assert sum(stages) == pytest.approx(trip.total, rel=1e-6, abs=1e-3)
