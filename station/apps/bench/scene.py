"""``station bench scene``: what a scene costs to build, and what each coding costs in error.

A synthetic N x N DEM (fractal terrain, ``station.scene.synthetic``) is built into a plan
view with constant albedo for every orientation coding, stage by stage as
``station.scene.bundle.build_scene`` does it:

- ``dem``: the fractal terrain itself (spectral synthesis);
- ``normals``: Horn's 3x3 normals;
- ``fit``: fitting the orientation coding to the normals;
- ``encode``: writing the orientation banks;
- ``depth``: the plan view's depth and its log-coded bank.

Each stage is the median over the repeats; ``total_ms`` is the median of the per-repeat
sums, and ``build_scene_ms`` times ``build_scene`` itself once on the same DEM, so a drift
between this replica of the pipeline and the real one shows. The machines are shared and
noisy, so every time is also given as a ratio to baselines measured in the same run over
the same grid, sampled just before and after each build: ``np.copyto`` of the float64
elevation grid (the bandwidth bound of touching it once) and a float64 3x3
``uniform_filter`` (a stencil pass of the kind Horn's method is). A ratio is the median
over the repeats of per-build ratios, so it is not exactly ``total_ms / copyto_ms``.

The coding error table (``station.scene.quality.coding_error_table``) on the Jacksboro DEM
is in the same report, beside each coding's build time there, so cost can be weighed
against error.
"""

from __future__ import annotations

import os
import sys

# Idle OpenBLAS threads spin on the other core. This only takes effect if NumPy is not yet
# imported (or the variable was already set), which the report says as ``blas_pinned``.
_BLAS_PINNED = "numpy" not in sys.modules or os.environ.get("OPENBLAS_NUM_THREADS") == "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from station.apps.bench import write_report  # noqa: E402
from station.scene.codings import ORIENTATION_CODINGS, DepthCoding, fit_orientation  # noqa: E402
from station.scene.orientation import horn_normals  # noqa: E402

# SciPy and the scene modules built on it are imported where used: ``station`` builds its
# whole parser (this module's ``add_parser`` included) for every command.

__all__ = ["CODINGS", "STAGES", "add_parser", "format_table", "run"]

CODINGS: tuple[str, ...] = tuple(ORIENTATION_CODINGS)
STAGES: tuple[str, ...] = ("dem", "normals", "fit", "encode", "depth")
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


def _staged_build(size: int, coding: str, seed: int) -> tuple[dict[str, float], list[str]]:
    """One plan-view, constant-albedo build with the time of each stage (ms) and its banks."""
    from station.scene.synthetic import synthetic_dem
    from station.scene.views import plan_view

    times: dict[str, float] = {}
    t = time.perf_counter()
    dem = synthetic_dem((size, size), seed=seed)
    times["dem"] = _ms(t)
    t = time.perf_counter()
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    times["normals"] = _ms(t)
    albedo = np.broadcast_to(np.ones(3), normals.shape)  # constant albedo: no bank, no work
    t = time.perf_counter()
    attrs, _ = plan_view(dem.elevation, dem.cell_x, dem.cell_y, normals, albedo, dem.nodata)
    depth_ms = _ms(t)
    t = time.perf_counter()
    orient = fit_orientation(coding, attrs.normals, attrs.mask)
    times["fit"] = _ms(t)
    t = time.perf_counter()
    banks = orient.encode(attrs.normals)
    times["encode"] = _ms(t)
    t = time.perf_counter()
    dc = DepthCoding.fit(attrs.depth, attrs.mask)
    banks["depth"] = dc.encode(attrs.depth, attrs.mask)
    times["depth"] = depth_ms + _ms(t)
    for name, bank in banks.items():
        if bank.dtype != np.uint8 or bank.shape != (size, size):
            raise AssertionError(f"bank {name!r} is {bank.dtype} {bank.shape}")
    return times, list(banks)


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
    return _median(times[1:] if len(times) > 1 else times)


def _baselines(elevation: np.ndarray, scratch: np.ndarray) -> dict[str, float]:
    """One sample of each same-run baseline over the grid (ms)."""
    from scipy import ndimage

    return {
        "copyto_ms": _settled_ms(lambda: np.copyto(scratch, elevation)),
        "uniform_filter3_ms": _settled_ms(
            lambda: ndimage.uniform_filter(elevation, size=3, output=scratch, mode="nearest")),
    }


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def bench_builds(size: int, repeats: int, codings: Sequence[str] = CODINGS,
                 seed: int = 0) -> tuple[dict[str, Any], dict[str, Any]]:
    """Stage times of every coding's build of a ``size`` x ``size`` synthetic DEM.

    Returns ``(baseline, builds)``. The baselines are sampled just before and just after
    each build, and each ratio is the median over the repeats of the build's time to the
    mean of its two baseline samples, so both sides of a ratio see the same load.
    """
    from station.scene.bundle import build_scene
    from station.scene.synthetic import synthetic_dem

    grid = synthetic_dem((size, size), seed=seed + 1).elevation
    scratch = np.empty_like(grid)
    _baselines(grid, scratch)  # first touch of the pages is not the baseline
    samples: dict[str, list[float]] = {"copyto_ms": [], "uniform_filter3_ms": []}
    runs: dict[str, list[tuple[dict[str, float], dict[str, float]]]] = {c: [] for c in codings}
    banks: dict[str, list[str]] = {}
    for _ in range(repeats):
        for coding in codings:
            before = _baselines(grid, scratch)
            times, banks[coding] = _staged_build(size, coding, seed)
            after = _baselines(grid, scratch)
            for key in samples:
                samples[key] += [before[key], after[key]]
            runs[coding].append((times, {k: 0.5 * (before[k] + after[k]) for k in samples}))
    baseline: dict[str, Any] = {key: _median(v) for key, v in samples.items()}
    baseline["samples"] = len(samples["copyto_ms"])
    baseline["bytes"] = int(grid.nbytes)
    del grid, scratch
    dem = synthetic_dem((size, size), seed=seed)
    builds: dict[str, Any] = {}
    for coding in codings:
        rs = runs[coding]
        stages = {s: _median([t[s] for t, _ in rs]) for s in STAGES}
        t = time.perf_counter()
        build_scene(dem, coding=coding)
        whole = _ms(t) + stages["dem"]
        total = _median([sum(t.values()) for t, _ in rs])
        builds[coding] = {
            "stages_ms": stages,
            "total_ms": total,
            "build_scene_ms": whole,
            "mpix_per_s": size * size / (total * 1e3),
            "vs_copyto": _median([sum(t.values()) / b["copyto_ms"] for t, b in rs]),
            "vs_uniform_filter3": _median([sum(t.values()) / b["uniform_filter3_ms"]
                                           for t, b in rs]),
            "stages_vs_copyto": {s: _median([t[s] / b["copyto_ms"] for t, b in rs])
                                 for s in STAGES},
            "banks": banks[coding],
        }
    return baseline, builds


def bench_errors(source: str = ERROR_SOURCE, codings: Sequence[str] = CODINGS,
                 repeats: int = 3) -> dict[str, Any]:
    """The coding error table on ``source`` and each coding's build time on that DEM."""
    from station.scene.bundle import build_scene
    from station.scene.dem import load_dem
    from station.scene.quality import coding_error_table

    t = time.perf_counter()
    rows = coding_error_table(source, codings)
    table_ms = _ms(t)
    dem = load_dem(source)
    build_ms: dict[str, float] = {}
    for coding in codings:
        samples = []
        for _ in range(repeats):
            t = time.perf_counter()
            build_scene(dem, coding=coding)
            samples.append(_ms(t))
        build_ms[coding] = _median(samples)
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


def _environment() -> dict[str, Any]:
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "blas_pinned": _BLAS_PINNED,
    }


def run(quick: bool, size: int | None = None, *, repeats: int | None = None,
        codings: Sequence[str] = CODINGS, error_source: str | None = ERROR_SOURCE,
        error_repeats: int | None = None) -> dict[str, Any]:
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
        "environment": _environment(),
        "baseline": baseline,
        "build": builds,
    }
    if error_source is not None:
        report["errors"] = bench_errors(error_source, codings,
                                        error_repeats or (3 if quick else 5))
    report["elapsed_s"] = time.perf_counter() - t
    return report


def _f(value: float, digits: int = 1) -> str:
    return f"{value:,.{digits}f}"


def format_table(report: dict[str, Any]) -> str:
    """The report as readable tables: build stages, ratios, and error beside build time."""
    n, base, builds = report["size"], report["baseline"], report["build"]
    lines = [
        f"scene build, synthetic {n}x{n}, plan view, constant albedo; median of "
        f"{report['repeats']} (ms)",
        f"  baselines over the float64 grid ({base['bytes'] / 1e6:.1f} MB): "
        f"np.copyto {_f(base['copyto_ms'], 2)}  3x3 uniform_filter "
        f"{_f(base['uniform_filter3_ms'], 2)}",
        f"  {'coding':<8}" + "".join(f"{s:>9}" for s in STAGES)
        + f"{'total':>10}{'build_scene':>12}{'/copyto':>9}{'/filter':>9}{'Mpix/s':>8}",
    ]
    for coding, b in builds.items():
        lines.append(
            f"  {coding:<8}" + "".join(f"{_f(b['stages_ms'][s]):>9}" for s in STAGES)
            + f"{_f(b['total_ms']):>10}{_f(b['build_scene_ms']):>12}"
            + f"{_f(b['vs_copyto']):>9}{_f(b['vs_uniform_filter3']):>9}"
            + f"{_f(b['mpix_per_s'], 2):>8}"
        )
    if not report.get("environment", {}).get("blas_pinned", True):
        lines.append("  note: NumPy was imported before OPENBLAS_NUM_THREADS=1 was set; "
                     "BLAS may use several threads")
    errors = report.get("errors")
    if errors:
        h, w = errors["shape"]
        lines.append(f"coding error on {errors['source']} ({w}x{h}), shading over "
                     f"{next(iter(errors['codings'].values()))['suns']} suns, unrounded DN")
        lines.append(f"  {'coding':<8}{'build ' + str(n) + '^2 ms':>16}{'/copyto':>9}"
                     f"{'build here ms':>15}{'DN rms':>9}{'DN max':>9}{'angle rms':>11}"
                     f"{'angle max':>11}")
        for coding, e in errors["codings"].items():
            b = builds.get(coding)
            lines.append(
                f"  {coding:<8}{_f(b['total_ms']) if b else '-':>16}"
                f"{_f(b['vs_copyto']) if b else '-':>9}{_f(e['build_ms']):>15}"
                f"{e['shade_rms_dn']:>9.3f}{e['shade_max_dn']:>9.3f}"
                f"{e['angle_rms_deg']:>10.3f}°{e['angle_max_deg']:>10.3f}°"
            )
        ratio = errors.get("palette_vs_paper44")
        if ratio:
            lines.append(f"  palette / paper44: rms {ratio['rms_ratio']:.3f}, max "
                         f"{ratio['max_ratio']:.3f}  (target: rms <= 0.75, max <= 1)")
    return "\n".join(lines)


def _main(args: argparse.Namespace) -> int:
    report = run(args.quick, args.size, repeats=args.repeats,
                 error_source=None if args.skip_errors else ERROR_SOURCE)
    write_report(report, args.json)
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


def add_parser(bench_subparsers: Any) -> None:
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
    p.add_argument("--quick", action="store_true", help=f"{QUICK_SIZE}^2 instead of "
                   f"{FULL_SIZE}^2, fewer repeats")
    p.add_argument("--size", type=_at_least(3), metavar="N",
                   help=f"side of the synthetic DEM (default {FULL_SIZE}; --quick {QUICK_SIZE})")
    p.add_argument("--repeats", type=_at_least(1), metavar="K",
                   help="builds per coding (median); default by size")
    p.add_argument("--skip-errors", action="store_true", help="no coding error table")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)
