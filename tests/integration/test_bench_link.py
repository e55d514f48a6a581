"""The link benchmark: it moves and checks what it claims to, and reports its own samples.

Speeds are not asserted (they are the benchmark's output); what is asserted is that every
figure comes from the samples the report holds, that a load or a picture the device got
wrong stops the benchmark instead of being timed, and that the table gives the verdicts.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np
import pytest

from station.apps.bench import link as bench_link
from station.apps.bench.cli import format_table
from station.apps.bench.harness import median, paired_ratio
from station.apps.bench.link import TARGETS, LinkBenchConfig, RawPty, run_link_bench
from station.errors import StationError
from tests.station.device_link import DeviceLink

pytestmark = pytest.mark.integration

TINY = LinkBenchConfig(
    raw_bytes=1 << 20, repeats=3, banks_per_repeat=1, lut_round_trips=20, commits=3
)


@pytest.fixture
def device_link() -> Iterator[DeviceLink]:
    link = DeviceLink("gmr270")
    try:
        yield link
    finally:
        link.close()


def test_the_raw_baseline_moves_every_byte() -> None:
    with RawPty(block=4096) as raw:
        # not a multiple of the block: the sink says "done" only when all bytes are in
        rates = [raw.measure(100_000 + 123), raw.measure(5)]
    assert all(r > 0 for r in rates)


def test_the_report_is_made_of_its_own_samples() -> None:
    link = run_link_bench(TINY)
    samples = link["samples"]
    raw, banks = samples["raw_pty_MBps"], samples["bank_load_MBps"]
    assert len(raw) == len(banks) == TINY.repeats
    assert link["raw_pty_MBps"] == median(raw) and link["bank_load_MBps"] == median(banks)
    assert link["bank_load_vs_raw"] == paired_ratio(banks, raw)  # per round, not of medians
    assert samples["lut_round_trips"] == TINY.lut_round_trips
    assert samples["commits"] == TINY.commits and samples["commits_faithful"] == 5
    assert link["lut_rtt_us_p99"] >= link["lut_rtt_us_median"] > 0
    assert link["commit_to_frame_ms_p99"] >= link["commit_to_frame_ms_median"] > 0
    targets = link["targets"]
    assert targets["bank_load_ok"] == (link["bank_load_vs_raw"] >= TARGETS["bank_load_vs_raw_min"])
    assert targets["lut_rtt_ok"] == (link["lut_rtt_us_median"] < TARGETS["lut_rtt_us_max"])
    assert link["config"]["repeats"] == TINY.repeats
    breakdown = link["rtt_breakdown_us"]
    stages = ("link_wrapper", "encode", "write", "line_and_device", "decode", "wakeup")
    assert all(breakdown[k] >= 0 for k in stages)
    assert breakdown["raw_pty_rtt"] > 0 and breakdown["device_handling"] > 0
    assert breakdown["total"] == link["lut_rtt_us_median"]
    moves = link["sun_move_ms"]
    assert moves["median"] > 0 and moves["round_trips"] >= 1
    assert targets["sun_move_ok"] == (moves["median"] <= TARGETS["sun_move_ms_median_max"])


def test_a_bank_that_does_not_read_back_stops_the_benchmark(
    device_link: DeviceLink, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_read = device_link.read_bank

    def spoiled(bank: int, offset: int = 0, length: int | None = None) -> bytes:
        data = bytearray(real_read(bank, offset, length))
        data[0] ^= 1
        return bytes(data)

    monkeypatch.setattr(device_link, "read_bank", spoiled)
    config = LinkBenchConfig(
        raw_bytes=1 << 16, repeats=1, banks_per_repeat=1, lut_round_trips=1, commits=1
    )
    with pytest.raises(StationError, match="bank 0 read back differs"):
        bench_link._throughputs(device_link, config)


class _StuckVideo:
    """A video output whose newest frame always shows an all-zero picture."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.picture = np.zeros((*shape, 3), np.uint8)

    def read(self) -> tuple[int, np.ndarray]:
        return 1 << 40, self.picture


def test_a_picture_without_the_committed_lut_stops_the_benchmark(device_link: DeviceLink) -> None:
    profile = device_link.profile
    assert profile is not None
    video = _StuckVideo((profile.height, profile.width))
    with pytest.raises(StationError, match="does not show the committed LUT"):
        bench_link._commit_to_frame(device_link, video, 1)  # type: ignore[arg-type]
    with pytest.raises(StationError, match="video output"):
        bench_link._commit_to_frame(device_link, None, 1)


def test_the_table_gives_each_figure_and_its_verdict() -> None:
    link = {
        "raw_pty_MBps": 300.0,
        "bank_load_MBps": 90.0,
        "bank_load_vs_raw": 0.3,
        "lut_rtt_us_median": 250.0,
        "lut_rtt_us_p99": 900.0,
        "commit_to_frame_ms_median": 1.25,
        "commit_to_frame_ms_p99": 3.5,
        "commit_to_frame_ms_median_faithful": 33.3,
        "targets": {**TARGETS, "bank_load_ok": False, "lut_rtt_ok": True},
    }
    table = format_table({"link": link, "frame": {"512": {"fast_ms": 1.5, "copy_ms": 0.5}}})
    rows = {re.split(r"\s{2,}", line.strip())[0]: line.rstrip() for line in table.splitlines()}
    bank = rows["bank load / raw (paired)"]
    assert "0.300" in bank and "target >= 0.35" in bank and bank.endswith("NO")
    assert rows["LUT round trip, median"].endswith("yes")
    assert "33.300" in rows["same, faithful timing"]
    frame_rows = [
        line.split() for line in table.splitlines() if line.startswith(("fast_ms", "copy_ms"))
    ]
    assert frame_rows == [["fast_ms", "1.500"], ["copy_ms", "0.500"]]
