"""How every benchmark of the station measures, compares, prints and saves its figures.

The machines are shared and noisy, so no time stands alone: a subject is measured in turns
with its baseline (``take_turns``: one sample of each case per round, so every case meets
the same load), a figure is the median of its samples and a ratio is the median of the
per-round ratios (``paired_ratio``), not the ratio of the medians. Tables come from one
formatter (``table``, plain text or Markdown) and reports are written by one JSON writer
(``write_json``) that never leaves a half-written file. The BLAS thread count is pinned
once, by ``station.apps`` before NumPy is first imported; ``environment`` reports whether
that took effect.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from station.apps import BLAS_PINNED, BLAS_THREADS_VARIABLE
from station.apps.jsonout import write_json as write_json_file
from station.errors import StationError

__all__ = [
    "Samples",
    "cell",
    "environment",
    "median",
    "paired_ratio",
    "per_call_us",
    "percentile",
    "table",
    "take_turns",
    "blas_note",
    "timed",
    "write_json",
]

#: Samples per case name, in the order they were taken (one per round).
Samples = dict[str, list[float]]


def timed(fn: Callable[[], object]) -> Callable[[], float]:
    """``fn`` as a case for ``take_turns``: one call, its wall time in milliseconds."""

    def case() -> float:
        start = time.perf_counter()
        fn()
        return (time.perf_counter() - start) * 1e3

    return case


def take_turns(
    cases: Mapping[str, Callable[[], float]], repeats: int, *, warmup: bool = True
) -> Samples:
    """``repeats`` rounds in which every case gives one sample, in turn.

    A case returns its own figure (a time from ``timed``, or a rate it measured itself), so
    a subject and its baseline are sampled side by side and see the same load. With
    ``warmup`` each case runs once first, outside the samples (cold caches, imports).
    """
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, not {repeats}")
    if warmup:
        for case in cases.values():
            case()
    samples: Samples = {name: [] for name in cases}
    for _ in range(repeats):
        for name, case in cases.items():
            samples[name].append(float(case()))
    return samples


def median(values: Sequence[float]) -> float:
    """The median of ``values`` (a float even for integers)."""
    return float(statistics.median(values))


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values``, linearly interpolated (as NumPy)."""
    ordered = sorted(values)
    if not ordered:
        raise ValueError("no values")
    position = (len(ordered) - 1) * q / 100.0
    low = math.floor(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


def paired_ratio(subject: Sequence[float], baseline: Sequence[float]) -> float:
    """The median of the per-round ratios ``subject[i] / baseline[i]``."""
    if len(subject) != len(baseline) or not subject:
        raise ValueError("a paired ratio needs as many subject as baseline samples (> 0)")
    return median([a / b for a, b in zip(subject, baseline, strict=True)])


def per_call_us(fn: Callable[[], object], calls: int, repeats: int) -> float:
    """The time of one call (microseconds): median over ``repeats`` samples of ``calls`` calls.

    For calls too short to time one by one; the first call runs outside the samples.
    """
    fn()
    samples = timeit.repeat(fn, number=calls, repeat=repeats)
    return median(samples) / calls * 1e6


def environment() -> dict[str, Any]:
    """What the figures were measured on, and whether BLAS was pinned to one thread."""
    import numpy as np  # the station's programs import it anyway; here only for its version

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        BLAS_THREADS_VARIABLE: os.environ.get(BLAS_THREADS_VARIABLE),
        "blas_pinned": BLAS_PINNED,
    }


def blas_note() -> str | None:
    """The warning a table ends with when the BLAS pin came too late, else None."""
    if BLAS_PINNED:
        return None
    return (
        f"note: NumPy was imported before {BLAS_THREADS_VARIABLE}=1 was set; BLAS may use "
        "several threads"
    )


def cell(value: object) -> str:
    """One table cell: ``n/a`` for None, yes/NO for booleans, numbers to a useful precision.

    Strings are taken as they are, so a caller formats what needs a unit or a percentage.
    """
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, int):
        return f"{value:,}" if abs(value) >= 10_000 else str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value.is_integer() and abs(value) >= 1000:
            return f"{int(value):,}"
        return f"{value:,.3f}" if abs(value) < 100 else f"{value:,.1f}"
    return str(value)


def table(
    header: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    title: str | None = None,
    markdown: bool = False,
    indent: int = 2,
    align: str | None = None,
) -> str:
    """Rows under a header: plain text or Markdown.

    Cells go through ``cell``; a plain table is indented by ``indent`` under its ``title``,
    its columns aligned by ``align``, one ``l`` or ``r`` a column (default: the first
    left, the others right).
    """
    body = [[cell(v) for v in row] for row in rows]
    for row in body:
        if len(row) != len(header):
            raise ValueError(f"a row has {len(row)} cells for {len(header)} columns")
    align = align or "l" + "r" * (len(header) - 1)
    if len(align) != len(header) or set(align) - {"l", "r"}:
        raise ValueError(f"align needs one l or r for each of the {len(header)} columns")
    lines = [] if title is None else [title]
    if markdown:
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max([len(h)] + [len(row[i]) for row in body]) for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        parts = [
            c.ljust(w) if a == "l" else c.rjust(w)
            for c, w, a in zip(cells, widths, align, strict=True)
        ]
        return (" " * indent + "  ".join(parts)).rstrip()

    lines.append(line(header))
    lines += [line(row) for row in body]
    return "\n".join(lines)


def write_json(report: Mapping[str, Any], path: Path | None) -> None:
    """Write ``report`` as indented JSON at ``path`` (``--json``; nothing when None).

    The folder is created; the file appears whole or not at all (``station.files.atomic``);
    a non-finite figure is written as ``null``.
    """
    if path is None:
        return
    write_json_file(path, report)  # non-finite figures as null, never NaN (station.apps.jsonout)


def run_json_program(args: Sequence[str], out: Path, timeout_s: float, what: str) -> Any:
    """Run a program that writes its figures as JSON to ``out`` and return them.

    The device's benchmarks run this way (``python -m devicesim.bench_frame``): the station
    never imports the device. A program that does not start, times out, fails or writes no
    JSON is a ``StationError`` naming ``what``, with the end of its stderr.
    """
    try:
        done = subprocess.run(
            list(args), capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise StationError(f"{what} did not run: {exc}") from None
    if done.returncode != 0:
        raise StationError(f"{what} failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
    try:
        return json.loads(out.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise StationError(f"{what} wrote no JSON: {exc}") from None


def device_bench(options: Sequence[str], key: str, timeout_s: float, what: str) -> dict[str, Any]:
    """The ``key`` part of ``python -m devicesim.bench_frame OPTIONS --json FILE``."""
    with tempfile.TemporaryDirectory(prefix="bench-device-") as tmp:
        out = Path(tmp) / "device.json"
        args = [sys.executable, "-m", "devicesim.bench_frame", *options, "--json", str(out)]
        result = run_json_program(args, out, timeout_s, what)
    part = result.get(key) if isinstance(result, dict) else None
    if not isinstance(part, dict):
        raise StationError(f"{what}: its JSON has no {key!r} figures")
    return part
