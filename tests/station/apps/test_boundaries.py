"""Every value the command line takes is checked at the boundary (issue 13, the CLI rows).

The argument types are tested directly, range by range; a table of whole command lines
then checks that each bad value is refused by ``main`` with exit status 2, one line on
stderr naming the option, no traceback and no file written.  None of them starts a device:
``--profile`` and every range are checked by argparse before a command runs.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from station.apps import arguments as a
from station.apps.cli import main
from station.apps.jsonout import dumps, json_safe, write_json

# (type, accepted text -> value, refused texts)
RANGES: list[tuple[str, Callable[[str], object], list[tuple[str, object]], list[str]]] = [
    (
        "elevation",
        a.ELEVATION,
        [("-90", -90.0), ("90", 90.0), ("45.5", 45.5)],
        ["91", "-90.001", "nan", "inf", "-inf", "x", ""],
    ),
    (
        "azimuth",
        a.AZIMUTH,
        [("0", 0.0), ("315", 315.0), ("360", 0.0), ("-45", 315.0), ("725", 5.0)],
        ["nan", "inf", "-inf", "north"],
    ),
    (
        "latitude",
        a.LATITUDE,
        [("-90", -90.0), ("36.7", 36.7), ("90", 90.0)],
        ["90.5", "-91", "nan", "inf"],
    ),
    (
        "longitude",
        a.LONGITUDE,
        [("-180", -180.0), ("-84.4", -84.4), ("360", 360.0)],
        ["-180.1", "360.1", "nan", "inf"],
    ),
    (
        "z factor",
        a.Z_FACTOR,
        [("1", 1.0), ("1e-3", 1e-3), ("1e6", 1e6)],
        ["0", "-1", "1e6.1", "1.000001e6", "1e308", "nan", "inf"],
    ),
    (
        "cell size",
        a.CELL_SIZE,
        [("1e-6", 1e-6), ("30", 30.0), ("1e7", 1e7)],
        ["1e-300", "0", "-30", "1.1e7", "nan", "inf"],
    ),
    (
        "visibility",
        a.VISIBILITY,
        [("inf", math.inf), ("0.001", 0.001), ("50", 50.0)],
        ["0", "-1", "nan", "-inf"],
    ),
    (
        "field of view",
        a.FIELD_OF_VIEW,
        [("60", 60.0), ("178.9", 178.9)],
        ["0", "179", "nan", "inf"],
    ),
    ("colour", a.COLOUR, [("0", 0.0), ("1", 1.0)], ["1.01", "-0.1", "nan"]),
    (
        "eye",
        a.EYE,
        [("600,-800,2500", (600.0, -800.0, 2500.0))],
        ["inf,0,1000", "nan,0,0", "1,2", "1,2,3,4", "1e9,0,0", "a,b,c"],
    ),
    (
        "observer",
        a.OBSERVER,
        [("0,0,1000", (0.0, 0.0, 1000.0))],
        ["nan,0,0", "0,0,-inf"],
    ),
    (
        "look",
        a.LOOK,
        [("400,-10", (40.0, -10.0))],
        ["nan,-10", "0,-90", "0,90", "inf,0", "0"],
    ),
    ("photo sun", a.PHOTO_SUN, [("135,40", (135.0, 40.0))], ["135,91", "nan,40"]),
    (
        "scene size",
        a.SCENE_SIZE,
        [("512x384", (512, 384)), ("4096X4096", (4096, 4096))],
        ["100000x100000", "4097x1", "0x10", "-1x10", "512", "axb"],
    ),
    (
        "image file",
        a.IMAGE_FILE,
        [("x.png", Path("x.png")), ("d/X.NPY", Path("d/X.NPY"))],
        ["x.jpg", "x.jpeg", "x", "x.tif", ".png"],
    ),
    ("json file", a.JSON_FILE, [("r.json", Path("r.json"))], ["r.txt", "r"]),
    ("scene file", a.SCENE_FILE, [("b.scene", Path("b.scene"))], ["b.npz", "b"]),
]


@pytest.mark.parametrize(
    ("kind", "arg_type", "accepted"), [(k, t, ok) for k, t, ok, _ in RANGES], ids=str
)
def test_accepted_values(
    kind: str, arg_type: Callable[[str], object], accepted: list[tuple[str, object]]
) -> None:
    for text, want in accepted:
        got = arg_type(text)
        if isinstance(want, float):
            assert isinstance(got, float) and got == pytest.approx(want), (kind, text)
        elif isinstance(want, tuple) and want and isinstance(want[0], float):
            assert got == pytest.approx(want), (kind, text)
        else:
            assert got == want, (kind, text)


@pytest.mark.parametrize(
    ("kind", "arg_type", "refused"), [(k, t, bad) for k, t, _, bad in RANGES], ids=str
)
def test_refused_values_name_the_range(
    kind: str, arg_type: Callable[[str], object], refused: list[str]
) -> None:
    for text in refused:
        with pytest.raises(argparse.ArgumentTypeError) as info:
            arg_type(text)
        message = str(info.value)
        assert message.startswith(f"{text!r}: expected"), (kind, message)
        assert "\n" not in message


def test_the_same_quantity_has_the_same_rule_everywhere() -> None:
    """Every command's option for a quantity uses the one type of ``arguments``."""
    from station.apps.cli import build_parser

    parser = build_parser()
    want = {
        "--sun-az": a.AZIMUTH,
        "--az": a.AZIMUTH,
        "--sun-el": a.ELEVATION,
        "--alt": a.ELEVATION,
        "--lat": a.LATITUDE,
        "--lon": a.LONGITUDE,
        "--z": a.Z_FACTOR,
        "--cell-size": a.CELL_SIZE,
        "--visibility": a.VISIBILITY,
        "--eye": a.EYE,
        "--look": a.LOOK,
        "--observer": a.OBSERVER,
    }
    seen: dict[str, int] = {}

    def walk(p: argparse.ArgumentParser) -> None:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    walk(sub)
                continue
            for opt in action.option_strings:
                if opt in want:
                    assert action.type is want[opt], (p.prog, opt)
                    seen[opt] = seen.get(opt, 0) + 1
                if opt == "--profile":
                    assert action.choices is not None
                    assert tuple(action.choices) == a.PROFILE_NAMES, p.prog

    walk(parser)
    assert set(seen) == set(want)
    assert seen["--sun-el"] >= 2 and seen["--lat"] >= 3  # render, console; sun too


# Whole command lines (issue 13's rows that are the command line's); {tmp} is a fresh folder.
REFUSED = [
    (
        ["shade", "--dem", "sample:jacksboro", "--alt", "91", "--out", "{tmp}/s.png"],
        "--sun-el/--alt",
    ),
    (["shade", "--dem", "sample:jacksboro", "--z", "nan", "--out", "{tmp}/s.png"], "--z"),
    (["shade", "--dem", "sample:jacksboro", "--z", "inf", "--out", "{tmp}/s.png"], "--z"),
    (["shade", "--dem", "sample:jacksboro", "--z", "1e308", "--out", "{tmp}/s.png"], "--z"),
    (
        ["shade", "--dem", "sample:jacksboro", "--cell-size", "1e-300", "--out", "{tmp}/s.npy"],
        "--cell-size",
    ),
    (
        ["shade", "--dem", "sample:jacksboro", "--az", "nan", "--out", "{tmp}/s.png"],
        "--sun-az/--az",
    ),
    (["shade", "--dem", "sample:jacksboro", "--out", "{tmp}/s.jpg"], "--out"),
    (
        [
            "scene",
            "build",
            "--dem",
            "sample:jacksboro",
            "--view",
            "perspective",
            "--size",
            "100000x100000",
            "--out",
            "{tmp}/b.scene",
        ],
        "--size",
    ),  # fmt: skip
    (
        [
            "scene",
            "build",
            "--dem",
            "synthetic:30x20:1",
            "--look",
            "nan,-10",
            "--out",
            "{tmp}/b.scene",
        ],
        "--look",
    ),  # fmt: skip
    (
        [
            "scene",
            "build",
            "--dem",
            "synthetic:30x20:1",
            "--eye",
            "inf,0,1000",
            "--out",
            "{tmp}/b.scene",
        ],
        "--eye",
    ),  # fmt: skip
    (
        [
            "scene",
            "build",
            "--dem",
            "synthetic:30x20:1",
            "--observer",
            "nan,0,0",
            "--out",
            "{tmp}/b.scene",
        ],
        "--observer",
    ),  # fmt: skip
    (
        ["scene", "build", "--dem", "synthetic:30x20:1", "--z", "0", "--out", "{tmp}/b.scene"],
        "--z",
    ),  # fmt: skip
    (["scene", "build", "--dem", "synthetic:30x20:1", "--out", "{tmp}/b.npz"], "--out"),
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--profile",
            "nosuch",
            "--sun-az",
            "315",
            "--sun-el",
            "45",
            "--out",
            "{tmp}/r.png",
        ],
        "--profile",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--sun-az",
            "315",
            "--sun-el",
            "91",
            "--out",
            "{tmp}/r.png",
        ],
        "--sun-el",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--sun-az",
            "inf",
            "--sun-el",
            "45",
            "--out",
            "{tmp}/r.png",
        ],
        "--sun-az",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--time",
            "2026-06-21T12:00",
            "--lat",
            "nan",
            "--lon",
            "0",
            "--out",
            "{tmp}/r.png",
        ],
        "--lat",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--time",
            "2026-06-21T12:00",
            "--lat",
            "0",
            "--lon",
            "361",
            "--out",
            "{tmp}/r.png",
        ],
        "--lon",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--visibility",
            "nan",
            "--sun-az",
            "1",
            "--sun-el",
            "2",
            "--out",
            "{tmp}/r.png",
        ],
        "--visibility",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--visibility",
            "0",
            "--sun-az",
            "1",
            "--sun-el",
            "2",
            "--out",
            "{tmp}/r.png",
        ],
        "--visibility",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--sun-az",
            "1",
            "--sun-el",
            "2",
            "--out",
            "{tmp}/r.jpg",
        ],
        "--out",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--sun-az",
            "1",
            "--sun-el",
            "2",
            "--out",
            "{tmp}/r.png",
            "--report",
            "{tmp}/r.txt",
        ],
        "--report",
    ),  # fmt: skip
    (
        [
            "render",
            "--scene",
            "sample:jacksboro",
            "--colour",
            "1",
            "nan",
            "1",
            "--sun-az",
            "1",
            "--sun-el",
            "2",
            "--out",
            "{tmp}/r.png",
        ],
        "--colour",
    ),  # fmt: skip
    (["console", "--profile", "nosuch", "--screenshot", "{tmp}/c.png"], "--profile"),
    (["console", "--screenshot", "{tmp}/c.jpg"], "--screenshot"),
    (
        ["console", "--sun-el", "-91", "--sun-az", "0", "--screenshot", "{tmp}/c.png"],
        "--sun-el",
    ),  # fmt: skip
    (["run", "example:nosuch", "--profile", "nosuch"], "--profile"),
    (["bench", "device", "--profile", "nosuch"], "--profile"),
    (["bench", "device", "--json", "{tmp}/b.txt"], "--json"),
    (["sun", "--lat", "91", "--lon", "0", "--time", "2026-06-21T12:00"], "--lat"),
    (["sun", "--lat", "0", "--lon", "inf", "--time", "2026-06-21T12:00"], "--lon"),
    (["demo", "--out", "{tmp}/d", "--step", "0"], "--step"),
    (["demo", "--out", "{tmp}/d", "--utc-offset", "nan"], "--utc-offset"),
    (["ident", "--port", "loop://", "--timeout", "nan"], "--timeout"),
    (["report", "--json", "{tmp}/r.txt"], "--json"),
]


@pytest.mark.parametrize(("argv", "option"), REFUSED, ids=lambda v: " ".join(v)[:60])
def test_refused_in_one_line_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    args = [v.format(tmp=tmp_path) for v in argv]
    assert main(args) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"argument {option}" in err and "error" in err
    assert "Traceback" not in err and "usage" not in err
    assert captured.out == ""
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_profile_names_are_listed(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert (
        main(["render", "--scene", "s", "--profile", "nosuch", "--out", str(tmp_path / "r.png")])
        == 2
    )
    err = capsys.readouterr().err
    assert all(f"'{name}'" in err for name in a.PROFILE_NAMES)


def test_a_good_shade_still_works(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.npy"
    argv = ["shade", "--dem", "synthetic:30x20:1", "--az", "-45", "--alt", "90", "--out"]
    assert main([*argv, str(out)]) == 0
    shaded = np.load(out)
    assert np.isfinite(shaded).all()
    assert "az 315.0 alt 90.0" in capsys.readouterr().out


def _raiser(exc: BaseException) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise exc

    return run


def _warns(args: argparse.Namespace) -> int:
    with np.errstate(over="warn"):
        np.float64(1e308) * np.float64(10.0)
    return 0


@pytest.mark.parametrize(
    ("func", "words"),
    [
        (_raiser(MemoryError("Unable to allocate 224. GiB for an array")), "out of memory"),
        (_raiser(FloatingPointError("overflow encountered in multiply")), "numerical failure"),
        (_raiser(OverflowError("math range error")), "numerical failure"),
        (_warns, "overflow encountered"),
    ],
)
def test_no_traceback_for_memory_or_numerical_failures(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    func: Callable[[argparse.Namespace], int],
    words: str,
) -> None:
    import station.apps.sun as sun

    monkeypatch.setattr(sun, "_run", func)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # main must raise it itself
        code = main(["sun", "--lat", "0", "--lon", "0", "--time", "2026-06-21T12:00"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and err.startswith("station sun: error")


def test_json_safe_turns_non_finite_values_into_null(tmp_path: Path) -> None:
    report = {
        "rmse": math.nan,
        "visibility": math.inf,
        "ranges": np.array([[-np.inf, 1.0], [0.5, np.nan]]),
        "n": np.int32(3),
        "ok": np.bool_(True),
        "path": tmp_path,
        "pair": (1, np.float32(2.5)),
    }
    text = dumps(report)
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back == {
        "rmse": None,
        "visibility": None,
        "ranges": [[None, 1.0], [0.5, None]],
        "n": 3,
        "ok": True,
        "path": str(tmp_path),
        "pair": [1, 2.5],
    }
    assert json_safe([math.inf]) == [None]
    out = write_json(tmp_path / "r.json", report)
    json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))


def test_sun_json_is_strict_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sun", "--lat", "36.7", "--lon", "-84.4", "--time", "2026-06-21T16:00",
                 "--json"]) == 0  # fmt: skip
    body = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert set(body) == {"azimuth", "elevation"}


def test_scene_info_json_is_strict_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b.scene"
    assert main(["scene", "build", "--dem", "synthetic:30x20:1", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["scene", "info", str(out), "--json"]) == 0
    text = capsys.readouterr().out
    json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in scene info --json"))
