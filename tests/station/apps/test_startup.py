"""Start-up: a command imports only what it uses, and the lazy table matches the modules."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from station.apps import cli

_HEAVY = ("matplotlib", "scipy", "skimage", "serial", "PySide6", "station.scene.bundle")

_PROBE = """
import json, sys
from station.apps.cli import main
status = main(sys.argv[1:])
sys.stdout.flush()
print(json.dumps({"status": status, "modules": sorted(sys.modules)}))
"""


def _imports(*argv: str) -> tuple[int, set[str], str]:
    """Run ``station ARGV`` in a fresh interpreter: exit status, modules loaded, stdout."""
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, timeout=60
    )
    *text, last = done.stdout.strip().splitlines()
    result = json.loads(last)
    return int(result["status"]), set(result["modules"]), "\n".join(text)


def _loaded(modules: set[str], package: str) -> bool:
    return any(m == package or m.startswith(package + ".") for m in modules)


def test_sun_imports_neither_matplotlib_nor_scipy_nor_the_link() -> None:
    status, modules, out = _imports(
        "sun", "--lat", "46.5", "--lon", "7", "--time", "2024-06-21T12:00", "--json"
    )
    assert status == 0 and set(json.loads(out)) == {"azimuth", "elevation"}
    loaded = [p for p in _HEAVY if _loaded(modules, p)]
    assert not loaded, f"station sun imported {loaded}"


def test_help_imports_no_command_module() -> None:
    status, modules, out = _imports("--help")
    assert status == 0
    for word, _ in (e for entries in cli._LAZY.values() for e in entries):
        assert word in out
    assert not [m for m in cli._COMMAND_MODULES if m in modules]
    assert not [p for p in _HEAVY if _loaded(modules, p)]


def _choices(
    parser: argparse.ArgumentParser,
) -> argparse._SubParsersAction[argparse.ArgumentParser]:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def test_lazy_table_matches_what_the_modules_register() -> None:
    full = _choices(cli.build_parser())
    registered = [(a.dest, a.help) for a in full._choices_actions]
    listed = [e for name in cli._COMMAND_MODULES for e in cli._LAZY.get(name, ())]
    assert listed == registered  # same commands, same order, same help
    lazy = _choices(cli.build_parser("sun", lazy=True))
    assert [(a.dest, a.help) for a in lazy._choices_actions] == registered


@pytest.mark.parametrize("word", ["sun", "nonsense"])
def test_lazy_parser_parses_its_command_and_refuses_others(word: str) -> None:
    parser = cli.build_parser(word, lazy=True)
    if word == "sun":
        args = parser.parse_args(["sun", "--lat", "1", "--lon", "2", "--time", "2024-01-01"])
        assert args.command == "sun" and callable(args.func)
    else:  # an unknown word builds the whole parser, whose error names the choices
        assert cli.main([word]) == 2
