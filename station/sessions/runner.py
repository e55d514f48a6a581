"""Run a parsed session script on a ``Session``: dispatch each step, stop at the first failure.

The runner holds no device logic: every step is ``getattr(session, step.method)(**kwargs)``.
It adds what only a script has: line numbers on every failure, ``expect error`` wrapping
the step after it, printed output for ``status`` and ``echo``, and *recording*: after each
step that may change the picture it can read the frame's CRC and write it back into the
script as an ``expect frame crc=...`` line, so the recorded script replays to bit-identical
frames or stops at the first line that does not.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from protocol.commands import StatusReply
from station.controller import UpdateReport
from station.errors import ScriptError, StationError
from station.sessions.api import Session, SessionStats
from station.sessions.parser import FRAME_CHANGING, Step, parse_script

__all__ = ["RunResult", "run_steps", "run_text", "load_script", "example_names"]


@dataclass
class RunResult:
    """What a script run did."""

    steps: int  #: script commands carried out
    stats: SessionStats
    elapsed_s: float
    crcs: list[tuple[int, int]] = field(default_factory=list)  #: (line, frame crc), recorded
    updates: list[UpdateReport] = field(default_factory=list)  #: the station's reports
    recorded: str | None = None  #: the script with its recorded ``expect frame`` lines
    asked_status: bool = False  #: the script ran ``status`` (so the device frame is known)

    def summary(self) -> str:
        """One line; the device's frame counter only when the script asked for a status."""
        s = self.stats
        frame = f"device frame {s.device_frame}, " if self.asked_status else ""
        return (
            f"{self.steps} commands, {s.bytes_sent} bytes sent, {s.bytes_received} received, "
            f"{s.frames_read} frames read, {frame}"
            f"{s.updates} aspect updates, {self.elapsed_s:.2f} s"
        )


def _describe(step: Step, value: object) -> str | None:
    """The line a step prints, if it prints one."""
    if step.method == "status" and isinstance(value, StatusReply):
        return (
            f"status: frame {value.frame} crc={value.frame_crc:08x} pending={value.pending} "
            f"committing={value.committing} errors={value.errors}"
        )
    if step.method == "echo":
        return str(value)
    return None


def _call(session: Session, step: Step, refusal: Step | None = None) -> object:
    """Dispatch one step; any failure becomes a ``ScriptError`` carrying the step's line."""
    try:
        if refusal is None:
            return getattr(session, step.method)(**step.kwargs)
        with session.expect_refusal(refusal.kwargs["code"]):
            return getattr(session, step.method)(**step.kwargs)
    except ScriptError as exc:
        if exc.line is not None:
            raise
        raise ScriptError(f"{step.command}: {exc}", step.line) from None
    except (StationError, OSError, ValueError) as exc:
        raise ScriptError(f"{step.command}: {exc}", step.line) from exc


def _frame_crc(session: Session, step: Step) -> int:
    """The displayed frame's CRC, a failure reported at ``step``'s line."""
    crc = _call(session, Step(step.line, step.command, "frame_crc"))
    assert isinstance(crc, int)
    return crc


def run_steps(
    steps: list[Step],
    session: Session,
    *,
    record: bool = False,
    out: Callable[[str], object] | None = print,
    verbose: bool = False,
) -> RunResult:
    """Carry out ``steps`` on ``session``; a failed step raises ``ScriptError`` with its line.

    With ``record``, ``expect frame`` steps are not checked but measured, and so is the
    frame after every ``commit``, ``pass`` and aspect update not already followed by one;
    the ``(line, crc)`` pairs are collected in ``RunResult.crcs``.
    """
    started = time.perf_counter()
    crcs: list[tuple[int, int]] = []
    refusal: Step | None = None
    done = 0
    following = {a.line: b for a, b in zip(steps, steps[1:], strict=False)}
    for step in steps:
        if record and step.method == "expect_frame":
            crcs.append((step.line, _frame_crc(session, step)))
            done += 1
            continue
        if step.method == "expect_refusal":
            refusal = step
            done += 1
            continue
        if verbose and out is not None:
            out(f"{step.line:4d}: {step.text}")
        updates_before = len(session.updates)
        value = _call(session, step, refusal)
        refusal = None
        done += 1
        text = _describe(step, value)
        if text is not None and out is not None:
            out(text)
        next_step = following.get(step.line)
        if (
            record
            and (step.method in FRAME_CHANGING or len(session.updates) > updates_before)
            and (next_step is None or next_step.method != "expect_frame")
        ):
            crcs.append((step.line, _frame_crc(session, step)))
    return RunResult(
        steps=done,
        stats=session.stats,
        elapsed_s=time.perf_counter() - started,
        crcs=crcs,
        updates=list(session.updates),
        asked_status=any(s.method == "status" for s in steps[:done]),
    )


_CRC = re.compile(r"(crc=)(0x)?([0-9a-fA-F]+)")


def _rewrite_expectation(line: str, crc: int) -> str:
    """An ``expect frame`` line with ``crc``; a changed value drops the line's old comment
    (it described the replaced expectation) for ``# recorded``."""
    found = _CRC.search(line)
    if found is not None and int(found.group(3), 16) == crc:
        return line  # unchanged: the line and its comment stay as they were
    code = line.split("#", 1)[0].rstrip()
    new = _CRC.sub(rf"\g<1>0x{crc:08x}", code, count=1)
    return f"{new}  # recorded" if "#" in line else new


def record_script(text: str, steps: list[Step], crcs: list[tuple[int, int]]) -> str:
    """``text`` with the measured CRCs: old ``expect frame`` lines rewritten, new ones added."""
    rewrite = {s.line for s in steps if s.method == "expect_frame"}
    after: dict[int, list[int]] = {}
    for number, crc in crcs:
        after.setdefault(number, []).append(crc)
    lines: list[str] = []
    for number, text_line in enumerate(text.splitlines(), start=1):
        if number in rewrite:
            lines.append(_rewrite_expectation(text_line, after.pop(number)[0]))
            continue
        lines.append(text_line)
        lines.extend(f"expect frame crc=0x{c:08x}  # recorded" for c in after.get(number, []))
    return "\n".join(lines) + "\n"


def run_text(
    text: str,
    session: Session,
    *,
    record: bool = False,
    out: Callable[[str], object] | None = print,
    verbose: bool = False,
) -> RunResult:
    """Parse and run a whole script (nothing is sent when a line is malformed)."""
    steps = parse_script(text)
    result = run_steps(steps, session, record=record, out=out, verbose=verbose)
    if record:
        result.recorded = record_script(text, steps, result.crcs)
    return result


def example_names() -> list[str]:
    """The example scripts shipped with the package (``station run example:NAME``)."""
    folder = resources.files(__package__).joinpath("examples")
    return sorted(
        p.name.removesuffix(".script") for p in folder.iterdir() if p.name.endswith(".script")
    )


def load_script(source: str) -> tuple[str, Path]:
    """A script's text and the folder its relative input paths start from.

    ``source`` is a path, or ``example:NAME`` for a script shipped with the package.
    """
    if source.startswith("example:"):
        name = source.removeprefix("example:")
        folder = resources.files(__package__).joinpath("examples")
        entry = folder.joinpath(f"{name}.script")
        if not entry.is_file():
            raise ScriptError(f"no example script {name!r} (known: {', '.join(example_names())})")
        return entry.read_text(), Path(str(folder))
    path = Path(source)
    try:
        return path.read_text(), path.parent
    except OSError as exc:
        raise ScriptError(f"cannot read the script {source}: {exc.strerror}") from None
