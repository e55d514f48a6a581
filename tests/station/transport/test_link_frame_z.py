"""``Link.read_frame`` over READ_FRAME_Z, on the in-process device: the same frame as a plain
read in fewer bytes, reads again when the picture changes or the CRC fails, refuses a bomb,
and falls back to READ_FRAME on a device without it."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from devicesim.errors import DeviceFault
from protocol import commands as c
from protocol.connection import Received
from protocol.profile import get_profile
from station.errors import DeviceRejectedError, LinkError
from station.transport.link import Link

from ..device_link import DeviceLink
from ..fake_device import TINY, FakeDevice, FakePort

W, H = 64, 32


@pytest.fixture
def link() -> Iterator[DeviceLink]:
    small_replies = replace(get_profile("gmr270"), max_payload=256)  # many slices a frame
    lnk = DeviceLink(small_replies, size=(W, H))
    try:
        yield lnk
    finally:
        lnk.close()


def _show(link: Link, seed: int = 1, levels: int = 4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    banks = [rng.integers(0, levels, (H, W), dtype=np.uint8) * 60 for _ in range(3)]
    for i, bank in enumerate(banks):
        link.load_bank(i, bank)
    link.set_display(c.DisplayMode.BANKS, banks=(0, 1, 2))
    link.commit()
    return np.stack(banks, axis=-1)


def _reads(link: DeviceLink, kind: type[c.Command]) -> list[c.Command]:
    return [cmd for cmd in link.commands if isinstance(cmd, kind)]


def _starts(link: DeviceLink) -> int:
    """READ_FRAME_Z reads begun (slices from offset 0)."""
    return sum(1 for cmd in link.commands if isinstance(cmd, c.ReadFrameZ) and cmd.offset == 0)


def test_compressed_read_equals_the_plain_read_in_fewer_bytes(link: DeviceLink) -> None:
    want = _show(link)
    before = link.stats.bytes_received
    plain = link.read_frame(compressed=False)
    plain_bytes = link.stats.bytes_received - before
    before = link.stats.bytes_received
    got = link.read_frame()  # the device is version 1.2: compressed by default
    z_bytes = link.stats.bytes_received - before
    np.testing.assert_array_equal(plain, want)
    np.testing.assert_array_equal(got, want)
    assert len(_reads(link, c.ReadFrameZ)) > 2  # one reply's worth, then the rest in chunks
    assert z_bytes < plain_bytes / 2
    assert link.last_frame_number == link.device.frame_number
    assert link.endpoint.deflated == 1


def test_incompressible_frame_reads_back_too(link: DeviceLink) -> None:
    want = _show(link, levels=256)
    np.testing.assert_array_equal(link.read_frame(), want)


def test_picture_changed_between_slices_is_read_again(link: DeviceLink) -> None:
    _show(link)
    endpoint = link.endpoint
    serve = endpoint._handlers[c.Opcode.READ_FRAME_Z]
    served = 0

    def changing(command: c.Command, event: Received) -> c.Reply:
        nonlocal served
        served += 1
        if served == 2:  # someone changes the picture between the first slices
            endpoint.device.load_bank(0, 0, bytes(W * H))
            endpoint._unshown = True
        return serve(command, event)

    endpoint._handlers[c.Opcode.READ_FRAME_Z] = changing
    got = link.read_frame()
    np.testing.assert_array_equal(got, link.read_frame(compressed=False))
    assert not got[..., 0].any()
    assert _starts(link) == 2


def test_crc_mismatch_is_read_again(link: DeviceLink, monkeypatch: pytest.MonkeyPatch) -> None:
    want = _show(link)
    endpoint = link.endpoint
    real = endpoint.frame_stream
    wrong = zlib.compress(bytes(W * H * 3))  # a frame of the right size, not the one shown
    calls = 0

    def damaged_once() -> bytes:
        nonlocal calls
        calls += 1
        return wrong if calls == 1 else real()

    monkeypatch.setattr(endpoint, "frame_stream", damaged_once)
    np.testing.assert_array_equal(link.read_frame(), want)
    assert _starts(link) == 2

    monkeypatch.setattr(endpoint, "frame_stream", lambda: wrong)
    with pytest.raises(LinkError, match="CRC"):
        link.read_frame()


def test_a_bomb_is_refused_not_retried(link: DeviceLink, monkeypatch: pytest.MonkeyPatch) -> None:
    _show(link)
    bomb = zlib.compress(bytes(1000 * W * H * 3), 9)  # 6 MB of zeros in a few KB
    monkeypatch.setattr(link.endpoint, "frame_stream", lambda: bomb)
    with pytest.raises(LinkError, match="beyond"):
        link.read_frame()
    assert _starts(link) == 1


def test_a_device_that_refuses_it_is_read_plain(link: DeviceLink) -> None:
    want = _show(link)

    def unknown(command: c.Command, event: Received) -> c.Reply:
        raise DeviceFault(c.ErrorCode.UNKNOWN_OPCODE, "unknown opcode 0x51")

    link.endpoint._handlers[c.Opcode.READ_FRAME_Z] = unknown
    with pytest.raises(DeviceRejectedError):
        link.read_frame(compressed=True)
    np.testing.assert_array_equal(link.read_frame(), want)
    zs = len(_reads(link, c.ReadFrameZ))
    np.testing.assert_array_equal(link.read_frame(), want)
    assert len(_reads(link, c.ReadFrameZ)) == zs  # remembered: no second try
    link.reconnect()  # a new IDENTIFY: the device may offer it now
    link.endpoint._handlers[c.Opcode.READ_FRAME_Z] = link.endpoint._read_frame_z
    np.testing.assert_array_equal(link.read_frame(), want)
    assert len(_reads(link, c.ReadFrameZ)) > zs


def test_an_older_device_gets_plain_reads() -> None:
    device = FakeDevice(TINY)  # IDENTIFY version 0.0
    with Link(FakePort(device), timeout=1.0) as link:
        link.identify()
        frame = link.read_frame()
        assert frame.shape == (TINY.height, TINY.width, 3)
        assert device.executed[c.ReadFrame] >= 1 and not device.executed[c.ReadFrameZ]
