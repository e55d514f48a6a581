"""``station render --dem FILE`` (and the console's ``--dem``): a DEM shown directly, its
scene built in memory as ``station scene build`` builds it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from station.apps.cli import main

DEM = Path(__file__).resolve().parents[2] / "data" / "dem" / "tiled_lzw_float32_utm.tif"
SUN = ["--sun-az", "135", "--sun-el", "30"]


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image)


def test_render_dem_is_scene_build_then_render(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    direct, built = tmp_path / "direct.png", tmp_path / "built.png"
    report = tmp_path / "direct.json"
    build = ["--coding", "linear3", "--view", "plan", "--z", "2"]
    assert main(["render", "--dem", str(DEM), *build, *SUN, "--out", str(direct),
                 "--report", str(report)]) == 0  # fmt: skip
    bundle = tmp_path / "hill.scene"
    assert main(["scene", "build", "--dem", str(DEM), *build, "--out", str(bundle)]) == 0
    assert main(["render", "--scene", str(bundle), *SUN, "--out", str(built)]) == 0
    capsys.readouterr()
    ours = _pixels(direct)
    assert ours.shape[:2] == (36, 40)
    np.testing.assert_array_equal(ours, _pixels(built))
    rep: dict[str, Any] = json.loads(report.read_text())
    assert rep["scene"] == str(DEM) and rep["plan"]["coding"] == "linear3"
    assert rep["error"]["rmse"] < 1.5


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--dem", str(DEM), "--scene", "sample:jacksboro"], "give --scene or --dem, not both"),
        (["--scene", "sample:jacksboro", "--eye", "0,0,900"], "--eye applies to a scene built"),
        (["--nodata", "0"], "--nodata applies to a scene built from --dem"),
        (["--dem", str(DEM.with_name("none.tif"))], "no such file"),
        (["--dem", str(DEM.with_name("base.asc")), "--cell-size", "0"], "--cell-size"),
    ],
)
def test_render_dem_refusals_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], says: str
) -> None:
    assert main(["render", *argv, *SUN, "--out", str(tmp_path / "k.png")]) == 2
    assert says in _err(capsys)
    assert not (tmp_path / "k.png").exists()


def test_a_damaged_dem_is_one_line_before_any_device(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "cut.tif"
    bad.write_bytes(DEM.read_bytes()[:400])
    assert main(["render", "--dem", str(bad), *SUN, "--out", str(tmp_path / "k.png")]) == 2
    assert _err(capsys).startswith(f"station render: error: DEM {str(bad)!r}: cannot read: ")


def test_a_dem_given_as_the_scene_points_at_dem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["render", "--scene", str(DEM), *SUN, "--out", str(tmp_path / "k.png")]) == 2
    assert f"give it as --dem {DEM}" in _err(capsys)


def test_console_dem_builds_the_scene_and_hands_it_over(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setenv("QT_QPA_PLATFORM", "offscreen")
    import station.console.app as app

    seen: dict[str, Any] = {}

    def run_console(options: Any, aspect: Any, scene: Any = None) -> int:
        seen.update(options=options, aspect=aspect, scene=scene)
        return 0

    monkeypatch.setattr(app, "run_console", run_console)
    shot = str(tmp_path / "c.png")
    assert main(["console", "--dem", str(DEM), "--coding", "pair88", *SUN,
                 "--screenshot", shot]) == 0  # fmt: skip
    options, scene = seen["options"], seen["scene"]
    assert options.scene is None  # a recording saves the built scene beside its script
    assert options.coding == "pair88" and scene.manifest()["orientation"] == "pair88"
    assert scene.shape == (36, 40) and scene.meta["provenance"]["source"] == str(DEM)
    argv = ["console", "--dem", str(DEM), "--scene", "sample:jacksboro", "--screenshot", shot]
    assert main(argv) == 2
    assert "not both" in _err(capsys)
    # the console's --size is its window's, not a build option: fine without --dem
    assert main(["console", *SUN, "--size", "900", "600", "--screenshot", shot]) == 0
    assert seen["options"].scene == "sample:jacksboro" and seen["options"].size == (900, 600)
    assert not (seen["aspect"].shadows or seen["aspect"].skylight)
    # the console starts with cast shadows and sky light as render does
    assert main(["console", *SUN, "--shadows", "--skylight", "--screenshot", shot]) == 0
    assert seen["aspect"].shadows and seen["aspect"].skylight
