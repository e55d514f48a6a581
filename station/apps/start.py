"""``station start``: the main job, as the README's quick start runs it.

With a display, the operator console on the built-in scene with its simulated device and
simulated trackball: in the console's date-and-time mode (its default) the trackball rolls
the time of day back to the morning and then sweeps the sun along its path to the evening,
then lies still and the operator takes over.  Without one (no
``DISPLAY`` or ``WAYLAND_DISPLAY``, or ``QT_QPA_PLATFORM=offscreen``), the headless demo
(``station demo``) and a line on how to see it live.  Qt is imported only on the console
path.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["register", "live_display", "day_sweep_script"]

#: Trackball counts: 2 minutes of local time per count in date-and-time mode
#: (``station.operator.mapping.TrackballMapping``): back 3.5 h to the morning, then 14 h on.
_BACK_COUNTS = -105
_STEP_COUNTS = 3
_STEPS = 140
_STEP_S = 0.1


def live_display() -> bool:
    """Whether a window can be shown to a person here (offscreen drawing does not count)."""
    if os.environ.get("QT_QPA_PLATFORM", "").startswith("offscreen"):
        return False
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def day_sweep_script() -> str:
    """A ``devicesim trackball --script``: x rolls the time of day (date-and-time mode) back
    to the morning, then across the day in small steps."""
    lines = ["# station start: a day, then the operator", f"0.3 {_BACK_COUNTS} 0 -"]
    t = 1.0
    for _ in range(_STEPS):
        lines.append(f"{t:.2f} {_STEP_COUNTS} 0 -")
        t += _STEP_S
    return "\n".join(lines) + "\n"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "start",
        help="the main job: the console with a simulated trackball, or the headless demo",
        description="With a display: open the operator console on the built-in scene, a "
        "simulated device and a simulated trackball that sweeps a day. Without one: run "
        "the headless demo (station demo) into --out.",
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="headless demo folder")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from station.apps.cli import build_parser

    if not live_display():
        print("station start: no display here: running the headless demo "
              f"(station demo --out {args.out}); on a machine with a display, "
              "`station start` opens the live console", file=sys.stderr)  # fmt: skip
        demo = build_parser().parse_args(["demo", "--out", str(args.out)])
        return int(demo.func(demo) or 0)
    with tempfile.TemporaryDirectory(prefix="station-start-") as folder:
        script = Path(folder) / "day.trackball"
        script.write_text(day_sweep_script())
        console = build_parser().parse_args(["console", "--trackball", f"sim:{script}"])
        return int(console.func(console) or 0)
