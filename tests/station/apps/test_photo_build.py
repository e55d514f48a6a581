"""``station scene build`` with a photograph: --photo-time, --photo-lat/--photo-lon, --force
and the registration report (on the CLI and in the bundle's manifest)."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from station.apps.cli import main
from station.files.images import save_image
from station.physics.sun import sun_position
from station.scene.bundle import load_scene
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.photo import albedo_kind, synthetic_photo

DEM = "synthetic:150x120:3"
WHEN = "2024-04-20T16:00:00+00:00"
PLACE = (36.59, -84.25)


def _photo(tmp_path: Path, dem: str, sun: tuple[float, float], name: str) -> Path:
    d = load_dem(dem)
    normals = horn_normals(d.elevation, d.cell_x, d.cell_y)
    photo = synthetic_photo(
        normals, albedo_kind(normals.shape[:2], "fields", 4), sun, (1.5, -2.0), 2.0, 1.01
    )
    path = tmp_path / name
    save_image(path, photo)
    return path


def _build(tmp_path: Path, photo: Path, *extra: str) -> tuple[int, Path]:
    out = tmp_path / "s.scene"
    code = main(["scene", "build", "--dem", DEM, "--photo", str(photo), "--out", str(out), *extra])
    return code, out


def test_photo_time_gives_the_sun_and_the_build_reports_the_registration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pos = sun_position(datetime.fromisoformat(WHEN), *PLACE)
    photo = _photo(tmp_path, DEM, (pos.azimuth, pos.elevation), "p.png")
    lat, lon = (str(v) for v in PLACE)
    code, out = _build(
        tmp_path, photo, "--photo-time", WHEN, "--photo-lat", lat, "--photo-lon", lon
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "photo registration: correlation" in text and f"(time at {WHEN}" in text
    a = load_scene(str(out)).manifest()["albedo"]
    assert a["photo_sun_source"] == "time" and a["photo_time"] == WHEN
    assert a["photo_place"] == list(PLACE)
    assert a["sun"] == pytest.approx([pos.azimuth, pos.elevation])
    assert a["correlation"] > 0.3 and a["residual"] == pytest.approx(
        np.sqrt(2 * (1 - a["correlation"]))
    )
    assert a["sun_uncertainty_deg"] is None


def test_an_estimated_sun_is_reported_with_its_uncertainty(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    photo = _photo(tmp_path, DEM, (160.0, 35.0), "p.png")
    code, out = _build(tmp_path, photo)
    assert code == 0
    assert "(estimated, +-" in capsys.readouterr().out
    a = load_scene(str(out)).manifest()["albedo"]
    assert a["photo_sun_source"] == "estimated" and a["sun_estimated"] is True
    assert a["sun_uncertainty_deg"] >= 0.0


def test_a_poor_registration_is_refused_in_one_line_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    elsewhere = _photo(tmp_path, "synthetic:150x120:8", (160.0, 35.0), "elsewhere.png")
    code, out = _build(tmp_path, elsewhere, "--photo-sun", "160,35")
    assert code != 0 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "registers poorly" in err and "--force" in err
    assert "Traceback" not in err
    code, out = _build(tmp_path, elsewhere, "--photo-sun", "160,35", "--force")
    assert code == 0 and out.exists()
    assert "warning: the photo registers poorly" in capsys.readouterr().err
    assert any("registers poorly" in w for w in load_scene(str(out)).manifest()["warnings"])


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--photo-sun", "160,35", "--photo-time", WHEN], "not allowed with"),
        (["--photo-time", "yesterday"], "ISO 8601"),
        (["--photo-time", WHEN], "--photo-lat and --photo-lon"),
        (["--photo-time", "2024-04-20T04:00Z", "--photo-lat", "36", "--photo-lon", "-84"], "high"),
    ],
)
def test_bad_photo_sun_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    photo = tmp_path / "p.png"
    save_image(photo, np.full((40, 40, 3), 100, np.uint8))
    try:
        code, _ = _build(tmp_path, photo, *extra)
    except SystemExit as exc:  # argparse refuses before anything runs
        code = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    assert code != 0 and message in err and "\n" not in err
