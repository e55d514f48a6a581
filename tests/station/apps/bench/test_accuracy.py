"""``station bench accuracy --quick``: the report's structure, and that its figures are sane.

The benchmark runs once, through the real pty device, at its CI size; its errors are held to
the accuracy targets the project knows (DESIGN section 6: the paper's 4+4 coding about 4-5 DN
RMS with max about 12, the component banks within 0.6 DN RMS and max 2), the naive update to
more bytes than the incremental one, and the PNG must exist. No timing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import pytest

from station.apps.bench import accuracy

# (rmse, max) in DN per coding on the Jacksboro scene; "-" is case 2 (no orientation bank)
BOUNDS = {"paper44": (5.0, 12.5), "palette": (3.75, 12.5), "linear3": (0.6, 2.0), "-": (0.6, 2.0)}


def _no_constant(name: str) -> float:
    raise AssertionError(f"the JSON holds {name}")


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _check_shadow_row(r: dict[str, Any]) -> None:
    """A shadow case's row: its wrong-side share, the error beside the same sun without the
    shadows, and the sun moves within a sector (no bank) apart from those into a new one."""
    assert r["sun"] == list(accuracy.LOW_SUN) and r["load_banks"] >= 2  # orientation, horizon
    assert any(b.startswith("horizon") for b in r["plan"]["scene_banks"]), r["plan"]
    share = r["shadow"]["wrong_side_share"]
    assert _finite(share) and 0.0 <= share <= 0.05, r["shadow"]
    plain = r["error_plain"]["rmse"]
    rmse, _ = BOUNDS[r["coding"]]
    assert 0.2 <= plain <= 1.25 * rmse, r  # at a low sun the 4+4 coding is a little worse
    # the shadows' edges add wrong-side pixels, their dark areas hide coding error: the
    # error stays close to the same sun's without them
    assert r["error"]["rmse"] <= plain + 3.0, r
    within, across = r["sun_sectors"]["within"], r["sun_sectors"]["across"]
    assert within is not None and within["banks"] == 0 and within["moves"] >= 1, r
    assert across is not None and across["banks"] >= 1, r  # the quick moves leave the sector


def test_quick_run_reports_every_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="station bench")
    accuracy.add_parser(parser.add_subparsers(dest="bench_command", required=True))
    out_json, out_png = tmp_path / "accuracy.json", tmp_path / "accuracy.png"
    args = parser.parse_args(
        ["accuracy", "--quick", "--json", str(out_json), "--png", str(out_png)]
    )
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "Pareto front" in printed and "naive" in printed

    report = json.loads(out_json.read_text(), parse_constant=_no_constant)
    rows = report["rows"]
    want = {(c.key, coding, m) for c, coding, m in accuracy._configurations(accuracy.QUICK)}
    assert {(r["case"], r["coding"], r["method"]) for r in rows} == want
    for r in rows:
        assert {"case", "coding", "method", "profile", "size", "error"} <= set(r)
        assert set(r["update_ms"]) == set(r["update_bytes"]) == {"sun", "haze"}
        if not r["ok"]:
            assert r["note"], r  # a configuration that was not built says why
            continue
        err = r["error"]
        assert set(err) == {"rmse", "p99", "max", "share_gt1"}
        assert all(_finite(v) for v in err.values()), r
        rmse, mx = BOUNDS[r["coding"]]
        if not r["shadows"]:
            assert 0.2 <= err["rmse"] <= rmse and err["max"] <= mx, r
        assert 0.0 <= err["share_gt1"] <= 1.0
        assert _finite(r["update_ms"]["sun"]) and r["update_bytes"]["sun"] >= 0
        hazy = r["case"] not in ("illum", "shadow-mono")
        assert (r["update_bytes"]["haze"] is not None) == hazy, r
        assert r["load_bytes"] > 0
        if r["shadows"]:
            _check_shadow_row(r)
        else:
            assert r["update_wire"]["sun"]["banks"] == 0
            assert "shadow" not in r
        if "update_frames" in r:  # faithful timing: an update takes whole video frames
            assert r["update_frames"]["load"] >= 1
    assert not {r["case"] for r in rows if r["ok"]} ^ {c.key for c in accuracy.QUICK.cases}

    names = {b["name"] for b in report["baselines"]}
    assert names == {"float64 reference", "float32 NumPy", "matplotlib LightSource.shade"}
    for b in report["baselines"]:
        assert _finite(b["ms"]) and b["ms"] > 0
        if b["name"] == "matplotlib LightSource.shade":
            assert b["error"]["rmse"] > 1.0  # it stretches the shading to 0..1
        else:
            assert b["error"]["rmse"] <= 0.35 and b["error"]["max"] <= 1.0, b

    assert report["naive"]
    for n in report["naive"]:
        assert n["naive_bytes"] > n["incremental_bytes"], n
        assert n["naive_bytes"] > 100_000  # every bank again

    skips = {k["check"]: k for k in report["skips"]}
    for name in (
        "no depth bank or haze pass without haze",
        "no albedo bank with a constant albedo",
        "one channel when monochrome",
        "no orientation bank without shading (case 2)",
        "no bank reloaded by a sun move or haze change",
        "no horizon bank without shadows or sky light",
        "a sun move into another sector loads one bank",
    ):
        assert skips[name]["ok"] and skips[name]["configurations"] > 0, skips[name]
    assert set(report["pareto"]) == {c.key for c in accuracy.QUICK.cases}
    assert all(report["pareto"].values())
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
