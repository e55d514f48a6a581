"""The link's protocol log: every frame each way, bounded, with opcode, seq, size and code."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest

from station.errors import DeviceRejectedError
from station.transport.link import Link
from station.transport.stats import LOG_KEEP, LogEntry

from ..fake_device import FakeDevice, FakePort


@pytest.fixture
def device() -> FakeDevice:
    return FakeDevice()


@pytest.fixture
def link(device: FakeDevice) -> Iterator[Link]:
    lk = Link(FakePort(device), url="fake://", timeout=0.4, window=4)
    lk.identify()
    yield lk
    lk.close()


def test_each_command_and_reply_is_logged_in_order(link: Link) -> None:
    link.status()
    log = link.protocol_log()
    assert [(e.direction, e.opcode) for e in log] == [
        ("sent", "IDENTIFY"),
        ("received", "IDENTIFY"),
        ("sent", "STATUS"),
        ("received", "STATUS"),
    ]
    assert log[2].seq == log[3].seq and log[0].seq != log[2].seq
    assert log[2].size == 0 and log[3].size > 0  # STATUS carries nothing, its reply does
    assert all(isinstance(e, LogEntry) and e.code is None for e in log)
    assert log[0].time <= log[-1].time
    with pytest.raises(dataclasses.FrozenInstanceError):
        log[0].seq = 1  # type: ignore[misc]


def test_bulk_payload_sizes_and_acks(link: Link) -> None:
    link.load_bank(0, bytes(range(256)) * 2, verify=False)
    sent = [e for e in link.protocol_log() if e.direction == "sent" and e.opcode == "LOAD_BANK"]
    assert sent and sum(e.size - 5 for e in sent) == 512  # 5 header bytes each (SPEC.md)
    acks = [e for e in link.protocol_log() if e.direction == "received" and e.opcode == "LOAD_BANK"]
    assert {e.seq for e in acks} == {e.seq for e in sent}


def test_error_replies_carry_their_code(link: Link) -> None:
    with pytest.raises(DeviceRejectedError):
        link.bank_checksum(9)
    last = link.protocol_log()[-1]
    assert (last.direction, last.opcode, last.code) == ("received", "ERROR", "OUT_OF_RANGE")
    assert last.seq == link.protocol_log()[-2].seq


def test_the_log_is_bounded(link: Link) -> None:
    for _ in range(LOG_KEEP // 2 + 10):
        link.status()
    log = link.protocol_log()
    assert len(log) == LOG_KEEP
    assert log[-1].opcode == "STATUS" and "IDENTIFY" not in {e.opcode for e in log}


def test_rejected_frames_are_logged(link: Link, device: FakeDevice) -> None:
    device.faults.garbage_before_reply = b"\x13\x37\x00\xff\xfe"
    link.status()
    assert "REJECTED" in {e.opcode for e in link.protocol_log() if e.direction == "received"}


def test_entries_validate() -> None:
    with pytest.raises(ValueError, match="direction"):
        LogEntry(0.0, "up", "STATUS", 1, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="size"):
        LogEntry(0.0, "sent", "STATUS", 1, -1)
