"""The link through a real pseudo-terminal (the descriptor fast path of native ports)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np
import pytest

from protocol import commands as c
from station.errors import LinkTimeoutError
from station.transport.link import Link

from ..fake_device import TINY, FakeDevice, PtyServer

pytestmark = pytest.mark.integration


Start = Callable[..., tuple[FakeDevice, PtyServer]]


@pytest.fixture
def start() -> Iterator[Start]:
    servers: list[PtyServer] = []

    def run(**profile_changes: int) -> tuple[FakeDevice, PtyServer]:
        device = FakeDevice(replace(TINY, **profile_changes))
        servers.append(PtyServer(device))
        return device, servers[-1]

    yield run
    for server in servers:
        server.stop()


def test_bulk_transfers_and_retries_over_a_pty(start: Start) -> None:
    device, server = start()
    with Link.open(server.path, timeout=0.5, retries=2) as link:
        assert link._fd is not None  # a native port: the descriptor path is used
        rng = np.random.default_rng(5)
        banks = [rng.integers(0, 256, (32, 64), dtype=np.uint8) for _ in range(3)]
        for i, bank in enumerate(banks):
            link.load_bank(i, bank)
        np.testing.assert_array_equal(link.read_frame(), np.stack(banks, axis=-1))
        assert link.read_bank(1) == banks[1].tobytes()
        device.faults.drop_replies = 1
        assert link.trigger_pass(0) > 0
        assert link.stats.retries >= 1 and device.executed[c.TriggerPass] == 1
        device.faults.drop_replies = 10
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
