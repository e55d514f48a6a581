"""Every command of the README's "Using it" block runs, as a newcomer would type it.

The block is parsed from README.md, so the README cannot drift from the programs. Each
command runs in a fresh temporary folder (its relative output paths land there) with the
installed ``station`` and ``devicesim`` scripts; ``/dev/pts/N`` becomes the port of a
``devicesim serve`` this test starts with the README's own options, and ``--quick`` is
added where a command has it. The test asserts exit status 0 and that every file the
command names as an output exists.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from station.transport.device_process import DeviceProcess

README = Path(__file__).resolve().parent.parent / "README.md"
BIN = Path(sys.executable).parent
PTY = "/dev/pts/N"
#: Options whose value is a file the command writes.
OUTPUT_OPTIONS = ("--out", "--report", "--json", "--screenshot")
#: Commands that take ``--quick`` (a short run of the same work).
QUICK = (("station", "bench"), ("station", "report"))
#: Commands that run until stopped get a bound instead: ``(words, extra arguments)``.
BOUNDED = {("station", "trackball"): ("--count", "3")}
COMMAND_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class Command:
    """One command line of the block: its environment prefix and its words."""

    line: int
    env: dict[str, str]
    argv: list[str]

    def __str__(self) -> str:
        return f"README line {self.line}: {shlex.join(self.argv)}"


def using_it_commands(text: str) -> list[Command]:
    """The commands of the first ``sh`` block under "## Using it" (continuations joined)."""
    lines = text.splitlines()
    start = lines.index("## Using it")
    first = next(i for i in range(start, len(lines)) if lines[i].startswith("```sh"))
    commands: list[Command] = []
    pending, at = "", 0
    for number in range(first + 1, len(lines)):
        raw = lines[number]
        if raw.startswith("```"):
            break
        if not pending:
            at = number + 1
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        words = shlex.split(pending + raw, comments=True)
        pending = ""
        env: dict[str, str] = {}
        while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0]):
            key, _, value = words.pop(0).partition("=")
            env[key] = value
        if words:
            commands.append(Command(at, env, words))
    return commands


#: Benchmarks whose ``--quick`` run a test of their own already makes (the same command, with
#: its JSON checked): run once, not twice.
COVERED = {
    ("station", "bench", "accuracy"): "tests/station/apps/bench/test_accuracy.py",
    ("station", "bench", "stress"): "tests/station/apps/bench/test_stress.py",
    ("station", "bench", "scale"): "tests/station/apps/bench/test_scale.py",
    ("station", "bench", "shadows"): "tests/station/apps/bench/test_shadows.py",
}


def skip_reason(cmd: Command) -> str | None:
    """Why a command cannot run here, or None."""
    if any(w.startswith("/dev/tty") for w in cmd.argv):
        return "needs a real serial trackball (hardware)"
    covered = COVERED.get(tuple(cmd.argv[:3]))
    if covered is not None:
        assert (README.parent / covered).is_file(), covered
        return f"its --quick run is {covered}"
    if cmd.argv[:2] == ["devicesim", "serve"]:
        return "serves until Ctrl-C; the test starts this same server and uses its port"
    return None


def prepared(cmd: Command, port: str) -> list[str]:
    """The words to run: the installed script, the test's port, ``--quick``, a bound."""
    argv = [port if w == PTY else w for w in cmd.argv]
    argv[0] = str(BIN / argv[0])
    key = (cmd.argv[0], cmd.argv[1])
    if key in QUICK and "--quick" not in argv:
        argv.append("--quick")
    if key in BOUNDED and BOUNDED[key][0] not in argv:
        argv += BOUNDED[key]
    return argv


def outputs(argv: list[str]) -> list[str]:
    """The files the command says it writes (an option's value that is not an option)."""
    found = []
    for option, value in zip(argv, argv[1:], strict=False):
        if option in OUTPUT_OPTIONS and not value.startswith("-"):
            found.append(value)
    return found


@pytest.fixture(scope="module")
def serve() -> Iterator[DeviceProcess]:
    """The README's ``devicesim serve`` line, started the way the test suite starts one."""
    line = next(
        c for c in using_it_commands(README.read_text()) if c.argv[:2] == ["devicesim", "serve"]
    )
    opts = dict(zip(line.argv[2::2], line.argv[3::2], strict=False))
    with DeviceProcess.start(
        profile=opts.get("--profile", "gmr270"), timing=opts.get("--timing", "fast")
    ) as proc:
        yield proc


def test_the_block_is_found_and_names_both_programs() -> None:
    commands = using_it_commands(README.read_text())
    assert len(commands) >= 15
    assert {c.argv[0] for c in commands} == {"station", "devicesim"}
    assert any(PTY in c.argv for c in commands)


COMMANDS = using_it_commands(README.read_text())
#: The benchmarks and the report take 5-35 s each even with --quick (about 90 s together,
#: two thirds of the block): marked slow, so ``-m "not slow"`` runs the rest in under a minute.
SLOW = (("station", "bench"), ("station", "report"))


def _param(cmd: Command) -> object:
    marks = [pytest.mark.slow] if (cmd.argv[0], cmd.argv[1]) in SLOW else []
    return pytest.param(cmd, id=" ".join(cmd.argv[:3]), marks=marks)


@pytest.mark.integration
@pytest.mark.parametrize("cmd", [_param(c) for c in COMMANDS])
def test_every_readme_command_runs(
    cmd: Command, serve: DeviceProcess, tmp_path_factory: pytest.TempPathFactory
) -> None:
    reason = skip_reason(cmd)
    if reason is not None:
        pytest.skip(reason)
    # one folder for the whole block: a later command reads what an earlier one wrote
    # (scene info j.scene after scene build)
    cwd = tmp_path_factory.getbasetemp() / "readme"
    cwd.mkdir(exist_ok=True)
    argv = prepared(cmd, serve.port)
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", **cmd.env}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    done = subprocess.run(
        argv,
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
        check=False,
    )
    assert done.returncode == 0, f"{cmd}\nexit {done.returncode}\n{done.stderr[-2000:]}"
    for name in outputs(argv):
        assert (cwd / name).exists(), f"{cmd}: {name} was not written"
    assert serve.alive, serve.stderr_text()
