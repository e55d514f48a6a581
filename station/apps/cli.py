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


#: The commands each module of ``_COMMAND_MODULES`` registers, with their one-line help, so
#: that ``station COMMAND`` imports only the module of COMMAND (``station sun`` needs
#: neither matplotlib nor SciPy nor the serial link) and ``station --help`` none of them.
#: Only a shortcut: a module missing here is always imported, and an unknown command word
#: builds the whole parser. tests/station/apps/test_startup.py checks it against the modules.
_LAZY: dict[str, tuple[tuple[str, str], ...]] = {
    "station.apps.ident": (
        ("ident", "identify the device on a serial port and print its profile as JSON"),
    ),
    "station.apps.sun": (("sun", "sun azimuth and apparent elevation for a place and time"),),
    "station.apps.scene": (
        ("shade", "gdaldem-style hillshade of a DEM (Horn's method, float64 reference)"),
        ("scene", "build or inspect a scene bundle"),
    ),
    "station.apps.render": (
        ("render", "render an aspect of a scene on the device and write a PNG"),
    ),
    "station.apps.run": (("run", "run a session script against a device"),),
    "station.apps.figures": (
        ("figures", "render the paper's Figures 4, 5 and 6 through the device"),
    ),
    "station.apps.demo": (
        ("demo", "sweep a day and a haze range on the built-in scene through the device"),
    ),
    "station.apps.start": (
        ("start", "the main job: the console with a simulated trackball, or the headless demo"),
    ),
    "station.apps.console": (
        ("console", "the operator console (Qt): monitor, aspect, link, error view, trackball"),
    ),
    "station.apps.report": (
        ("report", "error and update-cost tables of every case, coding and method"),
    ),
    "station.apps.trackball": (
        ("trackball", "print the packets a serial trackball sends (one line each)"),
    ),
    "station.apps.bench.cli": (("bench", "benchmarks"),),
}


def _command_word(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def build_parser(command: str | None = None, *, lazy: bool = False) -> argparse.ArgumentParser:
    """The ``station`` parser: every subcommand's module imported and registered, or with
    ``lazy`` only the module of ``command`` (the others appear by name and help alone)."""
    parser = StationParser(
        prog="station",
        description="Host of the aspect-simulation station: scenes, physics, device programs.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    known = {word for entries in _LAZY.values() for word, _ in entries}
    whole = not lazy or (command is not None and command not in known)
    for name in _COMMAND_MODULES:
        entries = _LAZY.get(name)
        if not whole and entries is not None and command not in {w for w, _ in entries}:
            for word, text in entries:
                sub.add_parser(word, help=text, add_help=False)
            continue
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
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_word(words), lazy=True)
    try:
        args = parser.parse_args(words)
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
