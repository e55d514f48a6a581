"""Every shipped example script, and a recorded replay, through a real pty and device server."""

from __future__ import annotations

from pathlib import Path

import pytest

from station.apps.cli import main
from station.sessions import Session, load_script, run_text
from station.sessions.runner import example_names

pytestmark = pytest.mark.integration


# low_sun's sky-view reference on the whole Jacksboro scene takes about 10 s: it runs on
# a corner of the scene in test_shadows_pty.py.
@pytest.mark.parametrize("name", [n for n in example_names() if n != "low_sun"])
def test_example_script_runs(name: str, tmp_path: Path) -> None:
    text, folder = load_script(f"example:{name}")
    with Session.open(input_dir=folder, output_dir=tmp_path) as session:
        result = run_text(text, session, out=None)
    assert result.steps == sum(1 for line in text.splitlines() if line.split("#", 1)[0].strip())
    assert result.stats.bytes_sent > 0
    for line in text.splitlines():
        words = line.split("#", 1)[0].split()
        if words[:1] == ["snapshot"] or (words[:1] == ["readframe"] and len(words) > 1):
            target = words[1].removeprefix("file=")
            assert (tmp_path / target).stat().st_size > 0


def test_replay_on_a_fresh_device_is_bit_identical(tmp_path: Path) -> None:
    text, _ = load_script("example:lowlevel_ramp")
    with Session.open(output_dir=tmp_path) as first:
        recorded = run_text(text, first, record=True, out=None)
    assert recorded.recorded is not None and len(recorded.crcs) >= 5
    # The recording carries every frame's CRC as an expect line, so running it on a fresh
    # device compares each frame with the first run's and stops at the first difference;
    # in faithful timing (a commit waits for the next vertical blank) the bytes are the same.
    with Session.open(output_dir=tmp_path, timing="faithful") as second:
        replay = run_text(recorded.recorded, second, out=None)
    assert replay.steps == recorded.steps + sum(
        line.endswith("# recorded") for line in recorded.recorded.splitlines()
    )


def test_station_run_stops_at_the_failed_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "bad.script"
    script.write_text("reset 16x16\ncommit\n\nexpect frame crc=0x12345678\nstatus\n")
    assert main(["run", str(script), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 4:" in err[0] and "crc=12345678" in err[0]


def test_station_run_prints_a_summary_and_records(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    record = tmp_path / "rec.script"
    assert (
        main(["run", "example:lowlevel_ramp", "--out", str(tmp_path), "--record", str(record)]) == 0
    )
    out = capsys.readouterr().out
    assert "commands" in out and "bytes sent" in out and "frames read" in out
    assert record.read_text().count("expect frame crc=") >= 5
    assert main(["run", str(record), "--out", str(tmp_path)]) == 0


def test_station_run_refuses_a_malformed_script_before_starting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "bad.script"
    script.write_text("commit\nbank 0 fill=300\n")
    assert main(["run", str(script), "--port", "/nonexistent/port"]) == 2
    assert "line 2:" in capsys.readouterr().err
