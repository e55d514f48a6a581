"""``station start``: the console where a person can see it, else the headless demo without
Qt; the simulated trackball's script sweeps the sun along its path through the day."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from devicesim.trackball import parse_script
from station.apps.console import default_aspect
from station.apps.start import day_sweep_script, live_display
from station.operator.mapping import Mode, OperatorState, TrackballMapping
from station.physics.sun import sun_position


@pytest.mark.parametrize(
    ("env", "live"),
    [
        ({"DISPLAY": ":0"}, True),
        ({"WAYLAND_DISPLAY": "wayland-0"}, True),
        ({"DISPLAY": ":0", "QT_QPA_PLATFORM": "offscreen"}, False),
        ({}, False),
    ],
)
def test_live_display_needs_a_screen_a_person_sees(
    monkeypatch: pytest.MonkeyPatch, env: dict[str, str], live: bool
) -> None:
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert live_display() is live


def test_the_day_sweep_goes_from_morning_to_evening_along_the_suns_path() -> None:
    import argparse

    args = argparse.Namespace(
        sun_az=None, sun_el=None, time=None, lat=None, lon=None, visibility=float("inf"),
        albedo="constant", colour=(1.0, 1.0, 1.0), monochrome=False, no_shading=False,
        method="auto",
    )  # fmt: skip
    state = OperatorState.of(default_aspect(args))
    assert state.mode is Mode.DATETIME  # the console's default: x rolls the time of day
    mapping = TrackballMapping()
    elevations = []
    for step in parse_script(day_sweep_script()):
        state = mapping.mouse(state, step.event)
        assert state.mode is Mode.DATETIME
        # the sun stays on its path: the aspect is given by time and place
        assert state.aspect.time == state.when and state.aspect.lat is not None
        elevations.append(sun_position(state.when, *state.place).elevation)
    assert elevations[0] < 15.0  # rolled back to the morning first
    assert max(elevations) > 70.0  # through noon at the solstice
    assert elevations[-1] < 15.0  # and on to the evening
    assert elevations.index(max(elevations)) not in (0, len(elevations) - 1)


def test_without_a_display_it_runs_the_headless_demo_without_qt(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}  # fmt: skip
    code = (
        "import sys; from station.apps.cli import main; rc = main(['start', '--out', sys.argv[1]]);"
        " print('QT' if any(m.startswith(('PySide6', 'pyqtgraph')) for m in sys.modules)"
        " else 'NOQT'); sys.exit(rc)"
    )
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env,
                            capture_output=True, text=True, timeout=240)  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith("NOQT")
    assert "no display here" in result.stderr and "station start" in result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] and (tmp_path / "day.png").exists()
