"""The script parser: every command, comments, and errors that carry their line number."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source
from station.errors import ScriptError
from station.sessions.parser import COMMANDS, parse_line, parse_script, parse_values


def one(text: str) -> tuple[str, dict]:
    step = parse_line(text, 7)
    assert step is not None and step.line == 7
    return step.method, step.kwargs


@pytest.mark.parametrize(
    ("text", "method", "kwargs"),
    [
        ("reset", "reset", {"width": 0, "height": 0}),
        ("reset 64x48", "reset", {"width": 64, "height": 48}),
        ("bank 3 fill=7", "bank", {"bank": 3, "fill": 7}),
        ("bank 0 ramp", "bank", {"bank": 0, "ramp": "x"}),
        ("bank 0 ramp axis=xy", "bank", {"bank": 0, "ramp": "xy"}),
        ("bank 2 file=a.npy", "bank", {"bank": 2, "file": "a.npy"}),
        (
            "lut input 0 1 values=1,2,-3",
            "lut",
            {"kind": LutKind.INPUT, "processor": 0, "index": 1, "values": (1, 2, -3)},
        ),
        (
            "lut output 1 2 offset=4096 values=3*0,0x10",
            "lut",
            {
                "kind": LutKind.OUTPUT,
                "processor": 1,
                "index": 2,
                "offset": 4096,
                "values": (0, 0, 0, 16),
            },
        ),
        (
            "lut input 0 0 fn=identity",
            "lut",
            {"kind": LutKind.INPUT, "processor": 0, "index": 0, "fn": "identity"},
        ),
        (
            "lut input 0 0 fn=const=16",
            "lut",
            {"kind": LutKind.INPUT, "processor": 0, "index": 0, "fn": "const", "const": 16},
        ),
        (
            "lut output 0 0 fn=ramp scale=-1 bias=255 entries=8192",
            "lut",
            {
                "kind": LutKind.OUTPUT,
                "processor": 0,
                "index": 0,
                "fn": "ramp",
                "scale": -1.0,
                "bias": 255.0,
                "entries": 8192,
            },
        ),
        (
            "lut input 0 0 file='my table.txt'",
            "lut",
            {"kind": LutKind.INPUT, "processor": 0, "index": 0, "file": "my table.txt"},
        ),
        (
            "selector 0 1 bank 5",
            "selector",
            {"processor": 0, "path": 1, "source": Source.BANK, "index": 5, "index2": 0},
        ),
        (
            "selector 1 0 previous 2",
            "selector",
            {"processor": 1, "path": 0, "source": Source.PREVIOUS, "index": 2, "index2": 0},
        ),
        (
            "selector 1 0 pair 3 4",
            "selector",
            {"processor": 1, "path": 0, "source": Source.BANK_PAIR, "index": 3, "index2": 4},
        ),
        ("alu 1 sub shift=3", "alu", {"processor": 1, "op": AluOp.SUB, "shift": 3}),
        ("alu 0 add", "alu", {"processor": 0, "op": AluOp.ADD, "shift": 0}),
        ("route 0 display", "route", {"processor": 0, "route": Route.DISPLAY}),
        (
            "route 1 writeback 2 6",
            "route",
            {"processor": 1, "route": Route.WRITEBACK, "channel": 2, "bank": 6},
        ),
        ("display live 1", "display", {"mode": DisplayMode.LIVE, "processor": 1}),
        ("display banks 1 2 3", "display", {"mode": DisplayMode.BANKS, "banks": (1, 2, 3)}),
        ("commit", "commit", {}),
        ("pass 1", "trigger_pass", {"processor": 1}),
        ("readframe", "read_frame", {"file": None}),
        ("readframe file=x.png", "read_frame", {"file": "x.png"}),
        ("expect frame crc=DEADbeef", "expect_frame", {"crc": 0xDEADBEEF}),
        ("expect frame crc=0x1", "expect_frame", {"crc": 1}),
        ("expect bank 2 crc=0x00ff", "expect_bank", {"bank": 2, "crc": 255}),
        ("expect error OUT_of_range", "expect_refusal", {"code": ErrorCode.OUT_OF_RANGE}),
        ("expect error 4", "expect_refusal", {"code": ErrorCode.UNSUPPORTED}),
        ("expect error-rms<=0.6", "expect_error_stats", {"rmse": 0.6}),
        (
            "expect error-rms<=1 error-max<=3 error-p99<=2",
            "expect_error_stats",
            {"rmse": 1.0, "max": 3.0, "p99": 2.0},
        ),
        ("status", "status", {}),
        (
            "scene sample:jacksboro coding=palette view=perspective albedo=photo",
            "scene",
            {
                "spec": "sample:jacksboro",
                "coding": "palette",
                "view": "perspective",
                "albedo": "photo",
            },
        ),
        ("scene b.npz albedo=0.5,0.4,0.3", "scene", {"spec": "b.npz", "albedo": (0.5, 0.4, 0.3)}),
        ("sun 135 30", "sun", {"azimuth": 135.0, "elevation": 30.0}),
        ("sun -45 -2.5", "sun", {"azimuth": 315.0, "elevation": -2.5}),
        ("place 36.7 -84.4", "place", {"lat": 36.7, "lon": -84.4}),
        ("haze 20", "haze", {"visibility_km": 20.0}),
        ("haze off", "haze", {"visibility_km": math.inf}),
        ("method cascade", "method", {"name": "cascade"}),
        ("shadows on", "shadows", {"on": True}),
        ("skylight off", "skylight", {"on": False}),
        ("albedo photo", "albedo", {"source": "photo"}),
        ("albedo 0.5", "albedo", {"source": "constant", "colour": (0.5, 0.5, 0.5)}),
        ("apply", "apply", {}),
        ("snapshot out/a.png", "snapshot", {"file": "out/a.png"}),
        ("echo hello  world k=v", "echo", {"text": "hello world k=v"}),
    ],
)
def test_every_command_parses(text: str, method: str, kwargs: dict) -> None:
    assert one(text) == (method, kwargs)


def test_every_command_is_covered_by_the_table_above() -> None:
    source = Path(__file__).read_text()
    for word in COMMANDS:
        assert f'("{word}' in source, word


def test_time_keeps_its_offset_and_naive_stays_naive() -> None:
    _, kw = one("time 2026-06-21T12:00-04:00")
    assert kw["when"] == datetime(2026, 6, 21, 16, 0, tzinfo=UTC)
    assert kw["when"].utcoffset() == timedelta(hours=-4)
    _, kw = one("time 2026-06-21T12:00")
    assert kw["when"].tzinfo is None
    assert one("time 2026-06-21T12:00+00:00")[1]["when"].tzinfo == UTC


def test_comments_blank_lines_and_line_numbers() -> None:
    script = "# header\n\n   \ncommit   # trailing comment\n  # indented comment\nPASS 0\n"
    steps = parse_script(script)
    assert [(s.line, s.method) for s in steps] == [(4, "commit"), (6, "trigger_pass")]
    assert steps[0].text == "commit"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("frobnicate 1", "unknown command"),
        ("bank", "missing bank number"),
        ("bank x fill=1", "bank must be an integer"),
        ("bank 0", "exactly one of"),
        ("bank 0 fill=1 ramp", "exactly one of"),
        ("bank 0 fill=256", "fill=256 not in 0..255"),
        ("bank 0 fill=1 fill=2", "given twice"),
        ("bank 0 fill=1 colour=3", "unknown option"),
        ("bank 0 fill=1 extra", "unexpected argument"),
        ("reset 64by48", "size must be WxH"),
        ("lut sideways 0 0 fn=zero", "lut kind must be"),
        ("lut input 0 0", "exactly one of"),
        ("lut input 0 0 fn=sine", "fn must be one of"),
        ("lut input 0 0 fn=const", "needs a value"),
        ("lut input 0 0 values=1,,2", "empty item"),
        ("selector 0 0 nowhere 1", "selector source"),
        ("selector 0 0 pair 1", "missing low bank"),
        ("alu 0 mul", "alu op"),
        ("alu 0 add shift=16", "shift=16 not in 0..15"),
        ("route 0 writeback 1", "missing bank"),
        ("display banks 1 2", "missing bank B"),
        ("readframe file=x.jpg", ".png or .npy"),
        ("expect frame", "needs crc"),
        ("expect frame crc=xyz", "hexadecimal"),
        ("expect error NOPE", "error code must be one of"),
        ("expect error-rms<0.5", "unknown expectation"),
        ("expect", "missing"),
        ("sun 10", "missing elevation"),
        ("sun 10 91", "elevation 91.0 not in -90..90"),
        ("sun ten 10", "azimuth must be a number"),
        ("time noon", "ISO 8601"),
        ("place 91 0", "out of range"),
        ("haze -3", "> 0 km"),
        ("haze nan", "NaN"),
        ("method fastest", "method must be one of"),
        ("shadows yes", "shadows must be one of on|off"),
        ("skylight", "skylight: missing on|off"),
        ("albedo 1.5", "0..1"),
        ("snapshot", "missing file"),
        ("scene", "missing scene"),
        ("commit now", "unexpected argument"),
        ("echo 'unterminated", "cannot split"),
    ],
)
def test_malformed_lines_raise_with_the_line_number(text: str, message: str) -> None:
    with pytest.raises(ScriptError, match=message) as info:
        parse_script("# ok\ncommit\n" + text + "\ncommit\n")
    assert info.value.line == 3
    assert str(info.value).startswith("line 3: ")


def test_expect_error_needs_a_command_after_it() -> None:
    with pytest.raises(ScriptError, match="followed by the command") as info:
        parse_script("commit\nexpect error OUT_OF_RANGE\n")
    assert info.value.line == 2
    with pytest.raises(ScriptError, match="followed by the command"):
        parse_script("expect error OUT_OF_RANGE\nexpect frame crc=0\n")


def test_the_first_bad_line_is_the_one_reported() -> None:
    with pytest.raises(ScriptError) as info:
        parse_script("commit\nbogus\nalso bogus\n")
    assert info.value.line == 2


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 5), st.integers(-32768, 32767)), min_size=1, max_size=8))
def test_values_with_repeats_expand(items: list[tuple[int, int]]) -> None:
    text = ",".join(f"{n}*{v}" if n > 1 else str(v) for n, v in items)
    expected = tuple(v for n, v in items for _ in range(n))
    assert parse_values(text) == expected


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet=st.characters(codec="ascii", exclude_characters="\n\r"), max_size=40))
def test_any_line_parses_or_raises_a_script_error(text: str) -> None:
    try:
        parse_line(text, 1)
    except ScriptError as exc:
        assert exc.line == 1


def test_every_parsed_line_is_written_back_to_an_equivalent_line() -> None:
    from station.sessions.runner import example_names, load_script
    from station.sessions.writer import format_step

    lines = [
        line for name in example_names() for line in load_script(f"example:{name}")[0].splitlines()
    ]
    lines += [
        "lut input 0 1 offset=3 values=1,1,1,1,2,-3,-3",
        "lut output 1 2 fn=ramp scale=-0.5 bias=255 entries=4096",
        "selector 1 0 pair 3 4",
        "selector 1 1 previous 2",
        "route 1 writeback 2 6",
        "display banks 1 2 3",
        "reset",
        "bank 1 ramp axis=xy",
        "bank 2 file='a b.npy'",
        "albedo 0.5,0.25,1",
        "scene x.npz albedo=0.1,0.2,0.3",
        "time 2026-06-21T12:00:30-04:00",
        "haze 12.5",
        "expect error 4",
        "echo a # b",
        "expect error-p99<=2 error-max<=3.5",
        "readframe file=f.npy",
        "method multipass",
        "shadows off",
        "skylight on",
    ]
    for line in lines:
        step = parse_line(line)
        if step is None:
            continue
        again = parse_line(format_step(step.method, step.kwargs))
        assert again is not None, line
        assert (again.method, again.kwargs) == (step.method, step.kwargs), line
