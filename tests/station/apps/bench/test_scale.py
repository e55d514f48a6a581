"""``station bench scale --quick``: the report has every figure per size, the exponents and
the targets (run once); the exponent fit on exact power laws."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from station.apps.bench.scale import QUICK_SIZES, fit_exponent
from station.apps.cli import main


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("scale")
    # paper44 keeps the run short whatever the palette fit costs; the default is palette
    code = main(
        [
            "bench",
            "scale",
            "--quick",
            "--coding",
            "paper44",
            "--json",
            str(out / "s.json"),
            "--png",
            str(out / "s.png"),
        ]
    )
    data: dict[str, Any] = json.loads((out / "s.json").read_text())
    data["exit"] = code
    data["png"] = (out / "s.png").read_bytes()
    return data


def test_every_size_has_every_figure(report: dict[str, Any]) -> None:
    assert report["exit"] == 0
    rows = report["sizes"]
    assert [r["n"] for r in rows] == list(QUICK_SIZES)
    for r in rows:
        assert set(r["frame_ms"]) == {"threads_1", "threads_2"}
        assert all(v > 0 for v in r["frame_ms"].values()) and r["copy_ms"] > 0
        stages = {"read_dem", "orientation", "view", "coding_fit", "coding_encode"}
        assert stages | {"depth_coding"} <= set(r["build_ms"])
        assert sum(r["build_ms"].values()) <= r["build_total_ms"] * 1.01
        assert r["perspective_ms"] > 0 and r["load_ms"] > 0
        assert 0.0 < r["perspective_sky_fraction"] < 1.0
        assert set(r["peak_rss_MB"]) == {"build", "load", "perspective", "device"}
        assert all(v > 0 for v in r["peak_rss_MB"].values())
        # the DEM and its normals are in memory during the view: at least 4 float64 grids
        assert r["over_base_MB"]["perspective"] * 2**20 >= 4 * r["dem_bytes"]
    assert rows[0]["peak_reset"] in (True, False)


def test_exponents_and_targets(report: dict[str, Any]) -> None:
    exps = report["exponents"]
    for key in ("frame_ms.threads_1", "copy_ms", "build_total_ms", "perspective_ms", "load_ms"):
        assert exps[key] is not None and math.isfinite(exps[key]), key
    targets = report["targets"]
    assert targets["size"] == 4096
    # no 4096^2 in a quick run: measured nothing, claimed nothing
    for key in ("perspective_ms", "palette_build_ms", "memory_over_dem"):
        assert targets[key]["seen"] is None and targets[key]["ok"] is None
    assert report["png"][:8] == b"\x89PNG\r\n\x1a\n" and len(report["png"]) > 20_000


def test_fit_exponent_recovers_a_power_law() -> None:
    pixels = [256.0**2, 512.0**2, 1024.0**2]
    assert fit_exponent(pixels, [3.0 * p**1.5 for p in pixels]) == pytest.approx(1.5)
    assert fit_exponent(pixels, [7.0, 7.0, 7.0]) == pytest.approx(0.0)
    assert fit_exponent(pixels, [None, 2.0, float("nan")]) is None
    assert fit_exponent([4.0, 4.0], [1.0, 2.0]) is None


def test_a_bad_size_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "scale", "--sizes", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) <= 2 and "3..4096" in err[-1]


def test_the_table_names_the_targets(report: dict[str, Any]) -> None:
    from station.apps.bench.scale import format_table

    text = format_table({k: v for k, v in report.items() if k not in ("exit", "png")})
    assert "targets at 4096^2" in text and "not measured" in text
    assert "perspective_ms" in text and "exponent" in text


def test_the_png_is_written_where_asked(tmp_path: Path, report: dict[str, Any]) -> None:
    from station.apps.bench.scale import plot

    data = {k: v for k, v in report.items() if k not in ("exit", "png")}
    plot(data, tmp_path / "sub" / "p.png")
    assert (tmp_path / "sub" / "p.png").stat().st_size > 20_000
