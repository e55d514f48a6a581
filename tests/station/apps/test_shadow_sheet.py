"""The shadow sheet and ``scene build --horizon``: a low sun without and with cast shadows
and sky light, rendered through a real device, each frame measured against its reference."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from station.apps.cli import main
from station.apps.figures import render_shadow_sheet
from station.scene.bundle import SceneBundle
from station.sessions.api import Session

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def horizon_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("scene") / "ridges.scene"
    assert (
        main(["scene", "build", "--dem", "synthetic:48x40:3", "--horizon", "--out", str(out)]) == 0
    )
    return out


def test_scene_build_horizon_writes_the_banks(horizon_scene: Path) -> None:
    bundle = SceneBundle.load(horizon_scene)
    assert bundle.meta["horizon"]["sectors"] == 64
    assert {"horizon_00", "horizon_63", "skyview"} <= set(bundle.banks)
    assert bundle.attributes.elevation is not None


def test_scene_info_names_the_sector_banks_once_and_each_one_s_quantisation(
    horizon_scene: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["scene", "info", str(horizon_scene)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "banks orient, depth, horizon_00..63, skyview" in lines[0]
    sector = next(line for line in lines if "bank horizon_01 " in line)
    assert "azimuth 5.62 +- 2.81 deg" in sector and "uniform" in sector
    assert any("bank skyview" in line and "sky-view factor" in line for line in lines)


def test_scene_build_horizon_builds_a_perspective_view_to_render(tmp_path: Path) -> None:
    args = ["scene", "build", "--dem", "synthetic:48x40:3", "--view", "perspective"]
    out = tmp_path / "p.scene"
    assert main([*args, "--size", "32x24", "--horizon", "--out", str(out)]) == 0
    assert SceneBundle.load(out).meta["horizon"]["dem_shape"] == [40, 48]
    png, rep = tmp_path / "p.png", tmp_path / "p.json"
    sun = ["--sun-az", "300", "--sun-el", "10", "--shadows", "--skylight"]
    assert main(["render", "--scene", str(out), *sun, "--out", str(png), "--report", str(rep)]) == 0
    assert 0.0 <= json.loads(rep.read_text())["shadow"]["wrong_side_share"] < 0.05


def test_the_shadow_sheet_shows_each_sun_without_and_with_shadows(
    horizon_scene: Path, tmp_path: Path
) -> None:
    with Session.open(None) as session:
        record = render_shadow_sheet(
            session, tmp_path, scene_spec=str(horizon_scene), suns=((300.0, 10.0),)
        )
    plain, lit = record["frames"]
    assert (plain["shadows"], lit["shadows"], lit["skylight"]) == (False, True, True)
    assert "shadow" not in plain and 0.0 <= lit["shadow"]["wrong_side_share"] <= 0.05
    # 300 deg: between the centres of sectors 53 (298.125) and 54 (303.75) of 64
    assert lit["shadow"]["banks"] == ["horizon_54", "horizon_53"]
    assert lit["shadow"]["weight"] == pytest.approx(1 / 3) and lit["shadow"]["sector"] == 53
    # each against its own reference: the shadowed frame is not far worse than the plain one
    assert 0.0 < plain["error"]["rmse"] and lit["error"]["rmse"] < 1.5 * plain["error"]["rmse"]
    assert lit["title"].startswith("az 300 el 10, shadows + sky light")
    with Image.open(tmp_path / record["file"]) as img:
        pixels = np.asarray(img.convert("L"))
    assert pixels.shape[1] > pixels.shape[0] > 100  # two panels side by side
