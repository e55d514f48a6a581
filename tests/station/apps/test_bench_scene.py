"""The scene and physics benchmarks: their reports' structure and that the figures are sane.

The benchmarks run at their smallest settings here; the figures they measure are checked
against the bounds the project knows (DESIGN section 6, the sun's documented accuracy, the
photo tests), so a regression in what they measure, or in how, fails here.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import pytest

from station.apps.bench import physics as bench_physics
from station.apps.bench import scene as bench_scene

BANKS = {
    "paper44": ["orient", "depth"],
    "palette": ["orient", "depth"],
    "linear3": ["nx", "ny", "nz", "depth"],
    "pair88": ["n_hi", "n_lo", "depth"],
}


def _positive(value: Any) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0.0


def _parser(add_parser: Any) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="station bench")
    add_parser(parser.add_subparsers(dest="bench_command", required=True))
    return parser


@pytest.fixture(scope="module")
def scene_report() -> dict[str, Any]:
    return bench_scene.run(True, 96, repeats=2, error_repeats=1, shade_repeats=1, startup_repeats=1)


@pytest.fixture(scope="module")
def physics_report() -> dict[str, Any]:
    return bench_physics.run(
        True,
        sun_calls=200,
        sun_repeats=3,
        latitudes=5,
        instants=40,
        frames=3,
        photo_cases=("known_sun",),
    )


def test_scene_report_times_every_stage_against_the_baselines(scene_report: dict[str, Any]) -> None:
    r = scene_report
    json.dumps(r, allow_nan=False)  # plain JSON, no NaN or infinity anywhere
    assert (r["benchmark"], r["size"], r["repeats"], r["quick"]) == ("scene", 96, 2, True)
    base = r["baseline"]
    assert _positive(base["copyto_ms"]) and _positive(base["uniform_filter3_ms"])
    assert base["bytes"] == 96 * 96 * 8 and base["samples"] == 2 * 2 * len(BANKS)
    assert list(r["build"]) == list(BANKS)
    for coding, b in r["build"].items():
        assert list(b["stages_ms"]) == list(bench_scene.STAGES)  # the build's own stages
        assert all(_positive(v) for v in b["stages_ms"].values())
        assert _positive(b["total_ms"]) and b["total_ms"] >= max(b["stages_ms"].values())
        # Medians of per-build ratios: the copy is the cheaper baseline, so the larger ratio.
        assert _positive(b["vs_uniform_filter3"]) and b["vs_copyto"] > b["vs_uniform_filter3"]
        assert set(b["stages_vs_copyto"]) == set(bench_scene.STAGES)
        assert all(_positive(v) for v in b["stages_vs_copyto"].values())
        assert sum(b["stages_vs_copyto"].values()) == pytest.approx(b["vs_copyto"], rel=0.5)
        assert b["banks"] == BANKS[coding]


def test_scene_error_table_is_within_the_known_bounds(scene_report: dict[str, Any]) -> None:
    e = scene_report["errors"]
    assert e["source"] == "sample:jacksboro" and e["shape"] == [344, 403]
    rows = e["codings"]
    assert list(rows) == list(BANKS)
    for row in rows.values():
        assert _positive(row["build_ms"]) and row["pixels"] > 100_000
        assert 0.0 < row["shade_rms_dn"] <= row["shade_max_dn"] < 20.0
    assert 2.0 < rows["paper44"]["shade_rms_dn"] < 6.0  # the paper's coding, about 4 DN
    ratio = e["palette_vs_paper44"]
    assert ratio["rms_ratio"] <= 0.75 and ratio["max_ratio"] <= 1.0
    assert rows["linear3"]["shade_rms_dn"] < 0.6 and rows["linear3"]["shade_max_dn"] < 2.0
    assert rows["pair88"]["shade_rms_dn"] < 0.4 and rows["pair88"]["shade_max_dn"] < 1.0


def test_scene_table_names_every_coding(scene_report: dict[str, Any]) -> None:
    text = bench_scene.format_table(scene_report)
    assert "96x96" in text and "palette / paper44" in text
    for coding in BANKS:
        rows = [line for line in text.splitlines() if line.split()[:1] == [coding]]
        assert len(rows) >= 2  # its build row and its error row


def test_scene_cli_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = _parser(bench_scene.add_parser)
    out = tmp_path / "sub" / "scene.json"
    args = parser.parse_args(
        ["scene", "--size", "48", "--repeats", "1", "--skip-errors", "--json", str(out)]
        + ["--skip-shade", "--skip-startup"]  # both are checked on the fixture's report
    )
    assert args.func(args) == 0
    report = json.loads(out.read_text())
    assert report["size"] == 48 and "errors" not in report and set(report["build"]) == set(BANKS)
    assert "shade" not in report and "startup_s" not in report
    for b in report["build"].values():  # one build each: its stages add up to its total
        assert sum(b["stages_ms"].values()) == pytest.approx(b["total_ms"], rel=1e-6)
    assert "48x48" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        parser.parse_args(["scene", "--size", "2"])
    with pytest.raises(ValueError, match="unknown codings"):
        bench_scene.run(True, 16, codings=("nope",))


def test_sun_cost_and_accuracy_against_spa(physics_report: dict[str, Any]) -> None:
    s = physics_report["sun"]
    json.dumps(physics_report, allow_nan=False)
    assert _positive(s["sun_position_us"]) and _positive(s["python_baseline_us"])
    assert s["sun_position_us"] < 1000.0  # a scalar call: tens of microseconds at most
    assert _positive(s["vs_python_baseline"])
    assert s["pvlib"] is not None  # a test dependency
    assert _positive(s["spa_us_per_call"]) and _positive(s["spa_us_per_point_vectorised"])
    assert s["vs_spa"] == pytest.approx(s["sun_position_us"] / s["spa_us_per_call"])
    assert s["vs_spa_vectorised"] == pytest.approx(
        s["sun_position_us"] / s["spa_us_per_point_vectorised"]
    )
    acc = s["accuracy"]
    assert acc["points"] > 50 and acc["latitudes"] == 5 and acc["instants_per_latitude"] == 40
    assert 0.0 < acc["angle_rms_deg"] <= acc["angle_max_deg"] < 0.02  # sun.py: within 0.01
    assert acc["angle_rms_deg"] < 0.01 and acc["elevation_max_deg"] < 0.02


def test_sun_bench_reports_null_without_pvlib(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_physics, "_import_pvlib", lambda: None)
    s = bench_physics.bench_sun(True, calls=20)
    assert _positive(s["sun_position_us"])
    for key in (
        "pvlib",
        "spa_us_per_call",
        "spa_us_per_point_vectorised",
        "vs_spa",
        "vs_spa_vectorised",
        "accuracy",
    ):
        assert s[key] is None
    text = bench_physics.format_table(
        {
            "sun": s,
            "reference": {
                "source": "x",
                "shape": [1, 1],
                "frames": 1,
                "copyto_ms": 1.0,
                "cases": {},
            },
        }
    )
    assert "not installed" in text and "n/a" in text


def test_reference_renderer_against_float32(physics_report: dict[str, Any]) -> None:
    r = physics_report["reference"]
    assert r["shape"] == [344, 403] and set(r["cases"]) == {"clear", "haze"}
    for case in r["cases"].values():
        assert _positive(case["reference_ms"]) and _positive(case["float32_ms"])
        assert _positive(case["vs_float32"]) and _positive(case["vs_copyto"])
        assert case["vs_copyto"] > case["vs_float32"]  # a copy is cheaper than a frame
        assert case["float32_max_diff_dn"] < 0.01  # the baseline renders the same frame


def test_photo_registration_and_deshading_errors(physics_report: dict[str, Any]) -> None:
    p = physics_report["photo"]
    assert list(p["cases"]) == ["known_sun"]
    c = p["cases"]["known_sun"]
    assert _positive(c["run_ms"]) and _positive(c["vs_copyto"])
    assert not c["sun_estimated"] and c["sun_error_deg"] == pytest.approx(0.0, abs=1e-6)
    assert c["shift_error_px"] < 0.5 and c["rotation_error_deg"] < 0.2
    assert c["scale_error"] < 0.005
    assert 0.0 < c["albedo_rel_error_median"] < 0.05
    assert c["albedo_rel_error_median"] <= c["albedo_rel_error_p95"] < 0.2
    assert 0.5 < c["albedo_cells_fraction"] < 1.0
    text = bench_physics.format_table(physics_report)
    assert "known_sun" in text and "SPA" in text


def test_physics_cli_writes_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real_run = bench_physics.run
    seen: list[tuple[bool, tuple[str, ...]]] = []

    def small_run(quick: bool, *, photo_cases: tuple[str, ...]) -> dict[str, Any]:
        seen.append((quick, tuple(photo_cases)))  # the CLI's settings, at the test's size
        return real_run(
            quick,
            sun_calls=50,
            sun_repeats=2,
            latitudes=2,
            instants=10,
            frames=1,
            photo_cases=photo_cases,
        )

    monkeypatch.setattr(bench_physics, "run", small_run)
    parser = _parser(bench_physics.add_parser)
    out = tmp_path / "physics.json"
    args = parser.parse_args(["physics", "--quick", "--skip-photo", "--json", str(out)])
    assert args.func(args) == 0
    report = json.loads(out.read_text())
    assert seen == [(True, ())]
    assert report["quick"] is True and report["photo"] is None
    assert report["sun"]["calls"] == 50 and report["sun"]["accuracy"]["latitudes"] == 2
    assert "reference renderer" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown photo cases"):
        bench_physics.bench_photo(("nope",))


def test_scene_report_has_the_shade_baselines_and_startup(scene_report: dict[str, Any]) -> None:
    """``shade``: station, gdaldem (when installed) and NumPy, time and peak memory, the
    pictures compared; ``startup_s``: one figure per quick command."""
    sh = scene_report["shade"]
    assert _positive(sh["station_s"]) and _positive(sh["numpy_s"])
    assert _positive(sh["station_MB"]) and sh["size"] == 96
    if sh["gdaldem"] is not None:
        assert _positive(sh["gdaldem_s"]) and _positive(sh["gdaldem_MB"])
        v = sh["vs_gdaldem"]
        assert v["max_difference_after_rounding"] <= 1.0 and v["r"] > 0.9999
        assert v["pixels_differing_after_rounding"] <= 96 * 96 // 1000
    startup = scene_report["startup_s"]
    assert set(startup) == set(bench_scene.STARTUP)
    assert all(_positive(v) for v in startup.values())
    text = bench_scene.format_table(scene_report)
    assert "station shade" in text and "start-up" in text
