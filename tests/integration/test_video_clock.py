"""The server's video clock: 30 Hz vertical blanks in faithful timing, none in fast."""

from __future__ import annotations

import time

import pytest

from station.transport.device_process import DeviceProcess
from station.transport.link import Link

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
