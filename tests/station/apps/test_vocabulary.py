"""The command line as a newcomer meets it (issue 14): one vocabulary, no silent surprises,
honest summaries.  Nothing here starts a device: every error is raised before one would be.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from station.apps.cli import build_parser, main
from station.apps.render import plan_summary, plural, wire_json
from station.sessions.api import SessionStats
from station.sessions.parser import parse_script
from station.sessions.runner import RunResult, record_script


def _parsers(p: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    yield p
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def _options(p: argparse.ArgumentParser) -> Iterator[argparse.Action]:
    for action in p._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            yield action


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# ----------------------------------------------------------------------------- vocabulary


def test_every_option_of_every_command_has_a_help_line() -> None:
    missing = [
        (p.prog, action.option_strings[0])
        for p in _parsers(build_parser())
        for action in _options(p)
        if not (action.help and action.help.strip())
    ]
    assert missing == []


def test_defaults_are_stated_and_choices_listed() -> None:
    for p in _parsers(build_parser()):
        text = p.format_help()
        for action in _options(p):
            if action.default not in (None, False, argparse.SUPPRESS):
                assert "default" in p._get_formatter()._expand_help(action), (p.prog, action)
            for choice in action.choices or ():
                assert str(choice) in text, (p.prog, action.option_strings, choice)


@pytest.mark.parametrize(
    ("command", "old", "new", "dest", "value"),
    [
        (["shade", "--dem", "x", "--out", "s.png"], "--az", "--sun-az", "sun_az", "10"),
        (["shade", "--dem", "x", "--out", "s.png"], "--alt", "--sun-el", "sun_el", "20"),
        (["scene", "info"], "--scene", None, "scene_option", "s.scene"),
    ],
)
def test_aliases_parse_to_the_same_value(
    command: list[str], old: str, new: str | None, dest: str, value: str
) -> None:
    parser = build_parser()
    a = parser.parse_args([*command, old, value])
    assert getattr(a, dest) == pytest.approx(float(value)) if new else getattr(a, dest) == value
    if new is not None:
        b = parser.parse_args([*command, new, value])
        assert getattr(a, dest) == getattr(b, dest)


def test_the_same_names_across_commands() -> None:
    parser = build_parser()
    shade = parser.parse_args(["shade", "--dem", "x", "--out", "s.png"])
    render = parser.parse_args(["render", "--out", "k.png"])
    assert (shade.sun_az, shade.sun_el) == (315.0, 45.0) and render.scene == "sample:jacksboro"
    build = parser.parse_args(
        ["scene", "build", "--dem", "x", "--cell-size", "30", "--out", "a.scene"]
    )
    assert build.cell_size == 30.0


def test_scene_info_takes_the_scene_once(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "info"]) == 2
    assert _err(capsys).startswith("station scene info: error: give the scene once")


# ------------------------------------------------------------------- no silent surprises


def _bare_dem(tmp_path: Path) -> Path:
    path = tmp_path / "hill.npy"
    np.save(path, np.add.outer(np.arange(40.0), np.arange(30.0)) * 3.0)
    return path


def test_a_dem_without_georeferencing_warns_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dem = str(_bare_dem(tmp_path))
    assert main(["shade", "--dem", dem, "--out", str(tmp_path / "s.png")]) == 0
    assert _err(capsys) == (
        f"station shade: warning: DEM {dem!r} has no georeferencing: its cells are taken "
        "as 1 x 1 m (give the cell size, --cell-size M, if they are not)"
    )
    out = str(tmp_path / "s.scene")
    assert main(["scene", "build", "--dem", dem, "--out", out]) == 0
    assert _err(capsys).startswith("station scene build: warning: DEM ")
    assert main(["scene", "build", "--dem", dem, "--cell-size", "30", "--out", out]) == 0
    assert capsys.readouterr().err == ""


def test_an_option_the_bundle_was_not_built_with_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = str(tmp_path / "p.scene")
    dem = str(_bare_dem(tmp_path))
    build = ["scene", "build", "--dem", dem, "--cell-size", "1", "--coding", "linear3"]
    assert main([*build, "--view", "perspective", "--out", scene]) == 0
    capsys.readouterr()
    render = ["render", "--scene", scene, "--sun-az", "0", "--sun-el", "40"]
    assert main([*render, "--coding", "paper44", "--out", str(tmp_path / "k.png")]) == 2
    assert _err(capsys) == (
        f"station render: error: --coding paper44 does not apply to {scene}: a scene bundle "
        "keeps the coding it was built with (linear3); rebuild it with station scene build "
        "--coding paper44, or leave --coding out"
    )
    assert main([*render, "--view", "plan", "--out", str(tmp_path / "k.png")]) == 2
    assert "--view plan does not apply" in _err(capsys)
    # the bundle's own coding is no error: the next problem (no sun) is reported
    argv = ["render", "--scene", scene, "--coding", "linear3", "--out", str(tmp_path / "k.png")]
    assert main(argv) == 2
    assert _err(capsys).endswith("give --sun-az and --sun-el, or --time, --lat and --lon")


@pytest.mark.parametrize(
    ("argv", "first"),
    [
        (["render", "--scene", "{tmp}/nosuch.scene"], "no such file"),
        (["render", "--scene", "sample:nosuch"], "unknown sample scene 'nosuch'"),
        (["render", "--profile", "foo"], "argument --profile: invalid choice"),
    ],
)
def test_the_first_real_problem_is_reported_before_the_sun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], first: str
) -> None:
    args = [v.format(tmp=tmp_path) for v in argv]
    assert main([*args, "--out", str(tmp_path / "k.png")]) == 2
    assert first in _err(capsys)


def test_a_dem_given_as_the_scene_hints_at_scene_build(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tif = tmp_path / "hill.tif"
    tif.write_bytes(b"II*\x00not really")
    assert main(["render", "--scene", str(tif), "--out", str(tmp_path / "k.png")]) == 2
    assert _err(capsys).endswith(f"station scene build --dem {tif} --out hill.scene")


def test_out_into_a_missing_folder_needs_mkdir(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "no" / "such" / "s.png"
    argv = ["shade", "--dem", "synthetic:20x16:1", "--out", str(out)]
    assert main(argv) == 2
    assert _err(capsys) == (
        f"station shade: error: argument --out: the folder '{out.parent}' does not exist "
        "(create it, or pass --mkdir) (see station shade --help)"
    )
    assert not (tmp_path / "no").exists()
    assert main([*argv, "--mkdir"]) == 0 and out.is_file()


def test_errors_name_the_verb(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["scene", "build", "--dem", str(tmp_path / "x.tif"), "--out", str(tmp_path / "x.scene")]
    assert main(argv) == 2
    assert _err(capsys).startswith("station scene build: error: DEM ")


# ---------------------------------------------------------------------- honest summaries


def test_plurals_and_the_method_only_when_it_ran() -> None:
    assert (plural(1, "bank"), plural(2, "bank"), plural(0, "pass"), plural(1, "pass")) == (
        "1 bank",
        "2 banks",
        "0 passes",
        "1 pass",
    )
    plan = {"coding": "palette", "method": "cascade", "passes": [], "banks_used": 1}
    assert plan_summary(plan) == "palette, no passes, 1 bank"
    plan = {"coding": "paper44", "method": "multipass", "passes": [1, 2], "banks_used": 2}
    assert plan_summary(plan) == "paper44/multipass 2 passes, 2 banks"


def test_render_report_names_bytes_by_direction() -> None:
    wire = {"bytes": 500, "bytes_sent": 420, "luts": 1, "banks": 0, "passes": 0, "commits": 1}
    assert wire_json(wire) == {
        "bytes_total": 500,
        "bytes_sent": 420,
        "bytes_received": 80,
        "luts": 1,
        "banks": 0,
        "passes": 0,
        "commits": 1,
    }


def test_run_summary_names_the_device_frame_only_after_status() -> None:
    stats = SessionStats(
        commands=2, bytes_sent=10, bytes_received=5, frames_read=0, device_frame=0, updates=0
    )
    quiet = RunResult(steps=2, stats=stats, elapsed_s=0.5)
    assert quiet.summary() == "2 commands, 10 bytes sent, 5 received, 0 frames read, " + (
        "0 aspect updates, 0.50 s"
    )
    asked = RunResult(steps=2, stats=stats, elapsed_s=0.5, asked_status=True)
    assert "device frame 0, 0 aspect updates" in asked.summary()


def test_record_drops_the_comment_of_a_replaced_expectation() -> None:
    text = (
        "reset 8x8\n"
        "commit\n"
        "expect frame crc=0x00000001  # the grey ramp\n"
        "commit\n"
        "expect frame crc=0x00000002  # unchanged\n"
    )
    steps = parse_script(text)
    out = record_script(text, steps, [(3, 0xDEADBEEF), (5, 2)])
    assert out.splitlines()[2] == "expect frame crc=0xdeadbeef  # recorded"
    assert out.splitlines()[4] == "expect frame crc=0x00000002  # unchanged"
