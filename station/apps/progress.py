"""Progress of a long command on the terminal, and silence everywhere else.

Every program that takes more than about a second reports its steps through
:func:`progress`: a bar on stderr when stderr is a terminal, nothing when it is piped, in
CI or under tests, so machine-readable stdout and captured output stay clean.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:  # rich is imported only when a bar is shown: ``--help`` stays quick
    from rich.progress import Progress, TaskID

__all__ = ["Tracker", "progress", "enabled"]


def enabled(stream: TextIO | None = None) -> bool:
    """Whether progress is shown: ``stream`` (stderr) is a terminal and not in CI."""
    stream = sys.stderr if stream is None else stream
    if os.environ.get("CI") or os.environ.get("STATION_NO_PROGRESS"):
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


class Tracker:
    """One task's progress: ``advance`` after each step, ``note`` to say what runs now."""

    def __init__(self, bar: Progress | None, task: TaskID | None) -> None:
        self._bar = bar
        self._task = task

    def advance(self, steps: int = 1, note: str | None = None) -> None:
        if self._bar is not None and self._task is not None:
            if note is None:
                self._bar.advance(self._task, steps)
            else:
                self._bar.update(self._task, advance=steps, note=note)

    def note(self, text: str) -> None:
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, note=text)

    def total(self, steps: int) -> None:
        """Change the number of steps (when it is known only once under way)."""
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, total=steps)


@contextmanager
def progress(
    description: str, total: int | None = None, *, stream: TextIO | None = None
) -> Iterator[Tracker]:
    """A progress bar of ``total`` steps on ``stream`` (stderr) if it is a terminal.

    The bar is transient: it disappears when the block ends, so what the command prints
    on stdout (a table, as it goes) stays readable.
    """
    stream = sys.stderr if stream is None else stream
    if not enabled(stream):
        yield Tracker(None, None)
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[note]}"),
        console=Console(file=stream),
        transient=True,
        # prints to stdout go above the bar only where stdout is the same terminal: a
        # piped stdout (a table, JSON) must stay on stdout
        redirect_stdout=sys.stdout.isatty(),
        redirect_stderr=False,
    )
    with bar:
        task = bar.add_task(description, total=total, note="")
        yield Tracker(bar, task)
