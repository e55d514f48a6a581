"""The server's video clock: 30 Hz vertical blanks in faithful timing; in fast timing a
blank only when a command or a change waiting to be shown needs one."""

from __future__ import annotations

import time

import numpy as np
import pytest

from protocol import commands as c
from station.transport.device_process import DeviceProcess
from station.transport.link import Link
from station.transport.video import VideoReader

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("timing", ["faithful", "fast"])
def test_frame_counter_follows_the_timing(timing: str) -> None:
    with DeviceProcess.start(timing=timing, extra_args=("--size", "16x16")) as proc:
        with Link.open(proc.port) as link:
            first = link.status().frame
            start = time.monotonic()
            time.sleep(0.6)
            elapsed = time.monotonic() - start
            frames = link.status().frame - first
            if timing == "fast":  # blanks only when a command needs one
                assert frames == 0
                assert link.commit() == first + 1
            else:  # 30 per second, on a schedule (a busy machine may drop a few)
                assert 0.5 * 30 * elapsed <= frames <= 30 * elapsed + 2


@pytest.mark.parametrize("timing", ["faithful", "fast"])
def test_bank_loads_reach_the_video_output_at_a_tick(timing: str) -> None:
    """A LOAD_BANK into a displayed bank, with no COMMIT after it: the clock's next tick
    shows it (in fast timing too, where no command asks for a blank), under a frame number
    that names that picture on every path (video, READ_FRAME, STATUS)."""
    with DeviceProcess.start(timing=timing, extra_args=("--size", "16x16")) as proc:
        with Link.open(proc.port) as link, VideoReader(proc.video) as video:
            link.set_display(c.DisplayMode.BANKS, 0, (1, 1, 1))
            link.commit()
            link.load_bank(1, np.full(16 * 16, 77, np.uint8))
            deadline = time.monotonic() + 5.0
            while (got := video.latest()) is None or not (got[1] == 77).all():
                assert time.monotonic() < deadline, "the bank load never reached the video"
                time.sleep(0.005)
            number, rgb = got
            assert np.array_equal(link.read_frame(), rgb)  # nothing changed since
            status = link.status()
            if timing == "fast":  # no blank since the one that showed it
                assert status.frame == number
            else:  # the clock went on, showing the same picture
                assert status.frame >= number
