"""The link among other hosts, restarts and bad lines: sessions and generations, stale
sessions, a device that goes away, reconnecting, threads calling at once and chunks that
adapt to the line."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from protocol import commands as c
from station.errors import DeviceGoneError, LinkError, SessionLostError
from station.transport.link import MIN_CHUNK, Link

from ..fake_device import FakeDevice, FakePort, PipePort
from .conftest import ROOMY, fake_link


def _data(seed: int) -> bytes:
    return np.random.default_rng(seed).integers(0, 256, 128 * 64, dtype=np.uint8).tobytes()


def test_another_host_ends_our_session(link: Link, device: FakeDevice) -> None:
    link.load_bank(0, _data(1))
    with fake_link(device) as other:  # a second host on the same device identifies
        assert other.session == device.session != link.session
        passes = device.executed[c.TriggerPass]
        with pytest.raises(SessionLostError, match="ended our session"):
            link.trigger_pass(0)
        assert device.executed[c.TriggerPass] == passes  # refused, never executed
        other.reset()
    assert link.device_changed()  # and the link is ours again
    assert link.session == device.session
    assert not link.device_changed()
    link.trigger_pass(0)


def test_device_changed_sees_what_other_hosts_did(link: Link, device: FakeDevice) -> None:
    link.load_bank(1, _data(2))
    link.set_alu(0, c.AluOp.SUB, 1)
    link.commit()
    assert link.generation == device.generation
    assert not link.device_changed()
    device.generation += 1  # somebody drove the device within our session
    assert link.device_changed()
    assert not link.device_changed()  # in step again


def test_a_lost_chunk_cut_again_is_still_predicted(device: FakeDevice) -> None:
    with fake_link(device) as link:
        device.faults.drop_replies = 1  # the first 4 KiB chunk executes, its ACK is lost
        link.load_bank(2, _data(3))
        assert bytes(device.banks[2]) == _data(3)
        assert not link.device_changed()  # the extra execution is known to be ours


def test_device_gone_is_reported_once_then_reconnect(link: Link, device: FakeDevice) -> None:
    link.load_bank(0, _data(4))
    port = link._exchange.port
    assert isinstance(port, PipePort)
    port.hang_up()  # the device process died: EIO on the line
    with pytest.raises(DeviceGoneError, match="Input/output error"):
        link.status()
    with pytest.raises(DeviceGoneError, match="reconnect"):
        link.commit()
    reply = link.reconnect()
    assert reply.session == link.session == device.session
    assert link.read_bank(0) == _data(4)  # the same device: it kept its banks
    assert not link.device_changed()


def test_reconnect_to_a_restarted_device(link: Link, device: FakeDevice) -> None:
    link.load_bank(0, _data(5))
    fresh = FakeDevice(ROOMY)
    link._opener = lambda url: FakePort(fresh)
    link.reconnect("fake://2")
    assert link.url == "fake://2" and link.session == fresh.session
    assert link.read_bank(0) == bytes(128 * 64)  # a new device holds nothing


def test_reconnect_needs_an_opener(device: FakeDevice) -> None:
    with Link(FakePort(device), url="fake://") as link, pytest.raises(LinkError, match="open"):
        link.reconnect()


def test_threads_calling_at_once(link: Link, device: FakeDevice) -> None:
    errors: list[BaseException] = []

    def worker(bank: int) -> None:
        try:
            for round_ in range(3):
                data = _data(10 * bank + round_)
                link.load_bank(bank, data)
                assert link.read_bank(bank) == data
                assert isinstance(link.status(), c.StatusReply)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(b,)) for b in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert link.generation == device.generation
    assert not link.device_changed()


def test_identify_waits_for_other_threads(link: Link, device: FakeDevice) -> None:
    errors: list[BaseException] = []

    def loader() -> None:
        try:
            for i in range(5):
                link.load_bank(1, _data(i))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    t = threading.Thread(target=loader)
    t.start()
    for _ in range(5):
        link.identify()  # a new session each time: no load may carry the old token
    t.join()
    assert errors == []
    assert bytes(device.banks[1]) == _data(4)


def test_chunks_shrink_on_a_bad_line_and_grow_back(link: Link, device: FakeDevice) -> None:
    device.faults.longest_frame = 700  # longer frames never get through
    link.load_bank(3, _data(6))
    assert bytes(device.banks[3]) == _data(6)
    assert MIN_CHUNK <= link.stats.chunk_min <= 512
    assert link.stats.resplits >= 1
    small = link.stats.chunk
    device.faults.longest_frame = 0  # the line is good again
    for i in range(6):
        link.load_bank(3, _data(7 + i))
    assert link.stats.chunk > small
    assert link.stats.chunk == ROOMY.max_payload  # back to whole payloads
    assert not link.device_changed()
