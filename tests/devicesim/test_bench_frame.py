"""The frame benchmark runs, measures every figure, and writes its JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from devicesim import bench_frame


def test_run_reports_every_figure() -> None:
    results = bench_frame.run([16, 24], quick=True)
    assert set(results["frame"]) == {"16", "24"}
    for figures in results["frame"].values():
        for column in bench_frame.COLUMNS:
            assert figures[column] > 0, column
        assert figures["cached_ms"] < figures["staged_ms"]


def test_main_prints_a_table_and_writes_json(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "frame.json"
    assert bench_frame.main(["--sizes", "8", "--quick", "--json", str(out)]) == 0
    assert "fast_ms" in capsys.readouterr().out
    assert set(json.loads(out.read_text())["frame"]["8"]) >= set(bench_frame.COLUMNS)
