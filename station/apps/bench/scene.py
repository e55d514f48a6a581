"""``station bench scene``: what a scene costs to build, and what each coding costs in error.

A synthetic N x N DEM (fractal terrain, ``synthetic:NxN:SEED``) is built into a plan view
with constant albedo for every orientation coding by ``station.scene.bundle.build_scene``
itself, which times its own stages (``SceneBundle.timings``; the stages a plan-view,
constant-albedo build runs are ``STAGES``): the benchmark keeps no copy of the pipeline.
Each stage is the median over the repeats and ``total_ms`` the median of the builds' totals.

The machines are shared and noisy, so every time is also given as a ratio to baselines
measured in the same run over the same grid, sampled just before and after each build:
``np.copyto`` of the float64 elevation grid (the bandwidth bound of touching it once) and a
float64 3x3 ``uniform_filter`` (a stencil pass of the kind Horn's method is). A ratio is
the median over the repeats of per-build ratios (to the mean of the build's two baseline
samples), so it is not exactly ``total_ms / copyto_ms``.

The coding error table (``station.scene.quality.coding_error_table``) on the Jacksboro DEM
is in the same report, beside each coding's build time there, so cost can be weighed
against error.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from station.apps.bench.harness import blas_note, environment, median, table, write_json
from station.apps.progress import progress
from station.scene.codings import ORIENTATION_CODINGS

# SciPy and the scene modules built on it are imported where used: ``station`` builds its
# whole parser (this module's ``add_parser`` included) for every command.

__all__ = ["CODINGS", "STAGES", "add_parser", "format_table", "run"]

CODINGS: tuple[str, ...] = tuple(ORIENTATION_CODINGS)
#: The stages of a plan-view, constant-albedo build (``station.scene.bundle.BUILD_STAGES``).
STAGES: tuple[str, ...] = (
    "read_dem",
    "orientation",
    "constant_albedo",
    "view",
    "coding_fit",
    "coding_encode",
    "depth_coding",
    "manifest",
)
FULL_SIZE = 4096
QUICK_SIZE = 1024
ERROR_SOURCE = "sample:jacksboro"


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3


def _default_repeats(size: int, quick: bool) -> int:
    """Enough repeats for a median where a build is cheap; one at 4096 where it takes seconds."""
    if size >= 4096:
        return 1 if quick else 3
    if size >= 2048:
        return 3
    return 3 if quick else 5


def _timed_build(size: int, coding: str, seed: int) -> tuple[dict[str, float], float, list[str]]:
    """One plan-view, constant-albedo build: its stage times and total (ms) and its banks."""
    from station.scene.bundle import build_scene

    bundle = build_scene(f"synthetic:{size}x{size}:{seed}", coding=coding)
    timings = bundle.timings
    assert timings is not None  # a build always times itself
    if tuple(timings.stages) != STAGES:
        raise AssertionError(f"the build ran the stages {list(timings.stages)}, not {STAGES}")
    for name, bank in bundle.banks.items():
        if bank.dtype != np.uint8 or bank.shape != (size, size):
            raise AssertionError(f"bank {name!r} is {bank.dtype} {bank.shape}")
    stages = {name: seconds * 1e3 for name, seconds in timings.stages.items()}
    return stages, timings.total * 1e3, list(bundle.banks)


def _settled_ms(fn: Callable[[], object]) -> float:
    """One baseline figure (ms): the median of a few back-to-back calls after a first one.

    The first call after a build meets cold caches and pages; it is dropped when there are
    more. Cheap baselines get up to 9 calls (at least 3 and 20 ms), one over 200 ms only one.
    """
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < 9:
        t = time.perf_counter()
        fn()
        times.append(_ms(t))
        if times[0] > 200.0 or (len(times) >= 3 and _ms(start) >= 20.0):
            break
    return median(times[1:] if len(times) > 1 else times)


def _baselines(elevation: np.ndarray, scratch: np.ndarray) -> dict[str, float]:
    """One sample of each same-run baseline over the grid (ms)."""
    from scipy import ndimage

    return {
        "copyto_ms": _settled_ms(lambda: np.copyto(scratch, elevation)),
        "uniform_filter3_ms": _settled_ms(
            lambda: ndimage.uniform_filter(elevation, size=3, output=scratch, mode="nearest")
        ),
    }


def bench_builds(
    size: int, repeats: int, codings: Sequence[str] = CODINGS, seed: int = 0
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Stage times of every coding's build of a ``size`` x ``size`` synthetic DEM.

    Returns ``(baseline, builds)``. The baselines are sampled just before and just after
    each build, and each ratio is the median over the repeats of the build's time to the
    mean of its two baseline samples, so both sides of a ratio see the same load.
    """
    from station.scene.synthetic import synthetic_dem

    grid = synthetic_dem((size, size), seed=seed + 1).elevation
    scratch = np.empty_like(grid)
    _baselines(grid, scratch)  # first touch of the pages is not the baseline
    samples: dict[str, list[float]] = {"copyto_ms": [], "uniform_filter3_ms": []}
    runs: dict[str, list[tuple[dict[str, float], float, dict[str, float]]]] = {
        c: [] for c in codings
    }
    banks: dict[str, list[str]] = {}
    with progress(f"scene builds {size}x{size}", repeats * len(codings)) as bar:
        for _ in range(repeats):
            for coding in codings:
                bar.note(coding)
                before = _baselines(grid, scratch)
                stages, total, banks[coding] = _timed_build(size, coding, seed)
                after = _baselines(grid, scratch)
                for key in samples:
                    samples[key] += [before[key], after[key]]
                runs[coding].append(
                    (stages, total, {k: 0.5 * (before[k] + after[k]) for k in samples})
                )
                bar.advance()
    baseline: dict[str, Any] = {key: median(v) for key, v in samples.items()}
    baseline["samples"] = len(samples["copyto_ms"])
    baseline["bytes"] = int(grid.nbytes)
    builds: dict[str, Any] = {}
    for coding in codings:
        rs = runs[coding]
        total = median([t for _, t, _ in rs])
        builds[coding] = {
            "stages_ms": {s: median([st[s] for st, _, _ in rs]) for s in STAGES},
            "total_ms": total,
            "mpix_per_s": size * size / (total * 1e3),
            "vs_copyto": median([t / b["copyto_ms"] for _, t, b in rs]),
            "vs_uniform_filter3": median([t / b["uniform_filter3_ms"] for _, t, b in rs]),
            "stages_vs_copyto": {
                s: median([st[s] / b["copyto_ms"] for st, _, b in rs]) for s in STAGES
            },
            "banks": banks[coding],
        }
    return baseline, builds


def bench_errors(
    source: str = ERROR_SOURCE, codings: Sequence[str] = CODINGS, repeats: int = 3
) -> dict[str, Any]:
    """The coding error table on ``source`` and each coding's build time on that DEM."""
    from station.scene.bundle import build_scene
    from station.scene.dem import load_dem
    from station.scene.quality import coding_error_table

    with progress(f"coding errors on {source}", 1 + len(codings) * repeats) as bar:
        bar.note("error table")
        t = time.perf_counter()
        rows = coding_error_table(source, codings)
        table_ms = _ms(t)
        bar.advance()
        dem = load_dem(source)
        build_ms: dict[str, float] = {}
        for coding in codings:
            bar.note(coding)
            samples = []
            for _ in range(repeats):
                t = time.perf_counter()
                build_scene(dem, coding=coding)
                samples.append(_ms(t))
                bar.advance()
            build_ms[coding] = median(samples)
    by_name = {r["coding"]: dict(r, build_ms=build_ms[r["coding"]]) for r in rows}
    out: dict[str, Any] = {
        "source": source,
        "shape": [int(v) for v in dem.elevation.shape],
        "table_ms": table_ms,
        "codings": by_name,
    }
    if "paper44" in by_name and "palette" in by_name:
        p44, pal = by_name["paper44"], by_name["palette"]
        out["palette_vs_paper44"] = {
            "rms_ratio": pal["shade_rms_dn"] / p44["shade_rms_dn"],
            "max_ratio": pal["shade_max_dn"] / p44["shade_max_dn"],
            "target": "rms_ratio <= 0.75 and max_ratio <= 1 (DESIGN section 6)",
        }
    return out


def run(
    quick: bool,
    size: int | None = None,
    *,
    repeats: int | None = None,
    codings: Sequence[str] = CODINGS,
    error_source: str | None = ERROR_SOURCE,
    error_repeats: int | None = None,
) -> dict[str, Any]:
    """The whole scene benchmark as a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        Default size 1024 instead of 4096, fewer repeats.
    size : int, optional
        Side of the synthetic DEM (>= 3).
    repeats : int, optional
        Builds per coding (median); default by size.
    codings : sequence of str
        Orientation codings to build.
    error_source : str or None
        DEM of the coding error table; None skips it.
    error_repeats : int, optional
        Builds per coding on ``error_source`` (median).
    """
    n = int(size) if size is not None else (QUICK_SIZE if quick else FULL_SIZE)
    if n < 3:
        raise ValueError(f"size must be at least 3, not {n}")
    unknown = [c for c in codings if c not in ORIENTATION_CODINGS]
    if unknown:
        raise ValueError(f"unknown codings {unknown}; known: {', '.join(ORIENTATION_CODINGS)}")
    reps = int(repeats) if repeats is not None else _default_repeats(n, quick)
    if reps < 1:
        raise ValueError(f"repeats must be at least 1, not {reps}")
    t = time.perf_counter()
    baseline, builds = bench_builds(n, reps, codings)
    report: dict[str, Any] = {
        "benchmark": "scene",
        "quick": bool(quick),
        "size": n,
        "repeats": reps,
        "view": "plan",
        "albedo": "constant",
        "environment": environment(),
        "baseline": baseline,
        "build": builds,
    }
    if error_source is not None:
        report["errors"] = bench_errors(error_source, codings, error_repeats or (3 if quick else 5))
    report["elapsed_s"] = time.perf_counter() - t
    return report


def _f(value: float, digits: int = 1) -> str:
    return f"{value:,.{digits}f}"


def format_table(report: dict[str, Any]) -> str:
    """The report as readable tables: build stages, ratios, and error beside build time."""
    n, base, builds = report["size"], report["baseline"], report["build"]
    parts = [
        table(
            ["coding", *STAGES, "total", "/copyto", "/filter", "Mpix/s"],
            [
                [
                    coding,
                    *(_f(b["stages_ms"][s]) for s in STAGES),
                    _f(b["total_ms"]),
                    _f(b["vs_copyto"]),
                    _f(b["vs_uniform_filter3"]),
                    _f(b["mpix_per_s"], 2),
                ]
                for coding, b in builds.items()
            ],
            title=f"scene build, synthetic {n}x{n}, plan view, constant albedo; median of "
            f"{report['repeats']} (ms)\n"
            f"  baselines over the float64 grid ({base['bytes'] / 1e6:.1f} MB): "
            f"np.copyto {_f(base['copyto_ms'], 2)}  3x3 uniform_filter "
            f"{_f(base['uniform_filter3_ms'], 2)}",
        )
    ]
    if not report.get("environment", {}).get("blas_pinned", True):
        parts.append("  " + (blas_note() or "note: BLAS may use several threads"))
    errors = report.get("errors")
    if errors:
        h, w = errors["shape"]
        rows: list[list[object]] = []
        for coding, e in errors["codings"].items():
            b = builds.get(coding)
            rows.append(
                [
                    coding,
                    _f(b["total_ms"]) if b else "-",
                    _f(b["vs_copyto"]) if b else "-",
                    _f(e["build_ms"]),
                    f"{e['shade_rms_dn']:.3f}",
                    f"{e['shade_max_dn']:.3f}",
                    f"{e['angle_rms_deg']:.3f}°",
                    f"{e['angle_max_deg']:.3f}°",
                ]
            )
        parts.append(
            table(
                [
                    "coding",
                    f"build {n}^2 ms",
                    "/copyto",
                    "build here ms",
                    "DN rms",
                    "DN max",
                    "angle rms",
                    "angle max",
                ],
                rows,
                title=f"coding error on {errors['source']} ({w}x{h}), shading over "
                f"{next(iter(errors['codings'].values()))['suns']} suns, unrounded DN",
            )
        )
        ratio = errors.get("palette_vs_paper44")
        if ratio:
            parts.append(
                f"  palette / paper44: rms {ratio['rms_ratio']:.3f}, max "
                f"{ratio['max_ratio']:.3f}  (target: rms <= 0.75, max <= 1)"
            )
    return "\n".join(parts)


def _main(args: argparse.Namespace) -> int:
    report = run(
        args.quick,
        args.size,
        repeats=args.repeats,
        error_source=None if args.skip_errors else ERROR_SOURCE,
    )
    write_json(report, args.json)
    print(format_table(report))
    return 0


def _at_least(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, not {value}")
        return value

    return parse


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``scene`` to the ``station bench`` subcommands."""
    p = bench_subparsers.add_parser(
        "scene",
        help="scene build time per coding and stage, and coding error, against baselines",
        description=(
            "Build a synthetic N x N DEM into a plan-view scene with each orientation "
            "coding, time every stage against same-run np.copyto / 3x3 filter baselines, "
            "and report the coding error table on the Jacksboro DEM beside the build times."
        ),
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_SIZE}^2 instead of {FULL_SIZE}^2, fewer repeats",
    )
    p.add_argument(
        "--size",
        type=_at_least(3),
        metavar="N",
        help=f"side of the synthetic DEM (default {FULL_SIZE}; --quick {QUICK_SIZE})",
    )
    p.add_argument(
        "--repeats",
        type=_at_least(1),
        metavar="K",
        help="builds per coding (median); default by size",
    )
    p.add_argument("--skip-errors", action="store_true", help="no coding error table")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)
