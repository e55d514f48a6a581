"""The ``station`` command line: one subcommand per job, errors as one line and an exit code.

Each subsystem registers its own subcommands (a ``register(subparsers)`` function in the
modules listed in ``_COMMAND_MODULES``), so this file only wires them together.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from station.apps.arguments import StationParser
from station.errors import StationError

# Importing ``station.apps`` (this module's package) has pinned OpenBLAS to one thread before
# any subcommand imports NumPy.

_COMMAND_MODULES = (
    "station.apps.ident",  # ident
    "station.apps.sun",  # sun
    "station.apps.scene",  # shade, scene build/info/quality
    "station.apps.render",  # render
    "station.apps.run",  # run
    "station.apps.figures",  # figures
    "station.apps.demo",  # demo
    "station.apps.start",  # start: the console, or the demo without a display
    "station.apps.console",  # console (Qt imported only when it runs)
    "station.apps.report",  # report
    "station.apps.trackball",  # trackball
    "station.apps.bench.cli",  # bench device, scene, physics
)


def build_parser() -> argparse.ArgumentParser:
    parser = StationParser(
        prog="station",
        description="Host of the aspect-simulation station: scenes, physics, device programs.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not (name == exc.name or name.startswith(exc.name + ".")):
                raise
            continue  # subsystem not installed in this build
        module.register(sub)
    return parser


def command_name(args: argparse.Namespace) -> str:
    """``station scene build``: the program, its command and the command's action, if any."""
    words = ["station", str(args.command)]
    words += [str(v) for k, v in vars(args).items() if k.endswith("_command") and v]
    return " ".join(words)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; each subcommand sets ``func(args) -> int`` via ``set_defaults``.

    Every failure is one line on stderr and an exit status, never a traceback: a refused
    argument (argparse's error, status 2: returned, not raised), the station's errors, a
    file or value refused, memory that cannot be had, and a numerical failure.  A
    RuntimeWarning (NumPy's overflow, invalid value, complex cast) is raised as an error,
    so a computation that went non-finite fails instead of writing NaN.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a refused argument (one line, status 2) or --help (0)
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    where = command_name(args)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            return int(args.func(args) or 0)
    except StationError as exc:
        print(f"{where}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return 130
    except (OSError, ValueError) as exc:
        print(f"{where}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:
        print(f"{where}: error: out of memory ({exc})", file=sys.stderr)
        return 2
    except (ArithmeticError, RuntimeWarning) as exc:
        print(
            f"{where}: error: numerical failure ({exc}): an input is out of "
            "the range this computation can take",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())
