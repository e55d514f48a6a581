"""The benchmark harness: turns, medians, paired ratios, the table and the JSON writer."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from station.apps import BLAS_THREADS_VARIABLE
from station.apps.bench import harness
from station.apps.cli import build_parser


def test_cases_take_turns_after_one_warm_up_each() -> None:
    calls: list[str] = []
    values = {"a": iter([0.0, 1.0, 2.0]), "b": iter([0.0, 10.0, 20.0])}

    def case(name: str) -> Callable[[], float]:
        def run() -> float:
            calls.append(name)
            return next(values[name])

        return run

    samples = harness.take_turns({"a": case("a"), "b": case("b")}, 2)
    assert calls == ["a", "b", "a", "b", "a", "b"]
    assert samples == {"a": [1.0, 2.0], "b": [10.0, 20.0]}  # the warm-up is not a sample
    calls.clear()
    values = {"a": iter([5.0]), "b": iter([6.0])}
    assert harness.take_turns({"a": case("a"), "b": case("b")}, 1, warmup=False) == {
        "a": [5.0],
        "b": [6.0],
    }
    with pytest.raises(ValueError, match="at least 1"):
        harness.take_turns({"a": case("a")}, 0)


def test_timed_calls_once_and_gives_milliseconds() -> None:
    calls: list[int] = []
    case = harness.timed(lambda: calls.append(1))
    assert isinstance(case(), float) and calls == [1]


def test_a_paired_ratio_is_the_median_of_the_rounds_ratios() -> None:
    # Round 2 is slow for both (load on the machine): its ratio is still 0.5.
    subject, baseline = [1.0, 10.0, 4.0], [1.0, 20.0, 1.0]
    assert harness.paired_ratio(subject, baseline) == 1.0  # ratios 1, 0.5, 4
    assert harness.median(subject) / harness.median(baseline) == 4.0  # not what is reported
    with pytest.raises(ValueError):
        harness.paired_ratio([1.0], [1.0, 2.0])
    with pytest.raises(ValueError):
        harness.paired_ratio([], [])


def test_percentile_interpolates_as_numpy() -> None:
    values = list(np.random.default_rng(0).exponential(3.0, 101))
    for q in (0, 1, 50, 99, 99.9, 100):
        assert harness.percentile(values, q) == pytest.approx(np.percentile(values, q))
    assert harness.percentile([7.0], 99) == 7.0
    with pytest.raises(ValueError):
        harness.percentile([], 50)


def test_cells_say_what_a_number_is() -> None:
    assert [
        harness.cell(v) for v in (None, True, False, 12, 12345, 3.14159, 1234.56, 2000.0, "1.5%")
    ] == ["n/a", "yes", "NO", "12", "12,345", "3.142", "1,234.6", "2,000", "1.5%"]


def test_a_plain_table_aligns_its_columns() -> None:
    text = harness.table(
        ["name", "ms"], [["copy", 1.5], ["reference frame", 123.456]], title="timings"
    )
    assert text.splitlines() == [
        "timings",
        "  name                ms",
        "  copy             1.500",
        "  reference frame  123.5",
    ]
    with pytest.raises(ValueError, match="2 columns"):
        harness.table(["a", "b"], [[1]])


def test_a_markdown_table() -> None:
    assert harness.table(["a", "b"], [[1, None]], markdown=True).splitlines() == [
        "| a | b |",
        "|---|---|",
        "| 1 | n/a |",
    ]


def test_json_reports_are_written_whole(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "report.json"
    harness.write_json({"ratio": 0.5, "where": tmp_path}, path)  # paths become strings
    assert json.loads(path.read_text()) == {"ratio": 0.5, "where": str(tmp_path)}

    class Unprintable:
        def __str__(self) -> str:
            raise RuntimeError("no")

    with pytest.raises(RuntimeError):
        harness.write_json({"bad": Unprintable()}, path)
    assert json.loads(path.read_text())["ratio"] == 0.5  # the old report is intact
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]
    harness.write_json({"x": 1}, None)  # no --json: nothing is written


def test_the_environment_says_how_blas_was_pinned() -> None:
    env = harness.environment()
    assert env[BLAS_THREADS_VARIABLE] == "1"  # set by station.apps for every program
    assert isinstance(env["blas_pinned"], bool) and env["cpus"] >= 1


def test_the_report_is_a_station_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    args = parser.parse_args(["report", "--quick", "--json", "out.json"])
    assert args.quick and args.json == Path("out.json") and callable(args.func)
    with pytest.raises(SystemExit):
        parser.parse_args(["--help"])
    assert "report" in capsys.readouterr().out


def test_a_table_aligns_as_asked() -> None:
    assert harness.table(
        ["a", "unit"], [["x", "MB/s"], ["yy", "us"]], align="ll", indent=0
    ).splitlines() == ["a   unit", "x   MB/s", "yy  us"]
    with pytest.raises(ValueError, match="align"):
        harness.table(["a", "b"], [], align="l")
