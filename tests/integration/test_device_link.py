"""End to end: the station link over a real pty to a real ``devicesim serve``, in both timings,
checked byte for byte against the emulation core run in-process."""

from __future__ import annotations

import os
import time
import zlib
from collections.abc import Sequence

import numpy as np
import pytest

from devicesim.core import Device
from protocol import commands as c
from protocol.profile import Profile
from station.errors import DeviceRejectedError
from station.transport.device_process import DeviceProcess, DeviceStartError
from station.transport.link import Link
from station.transport.video import VideoError, VideoReader

from .conftest import RawHost
from .programs import apply_reference, increment_pass, output_lut, random_program

pytestmark = pytest.mark.integration


def _send(link: Link, command: c.Command) -> None:
    if isinstance(command, c.LoadBank) and command.offset == 0:
        link.load_bank(command.bank, command.data, verify=True)
    else:
        link.send(command)


def _displayed(link: Link, timing: str, frame: int) -> None:
    """Faithful timing: wait until frame ``frame`` (a commit's) is on the screen."""
    if timing == "fast":
        return
    deadline = time.monotonic() + 2.0
    while link.status().frame < frame:
        assert time.monotonic() < deadline, "the video clock does not run"
        time.sleep(0.005)


def _run_and_compare(
    link: Link, ref: Device, program: Sequence[c.Command], timing: str, banks: int
) -> int:
    """Run ``program`` on both; compare the frame at every commit and pass, and every bank
    at the end.  Returns the number of frames compared."""
    assert link.profile is not None
    compared = 0
    for command in program:
        apply_reference(ref, command)
        if isinstance(command, c.Commit):
            _displayed(link, timing, link.commit())
        elif isinstance(command, c.TriggerPass):
            link.trigger_pass(command.processor)
        else:
            _send(link, command)
            continue
        got = link.read_frame()
        assert got.tobytes() == ref.frame().tobytes(), f"frame differs after {command}"
        compared += 1
    for b in range(banks):
        assert link.read_bank(b) == ref.read_bank(b, 0, ref.profile.width * ref.profile.height)
    return compared


def test_identify_reports_the_servers_profile_and_timing(link: Link, server: DeviceProcess) -> None:
    assert link.identity is not None and link.profile is not None
    assert link.identity.timing == server.timing
    assert link.profile == Profile(**server.info["profile"])


@pytest.mark.parametrize("seed", [11, 12])
def test_programs_give_the_in_process_devices_bytes(
    link: Link, server: DeviceProcess, seed: int
) -> None:
    assert link.profile is not None
    program = random_program(np.random.default_rng(seed), link.profile, steps=14)
    with Device(link.profile) as ref:
        compared = _run_and_compare(link, ref, program, server.timing, banks=4)
    assert compared >= 2


def test_duplicate_pass_with_writeback_runs_once(raw: RawHost) -> None:
    size = 512 * 512
    start = (np.arange(size) * 7 % 256).astype(np.uint8)
    for offset in range(0, size, 32768):
        raw.call(c.LoadBank(0, offset, start[offset : offset + 32768].tobytes()))
    profile = raw.call(c.Identify()).profile  # type: ignore[attr-defined]
    for command in increment_pass(profile):
        assert not isinstance(raw.call(command), c.ErrorReply)
    frame = raw.wire(c.TriggerPass(0))
    raw.write(frame + frame)  # a retry sent before the first attempt was answered ...
    first = raw.replies(1)  # fast timing answers both, faithful drops the held repeat
    raw.write(frame)  # ... and one after it
    again = raw.replies(1)
    assert 1 <= len(first) <= 2 and isinstance(first[0][1], c.PassReply)
    assert all(r == first[0] for r in first + again) and len(again) == 1
    expected = ((start.astype(np.int64) + 1) % 256).astype(np.uint8).tobytes()
    checksum = raw.call(c.BankChecksum(0))
    assert isinstance(checksum, c.ChecksumReply)
    got = b"".join(
        raw.call(c.ReadBank(0, offset, 32768)).data  # type: ignore[attr-defined]
        for offset in range(0, size, 32768)
    )
    assert got == expected


def test_garbage_and_damaged_frames_are_rejected_and_the_line_recovers(
    raw: RawHost, server: DeviceProcess
) -> None:
    before = raw.call(c.Status())
    assert isinstance(before, c.StatusReply)
    good = raw.wire(c.BankChecksum(1))
    flipped = bytearray(good)
    flipped[len(flipped) // 2] ^= 0x01  # one flipped bit: CRC mismatch
    bad_crc = bytearray(raw.wire(c.BankChecksum(1)))
    bad_crc[-2] = (bad_crc[-2] % 255) + 1  # last CRC byte changed (never to 0x00)
    raw.write(os.urandom(300).replace(b"\x00", b"\x01") + b"\x00" + bytes(flipped))
    raw.write(bytes(bad_crc) + b"\x00\x00\xff\xfe")
    assert raw.replies(0, timeout=0.2) == []  # nothing answers damaged frames
    reply = raw.call(c.BankChecksum(1))  # the next command is answered correctly
    assert reply == c.ChecksumReply(zlib.crc32(bytes(512 * 512)))  # bank 1 is reset
    after = raw.call(c.Status())
    assert isinstance(after, c.StatusReply) and after.errors >= before.errors + 3
    raw.close()
    with Link.open(server.port) as link:  # and a Link still works on that line
        assert link.bank_checksum(1) == zlib.crc32(bytes(512 * 512))


def test_device_refusal_is_a_typed_error_and_the_link_goes_on(link: Link) -> None:
    with pytest.raises(DeviceRejectedError) as info:
        link.send(c.ReadBank(200, 0, 1))
    assert info.value.code == c.ErrorCode.OUT_OF_RANGE
    assert link.status().errors >= 1


def test_video_output_shows_the_committed_frame(link: Link, server: DeviceProcess) -> None:
    assert link.profile is not None
    size = link.profile.width * link.profile.height
    rng = np.random.default_rng(5)
    link.load_bank(0, rng.integers(0, 256, size, dtype=np.uint8))
    ramp = np.arange(256, dtype=np.int16)
    link.load_lut(c.LutKind.INPUT, 0, 0, ramp)
    with VideoReader(server.video) as video:
        for level in (3, 200):
            table = (np.arange(8192) * level // 97 % 256).astype(np.uint8)
            for channel in range(3):
                link.send(output_lut(np.roll(table, channel), 0, channel))
            frame = link.commit()
            _displayed(link, server.timing, frame)
            deadline = time.monotonic() + 2.0
            while True:
                got = video.latest()
                if got is not None and got[0] >= frame:
                    break
                assert time.monotonic() < deadline, "video output not updated"
                time.sleep(0.002)
            assert np.array_equal(got[1], link.read_frame())


def test_reset_to_a_smaller_frame_reaches_link_and_video(link: Link, server: DeviceProcess) -> None:
    link.reset(64, 32)
    assert link.profile is not None and (link.profile.width, link.profile.height) == (64, 32)
    link.load_bank(2, np.full(64 * 32, 9, np.uint8))
    link.set_display(c.DisplayMode.BANKS, 0, (2, 2, 2))
    _displayed(link, server.timing, link.commit())
    assert np.array_equal(link.read_frame(), np.full((32, 64, 3), 9, np.uint8))
    with VideoReader(server.video) as video:
        deadline = time.monotonic() + 2.0
        while (got := video.latest()) is None or got[1].shape != (32, 64, 3):
            assert time.monotonic() < deadline
            time.sleep(0.005)
        assert (got[1] == 9).all()
    link.reset(512, 512)  # back to gmr270's size for the module's shared server (0 keeps 64x32)


@pytest.mark.parametrize("timing", ["fast", "faithful"])
def test_sigterm_removes_pty_and_video(timing: str) -> None:
    """Stopped while a host still holds the line open and a viewer the video."""
    proc = DeviceProcess.start(timing=timing, extra_args=("--size", "32x16"))
    try:
        port, name = proc.port, proc.video
        created = os.stat(port).st_ctime_ns
        with Link.open(port) as link, VideoReader(name) as video:
            assert link.profile is not None and link.profile.width == 32
            link.load_bank(0, bytes(range(256)) * 2)
            assert video.latest() is not None
            code = proc.stop()
            assert video.latest() is not None  # a viewer's mapping outlives the name
    finally:
        proc.stop()
    assert code == 0, proc.stderr_text()
    # the pty is gone (its number may already serve a newer pty of another program)
    assert not os.path.exists(port) or os.stat(port).st_ctime_ns != created
    with pytest.raises(VideoError):
        VideoReader(name)


def test_a_server_that_cannot_start_is_a_clear_error() -> None:
    with pytest.raises(DeviceStartError, match="did not start") as info:
        DeviceProcess.start(extra_args=("--size", "9999x9999"))
    assert "9999x9999 outside" in str(info.value)  # the server's own words


def test_device_cli_help() -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "devicesim", "serve", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and "--timing" in done.stdout
