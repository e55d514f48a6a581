"""The link through ``devicesim line`` (a pty proxy that damages bytes) to a real
``devicesim serve``: every transfer completes and not one wrong byte is accepted; other
hosts, a lost reply and a device restart are handled as issue 8 asks."""

from __future__ import annotations

import os
import signal
import threading
import time
import zlib
from collections.abc import Iterator

import numpy as np
import pytest

from protocol import commands as c
from station.errors import DeviceGoneError, SessionLostError, StationError
from station.transport.device_process import DeviceProcess, LineProcess
from station.transport.link import READER_IDLE, Link

from .conftest import RawHost
from .programs import increment_pass

pytestmark = pytest.mark.integration

SIZE = (128, 128)


@pytest.fixture(scope="module")
def device() -> Iterator[DeviceProcess]:
    with DeviceProcess.start(timing="fast", extra_args=("--size", "128x128")) as proc:
        yield proc


def _data(seed: int) -> bytes:
    n = SIZE[0] * SIZE[1]
    return np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()


@pytest.mark.parametrize(("flip", "drop", "dup"), [(1e-3, 0, 0), (3e-4, 3e-4, 3e-4)])
def test_transfers_over_a_noisy_line_are_exact(
    device: DeviceProcess, flip: float, drop: float, dup: float
) -> None:
    with LineProcess.start_line(device.port, flip=flip, drop=drop, dup=dup, seed=7) as line:
        with Link.open(line.port, timeout=20.0) as link:
            banks = [_data(b) for b in range(3)]
            for b, data in enumerate(banks):
                link.load_bank(b, data)  # verified by BANK_CHECKSUM
            assert [link.read_bank(b) for b in range(3)] == banks
            link.set_display(c.DisplayMode.BANKS, 0, (0, 1, 2))
            link.commit()
            want = np.stack([np.frombuffer(d, np.uint8) for d in banks], axis=-1)
            assert link.read_frame().tobytes() == want.tobytes()
            assert link.stats.retries + link.stats.resplits > 0  # the line really was bad
            assert link.stats.chunk_min < 16384  # and the chunks shrank for it
            assert not link.device_changed()
    with Link.open(device.port) as clean:  # what the device holds, over a clean line
        assert [clean.bank_checksum(b) for b in range(3)] == [zlib.crc32(d) for d in banks]


def test_a_resent_pass_after_another_host_identified_is_refused(device: DeviceProcess) -> None:
    start = _data(9)
    with LineProcess.start_line(device.port) as line:
        with Link.open(line.port, timeout=5.0) as a:
            a.load_bank(0, start)
            assert a.profile is not None
            a.send_many(increment_pass(a.profile)[:-1])
            a.commit()
            outcome: list[object] = []

            def run() -> None:
                try:
                    outcome.append(a.trigger_pass(0))
                except StationError as exc:
                    outcome.append(exc)

            os.kill(line.pid, signal.SIGUSR1)  # every reply to A is lost from now on
            time.sleep(0.1)
            worker = threading.Thread(target=run)
            worker.start()
            time.sleep(0.3)
            other = RawHost(device.port)
            try:
                other.write(other.wire(c.Identify()))  # a host that ignores the lock
                time.sleep(0.2)
            finally:
                other.close()
            os.kill(line.pid, signal.SIGUSR2)
            worker.join(20)
            assert len(outcome) == 1 and isinstance(outcome[0], SessionLostError)
    with Link.open(device.port) as check:
        got = np.frombuffer(check.read_bank(0), np.uint8)
    expected = (np.frombuffer(start, np.uint8).astype(np.int64) + 1) % 256
    np.testing.assert_array_equal(got, expected)  # the pass ran exactly once


def test_device_restart_then_reconnect() -> None:
    first = DeviceProcess.start(timing="fast", extra_args=("--size", "64x64"))
    try:
        link = Link.open(first.port, timeout=2.0)
        try:
            link.load_bank(0, bytes(range(256)) * 16)
            first.kill()
            with pytest.raises(DeviceGoneError):
                link.status()
            with pytest.raises(DeviceGoneError, match="reconnect"):
                link.status()
            with DeviceProcess.start(timing="fast", extra_args=("--size", "64x64")) as second:
                link.reconnect(second.port)
                assert link.url == second.port
                assert link.read_bank(0) == bytes(64 * 64)  # a new device: nothing loaded
                assert not link.device_changed()
        finally:
            link.close()
    finally:
        first.stop()


def test_another_hosts_reset_is_seen(device: DeviceProcess) -> None:
    with Link.open(device.port, timeout=5.0) as link:
        link.load_bank(2, _data(3))
        assert not link.device_changed()
        time.sleep(2 * READER_IDLE)  # our reader has stopped: the other host reads its replies
        other = RawHost(device.port)
        try:
            other.call(c.Identify())
            other.call(c.Reset())
        finally:
            other.close()
        assert link.device_changed()
        assert not link.device_changed()
        assert link.bank_checksum(2) == zlib.crc32(bytes(SIZE[0] * SIZE[1]))


def test_fault_bench_cases_report_every_figure() -> None:
    from station.apps.bench.faults import FaultCase, load_case, two_stations_case

    noisy = load_case("small", flip=1e-3, size=(64, 64))
    busy = two_stations_case()
    for case in (noisy, busy):
        assert isinstance(case, FaultCase) and case.completed, case.note
        assert set(case.to_json()) == {
            "name",
            "completed",
            "seconds",
            "MBps",
            "retries",
            "chunk_min",
            "corrupted_accepted",
            "executions_per_pass",
            "device_peak_rss_MB",
            "note",
        }
        assert case.device_peak_rss_MB is not None and case.device_peak_rss_MB > 0
    assert noisy.corrupted_accepted == 0 and noisy.MBps is not None and noisy.MBps > 0
    assert "port busy" in busy.note
