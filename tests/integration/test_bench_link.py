"""The link benchmark runs end to end and reports sane, self-consistent figures."""

from __future__ import annotations

import pytest

from station.apps.bench.cli import format_table
from station.apps.bench.link import LinkBenchConfig, raw_pty_MBps, run_link_bench

pytestmark = pytest.mark.integration

TINY = LinkBenchConfig(raw_bytes=1 << 20, repeats=2, banks_per_repeat=1, lut_round_trips=20,
                       commits=3)


def test_raw_pty_baseline_moves_bytes() -> None:
    rates = raw_pty_MBps(1 << 20, 2)
    assert len(rates) == 2 and all(r > 0 for r in rates)


def test_link_bench_reports_every_figure() -> None:
    link = run_link_bench(TINY)
    for key in ("raw_pty_MBps", "bank_load_MBps", "lut_rtt_us_median", "lut_rtt_us_p99",
                "commit_to_frame_ms_median"):
        assert link[key] > 0, key
    assert link["lut_rtt_us_p99"] >= link["lut_rtt_us_median"]
    assert link["bank_load_vs_raw"] == pytest.approx(
        link["bank_load_MBps"] / link["raw_pty_MBps"])
    assert link["targets"]["bank_load_ok"] == (link["bank_load_vs_raw"] >= 0.35)
    table = format_table({"link": link, "frame": {"512": {"fast_ms": 1.5, "copy_ms": 0.5}}})
    assert "bank load / raw" in table and "fast_ms" in table and "512" in table
