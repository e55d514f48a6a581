"""``station run SCRIPT``: run a session script against a device, print a summary.

Without ``--port`` the command starts its own ``devicesim serve`` and stops it afterwards.
A malformed script or a failed expectation is a ``ScriptError``: the CLI prints it as one
line with the script's line number and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from station.apps.arguments import PROFILE_NAMES, profile_help
from station.errors import ScriptError
from station.files.atomic import write_text
from station.sessions.api import Session
from station.sessions.parser import parse_script
from station.sessions.runner import example_names, load_script, run_text

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "run",
        help="run a session script against a device",
        description="Run a session script (format: station/sessions/FORMAT.md). SCRIPT is a "
        "path or example:NAME for a shipped example "
        f"({', '.join(example_names())}).",
    )
    p.add_argument("script", metavar="SCRIPT", help="script file, or example:NAME")
    p.add_argument("--port", help="the device's serial port or URL (default: start a devicesim)")
    p.add_argument(
        "--profile", default="gmr270", choices=PROFILE_NAMES, help=profile_help("gmr270")
    )
    p.add_argument(
        "--timing", default="fast", choices=("fast", "faithful"), help="timing of a device we start"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("."),
        help="folder for relative output paths (snapshots, read frames)",
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="FILE",
        help="write the script with the measured frame CRCs as expect lines (a replaced "
        "expectation's comment becomes '# recorded')",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="print each command")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    text, folder = load_script(args.script)
    try:
        parse_script(text)  # a malformed script fails before a device is started
        with Session.open(
            args.port,
            profile=args.profile,
            timing=args.timing,
            input_dir=folder,
            output_dir=args.out,
        ) as session:
            result = run_text(text, session, record=args.record is not None, verbose=args.verbose)
    except ScriptError as exc:  # "line 7: ..." becomes "demo.script line 7: ..."
        raise ScriptError(f"{args.script} {exc}" if exc.line else f"{args.script}: {exc}") from None
    if args.record is not None and result.recorded is not None:
        write_text(args.record, result.recorded)
    print(f"{args.script}: {result.summary()}", file=sys.stdout)
    return 0
