"""``station shade`` and ``station scene build|info`` through the station's CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from station.apps.cli import main
from station.scene.dem import load_dem
from station.scene.orientation import hillshade
from tests.station.scene.hostile import npy_member, zeros_member, zip_archive


def test_shade_npy_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "h.npy"
    assert (
        main(
            ["shade", "--dem", "sample:jacksboro", "--az", "300", "--alt", "35", "--out", str(out)]
        )
        == 0
    )
    got = np.load(out)
    dem = load_dem("sample:jacksboro")
    np.testing.assert_array_equal(got, hillshade(dem.elevation, dem.cell_x, dem.cell_y, 300, 35))
    assert got.dtype == np.float64 and got[0].max() == 0 and 1 <= got[1:-1, 1:-1].min()
    png = tmp_path / "h.png"
    assert (
        main(
            ["shade", "--dem", "sample:jacksboro", "--out", str(png), "--compute-edges", "--z", "2"]
        )
        == 0
    )
    from PIL import Image

    img = np.asarray(Image.open(png))
    assert img.dtype == np.uint8 and img.shape == (344, 403) and img[0].min() >= 1
    capsys.readouterr()


def test_scene_build_and_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "j.scene"
    assert (
        main(
            [
                "scene",
                "build",
                "--dem",
                "sample:jacksboro",
                "--coding",
                "linear3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["scene", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["size"] == [403, 344] and info["orientation"] == "linear3"
    assert set(info["banks"]) == {"nx", "ny", "nz", "depth"}
    assert info["banks"]["nx"]["coding"]["type"] == "component"
    assert info["banks"]["depth"]["coding"]["scale"] == "log"
    assert info["view"]["view"] == "plan"
    assert info["provenance"]["sample"] == "jacksboro"
    assert main(["scene", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "linear3" in text and "bank nx" in text and "view: plan" in text


def test_scene_build_perspective(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.scene"
    assert (
        main(
            [
                "scene",
                "build",
                "--dem",
                "synthetic:40x30:3",
                "--coding",
                "palette",
                "--view",
                "perspective",
                "--size",
                "64x48",
                "--fov",
                "50",
                "--eye",
                "600,-800,2500",
                "--look",
                "0,-35",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["scene", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["size"] == [64, 48]
    assert info["view"]["camera"]["eye"] == [600.0, -800.0, 2500.0]
    assert info["banks"]["orient"]["coding"]["codewords"] == 256


def test_scene_quality(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "quality", "--dem", "synthetic:48x40:2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["coding"] for r in rows] == ["paper44", "palette", "linear3", "pair88"]
    assert all(r["shade_rms_dn"] >= 0 for r in rows)
    assert main(["scene", "quality", "--dem", "synthetic:48x40:2"]) == 0
    assert "paper44" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["shade", "--dem", "{bad}", "--out", "{tmp}/x.npy"],
        ["scene", "build", "--dem", "{bad}", "--out", "{tmp}/x.scene"],
        ["scene", "info", "{bad}"],
        ["shade", "--dem", "sample:jacksboro", "--out", "{tmp}/x.jpg"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"II*\x00garbage")
    args = [a.format(bad=bad, tmp=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "error" in err
    assert "Traceback" not in err


def test_scene_build_does_not_write_through_a_planted_tmp_link(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "OUT.scene"
    (tmp_path / "OUT.scene.tmp").symlink_to(victim)
    args = ["scene", "build", "--dem", "synthetic:30x20:1", "--out", str(out)]
    assert main(args) == 0
    assert victim.read_text() == "precious"
    assert main(["scene", "info", str(out)]) == 0
    assert "30x20 plan view" in capsys.readouterr().out


def test_scene_info_refuses_a_hostile_bundle_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    manifest = {
        "format": "aspect-scene",
        "version": 1,
        "size": [32768, 32768],
        "banks": ["orient"],
        "codings": {},
    }
    data = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
    path = zip_archive(
        tmp_path / "huge.scene",
        [npy_member("manifest.npy", data), zeros_member("bank_orient.npy", (32768, 32768))],
    )
    assert main(["scene", "info", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "exceeds the limit" in err and len(err.splitlines()) == 1
