"""The trackball end to end over real ptys: ``devicesim trackball`` -> ``TrackballReader``
-> events, and ``station trackball`` printing one JSON line per packet of a script."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.trackball import NEED_DATA, MouseDecoder, MouseEvent, MouseProtocol, encode
from station.apps.cli import main as station_main
from station.transport.device_process import TrackballProcess
from station.transport.trackball import TrackballGoneError, TrackballReader

pytestmark = pytest.mark.integration

SCRIPT = """\
# t    dx    dy  buttons
0.00    5    -3
0.02    0     0  L
0.04  300    40  L      # a large drag: several packets
0.06    0     0  -
0.08  -17    -9  R
0.10    0     0  -
"""
WAIT_S = 10.0


def _middle_script(protocol: MouseProtocol) -> str:
    extra = "0.12 2 2 M\n0.14 0 0 -\n" if protocol is not MouseProtocol.MICROSOFT else ""
    return SCRIPT + extra


def expected(protocol: MouseProtocol, script: str) -> list[MouseEvent]:
    """The events the script's packets decode to (a large move as several packets)."""
    from devicesim.trackball import parse_script  # the test may know both ends

    decoder = MouseDecoder(protocol)
    for step in parse_script(script):
        decoder.receive_data(encode(protocol, step.event))
    decoder.idle()
    out = []
    while (event := decoder.next_event()) is not NEED_DATA:
        assert isinstance(event, MouseEvent)
        out.append(event)
    return out


@pytest.fixture
def script_file(tmp_path: Path) -> Path:
    return tmp_path / "moves.txt"


_CASES = [
    pytest.param(p, fast, detect, id=f"{p.value}-{'fast' if fast else 'paced'}-{how}")
    for p in MouseProtocol
    for fast, detect, how in (
        (True, False, "given"),
        (True, True, "detected"),
        (False, False, "given"),
    )
]


@pytest.mark.parametrize(("protocol", "fast", "detect"), _CASES)
def test_simulator_to_reader(
    protocol: MouseProtocol, fast: bool, detect: bool, script_file: Path
) -> None:
    text = _middle_script(protocol)
    script_file.write_text(text)
    want = expected(protocol, text)
    inbox: queue.Queue[MouseEvent] = queue.Queue()
    with TrackballProcess.start_trackball(
        protocol.value, script=str(script_file), fast=fast
    ) as sim:
        assert sim.protocol == protocol.value
        with TrackballReader.open(
            sim.port, None if detect else protocol, on_event=inbox.put
        ) as reader:
            got = [inbox.get(timeout=WAIT_S) for _ in want]
            assert got == want
            assert reader.protocol is protocol
            assert reader.decoder.garbage == 0
        assert sim.alive


def test_station_trackball_prints_the_scripts_packets(
    script_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    protocol = MouseProtocol.LOGITECH
    text = _middle_script(protocol)
    script_file.write_text(text)
    want = expected(protocol, text)
    with TrackballProcess.start_trackball("logitech", script=str(script_file), fast=True) as sim:
        code = station_main(["trackball", "--port", sim.port, "--count", str(len(want)), "--json"])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line) for line in lines] == [
        {"dx": e.dx, "dy": e.dy, "left": e.left, "middle": e.middle, "right": e.right} for e in want
    ]


def test_station_trackball_with_the_simulator_as_a_program(script_file: Path) -> None:
    protocol = MouseProtocol.MOUSESYSTEMS
    script_file.write_text(SCRIPT)
    want = expected(protocol, SCRIPT)
    args = [sys.executable, "-m", "station.apps.cli", "trackball", "--port", "sim"]
    args += ["--protocol", "mousesystems", "--script", str(script_file), "--fast"]
    args += ["--count", str(len(want)), "--json"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    got = [MouseEvent(**json.loads(line)) for line in done.stdout.splitlines()]
    assert got == want


def test_simulator_stops_on_sigterm_and_the_reader_reports_it_once() -> None:
    errors: queue.Queue[TrackballGoneError] = queue.Queue()
    events: queue.Queue[MouseEvent] = queue.Queue()
    sim = TrackballProcess.start_trackball("ms", pattern="circle")
    try:
        with TrackballReader.open(sim.port, on_event=events.put, on_error=errors.put) as reader:
            first = events.get(timeout=WAIT_S)  # the circle starts: detected, decoded
            assert isinstance(first, MouseEvent) and reader.protocol is MouseProtocol.MICROSOFT
            os.kill(sim.pid, signal.SIGTERM)
            assert sim.stop() == 0
            assert isinstance(errors.get(timeout=WAIT_S), TrackballGoneError)
            reader._thread.join(WAIT_S)
            assert errors.empty() and not reader.alive
    finally:
        sim.stop()
    assert not os.path.exists(sim.port)


def test_simulator_rejects_a_bad_script(script_file: Path) -> None:
    script_file.write_text("0.0 1 2 Q\n")
    args = [sys.executable, "-m", "devicesim", "trackball", "--protocol", "ms"]
    done = subprocess.run(
        [*args, "--script", str(script_file)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert "script line 1: buttons" in done.stderr
