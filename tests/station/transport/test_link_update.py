"""``Link.update``: the session check, an update's commands and its COMMIT in one burst,
and the cases where the COMMIT must wait (several commands, a frame sent again)."""

from __future__ import annotations

import numpy as np

from protocol import commands as c
from station.transport.link import Link

from ..device_link import record_batches
from ..fake_device import FakeDevice
from .conftest import fake_link


def _lut(seed: int, processor: int = 0) -> c.LoadLut:
    values = np.random.default_rng(seed).integers(-4000, 4000, 256).astype("<i2")
    return c.LoadLut(c.LutKind.INPUT, processor, 0, 0, values.tobytes())


def test_check_command_and_commit_go_in_one_burst(link: Link, device: FakeDevice) -> None:
    batches = record_batches(link)
    device.faults.batch = 3  # no reply leaves before all three commands arrived
    lut = _lut(1)
    done = link.update([lut], check=True, commit=True)
    assert batches == [[c.Status, c.LoadLut, c.Commit]]
    assert not done.changed and done.commits == 1 and done.frame == device.frame
    assert [type(cmd) for _, cmd in device.seen[-3:]] == [c.Status, c.LoadLut, c.Commit]
    assert device.luts[(c.LutKind.INPUT, 0, 0)] == lut.data
    assert link.generation == device.generation  # the prediction went on from the STATUS
    assert not link.device_changed()


def test_several_commands_are_acknowledged_before_the_commit(
    link: Link, device: FakeDevice
) -> None:
    batches = record_batches(link)
    done = link.update([_lut(1, 0), _lut(2, 1)], check=True, commit=True)
    # a COMMIT behind two commands could show one without the other if a frame were lost
    assert batches == [[c.Status, c.LoadLut, c.LoadLut], [c.Commit]]
    assert not done.changed and done.commits == 1 and len(done.replies) == 2
    assert not link.device_changed()


def test_a_command_cut_into_chunks_is_acknowledged_before_the_commit(link: Link) -> None:
    batches = record_batches(link)
    big = c.LoadLut(c.LutKind.OUTPUT, 0, 0, 0, bytes(range(256)) * 32)  # 8 KiB: two chunks
    link.update([big], commit=True)
    assert batches == [[c.LoadLut], [c.Commit]]


def test_another_hosts_change_is_seen_and_nothing_committed_after(
    link: Link, device: FakeDevice
) -> None:
    commits = device.executed[c.Commit]
    device.generation += 1  # a change none of our commands made (a second host, a reset)
    done = link.update([_lut(1)], check=True, commit=True)
    assert done.changed and done.frame is None
    assert device.executed[c.Commit] == commits + 1  # the burst's own, no second one
    assert not link.device_changed()  # the prediction goes on from what STATUS said


def test_a_lost_session_is_reported_as_changed(link: Link, device: FakeDevice) -> None:
    with fake_link(device) as other:
        assert other.session == device.session != link.session
    done = link.update([_lut(1)], check=True, commit=True)
    assert done.changed and done.replies == []
    assert link.session == device.session  # identified again: ours
    assert not link.device_changed()


def test_a_lost_command_is_committed_again_after_its_resend(link: Link, device: FakeDevice) -> None:
    device.faults.longest_frame = 200  # the 512-byte LUT frame is lost until cut smaller
    lut = _lut(3)
    done = link.update([lut], check=True, commit=True)
    assert not done.changed and done.commits == 2
    kinds = [type(cmd) for _, cmd in device.seen]
    assert kinds[-1] is c.Commit and kinds.count(c.Commit) == 2  # the last after every chunk
    assert device.luts[(c.LutKind.INPUT, 0, 0)] == lut.data
    assert not link.device_changed()
