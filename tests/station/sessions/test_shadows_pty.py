"""Cast shadows and sky light in sessions, through a real pty and device server.

The shipped ``low_sun`` example runs on a 64 x 64 corner of the Jacksboro DEM built with its
horizon banks (the whole scene's dense sky-view reference takes about 10 s): same
commands, same bounds. Then what the example does not show: the frame is judged against the
reference with the same light, a sample scene gets its banks, and a bundle without them
stops the run with the compiler's reason on one line.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from station.apps.cli import main
from station.compiler.metrics import error_stats
from station.scene.bundle import build_scene
from station.scene.dem import load_dem
from station.scene.horizon import has_horizon
from station.sessions import Session, load_script, run_text

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def corner(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A hilly 64 x 64 corner of Jacksboro, as a bundle with horizon and sky-view banks."""
    dem = load_dem("sample:jacksboro")
    rows, cols = slice(200, 264), slice(250, 314)
    crop = replace(dem, elevation=dem.elevation[rows, cols].copy(), nodata=dem.nodata[rows, cols])
    out = tmp_path_factory.mktemp("scene") / "corner.scene"
    build_scene(crop, horizon=True, out=out)
    return out


def test_the_low_sun_example_moves_the_sun_with_shadows_and_sky_light(
    corner: Path, tmp_path: Path
) -> None:
    text, _ = load_script("example:low_sun")
    assert "scene sample:jacksboro" in text
    text = text.replace("scene sample:jacksboro", f"scene {corner}")
    with Session.open(output_dir=tmp_path) as session:
        result = run_text(text, session, out=None)  # every error bound of the script holds
    first, within, across, _, no_sky, plain = result.updates
    assert first.plan.shadow is not None and first.plan.shadow.bank is not None
    assert within.change == "sun" and within.wire.banks == 0  # LUTs only
    assert across.plan.shadow is not None and across.plan.shadow.sector != first.plan.shadow.sector
    assert across.wire.banks >= 1  # the new sector's horizon
    assert no_sky.change == "skylight" and plain.change == "shadows"
    assert plain.plan.shadow is None
    assert (tmp_path / "low_sun_300_no_sky.png").stat().st_size > 0


def test_the_error_is_against_the_reference_with_the_same_light(
    corner: Path, tmp_path: Path
) -> None:
    with Session.open(output_dir=tmp_path) as session:
        session.scene(str(corner))
        session.shadows(True)
        session.skylight(True)
        session.sun(300, 12)
        stats = session.expect_error_stats(rmse=7, p99=25)
        station = session.station
        aspect = station.aspect
        assert aspect is not None and aspect.shadows and aspect.skylight
        frame = station.predicted_frame()
        unlit = error_stats(frame, station.reference(aspect.with_(shadows=False, skylight=False)))
        assert unlit.rmse > 2 * stats.rmse  # the shadows are on the screen and in the reference
        lines = session.transcript_text().splitlines()
    assert lines[2:5] == ["shadows on", "skylight on", "sun 300 12"]
    with Session.open(output_dir=tmp_path) as replay:  # the transcript replays as a script
        again = run_text("\n".join(lines), replay, out=None)
    assert again.updates[-1].plan.shadow is not None


def test_a_sample_scene_gets_its_horizon_banks_when_asked(tmp_path: Path) -> None:
    with Session.open(output_dir=tmp_path) as session:
        session.scene("sample:topobathy")
        session.sun(300, 12)
        assert session.apply().plan.shadow is None
        session.shadows(True)
        report = session.apply()
        assert has_horizon(session.station.scene.banks)
        assert report.change == "shadows" and report.plan.shadow is not None
        assert report.plan.shadow.bank is not None and report.wire.banks >= 1
        session.expect_error_stats(rmse=4, p99=8)


def test_a_bundle_without_horizon_banks_stops_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bundle = tmp_path / "bare.scene"
    build_scene("synthetic:24x20:1", out=bundle)
    script = tmp_path / "s.script"
    script.write_text(f"scene {bundle}\nsun 300 12\nskylight on\napply\nstatus\n")
    assert main(["run", str(script), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 4:" in err[0], err
    assert "horizon banks" in err[0] and "station scene build --horizon" in err[0]
