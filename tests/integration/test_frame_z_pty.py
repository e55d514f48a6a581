"""READ_FRAME_Z over a real pty to ``devicesim serve``, in both timings: the frame read
compressed is the frame read plain, in fewer bytes on the line."""

from __future__ import annotations

import time

import numpy as np
import pytest

from protocol import commands as c
from station.transport.link import Link

pytestmark = pytest.mark.integration


def test_compressed_read_over_a_pty_equals_the_plain_read(link: Link) -> None:
    link.reset(256, 128)
    y, x = np.mgrid[0:128, 0:256]
    banks = [
        (x // 32 * 30).astype(np.uint8),
        (y // 16 * 20).astype(np.uint8),
        ((x // 16 + y // 16) % 2 * 255).astype(np.uint8),
    ]  # flat areas, as pictures have
    for i, bank in enumerate(banks):
        link.load_bank(i, bank)
    link.set_display(c.DisplayMode.BANKS, banks=(0, 1, 2))
    shown = link.commit()
    deadline = time.monotonic() + 2.0
    while link.status().frame < shown:  # faithful timing: wait for the blank
        assert time.monotonic() < deadline, "the video clock does not run"
        time.sleep(0.005)
    before = link.stats.bytes_received
    plain = link.read_frame(compressed=False)
    plain_bytes = link.stats.bytes_received - before
    before = link.stats.bytes_received
    got = link.read_frame()
    z_bytes = link.stats.bytes_received - before
    np.testing.assert_array_equal(plain, np.stack(banks, axis=-1))
    np.testing.assert_array_equal(got, plain)
    assert z_bytes < plain_bytes / 10
