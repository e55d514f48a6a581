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

The builds read the DEM from a file (an ``.npz`` of float32 elevations with its cell size,
written once before the timing), so ``read_dem`` is a real read, as a user's build has.

``shade`` compares ``station shade`` with what a user would otherwise run, in the same run
on the same float32 DEM: ``gdaldem hillshade`` (when installed) on a north-up GeoTIFF of it,
and a plain NumPy Horn hillshade (pad, eight slices, one expression; float32 and float64).
Each runs as a child process, timed wall-clock from start to exit, its peak memory its
``ru_maxrss``; the NumPy figure is the computation alone. The pictures are compared after
rounding. ``startup_s`` is the median wall time of each quick command from start to exit
(``devicesim serve``: to its ready line).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from station.apps import HUGEPAGE_USER as _HUGEPAGE_USER
from station.apps import HUGEPAGE_VARIABLE
from station.apps.arguments import Integer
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


def _write_dem(folder: Path, size: int, seed: int) -> tuple[Path, np.ndarray, float]:
    """The benchmark's DEM as ``dem.npz`` (float32 elevations, cell size) in ``folder``:
    the path, the float32 grid and its cell size (m)."""
    from station.scene.synthetic import synthetic_dem

    dem = synthetic_dem((size, size), seed=seed)
    z = dem.elevation.astype(np.float32)
    path = folder / "dem.npz"
    np.savez(path, elevation=z, cell_x=dem.cell_x, cell_y=dem.cell_y)
    return path, z, dem.cell_x


def _timed_build(source: Path, size: int, coding: str) -> tuple[dict[str, float], float, list[str]]:
    """One plan-view, constant-albedo build: its stage times and total (ms) and its banks."""
    from station.scene.bundle import build_scene

    bundle = build_scene(os.fspath(source), coding=coding)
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
    folder = Path(tempfile.mkdtemp(prefix="bench-scene-"))
    try:
        source, z32, _ = _write_dem(folder, size, seed)
        return _bench_builds(source, z32.astype(np.float64), size, repeats, codings)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _bench_builds(
    source: Path, grid: np.ndarray, size: int, repeats: int, codings: Sequence[str]
) -> tuple[dict[str, Any], dict[str, Any]]:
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
                stages, total, banks[coding] = _timed_build(source, size, coding)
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


#: Runs a command as its child and writes "seconds peak_kB status" to the file argv[1]:
#: the command is started from this small interpreter, not from the benchmark, whose
#: memory the kernel would count in the command's peak (``ru_maxrss`` survives exec).
_MEASURE = """
import os, sys, time
t = time.perf_counter()
pid = os.posix_spawnp(sys.argv[2], sys.argv[2:], os.environ)
_, status, usage = os.wait4(pid, 0)
seconds = time.perf_counter() - t
with open(sys.argv[1], "w") as f:
    f.write(f"{seconds} {usage.ru_maxrss} {os.waitstatus_to_exitcode(status)}")
"""


def _child(
    argv: Sequence[str], *, ready: bool = False, env: dict[str, str] | None = None
) -> tuple[float, float, str]:
    """Run ``argv`` (in ``env``, default ours) to its exit (or, with ``ready``, to its first
    line of output, then stop it): wall seconds, peak memory (MB, its ``ru_maxrss``) and
    its output."""
    if ready:  # time to the ready line; memory is not asked of these
        t = time.perf_counter()
        proc = subprocess.Popen(
            list(argv), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        assert proc.stdout is not None
        out = proc.stdout.readline()
        seconds = time.perf_counter() - t
        proc.terminate()
        proc.communicate()
        return seconds, 0.0, out
    with tempfile.TemporaryDirectory(prefix="bench-child-") as folder:
        result = Path(folder) / "usage"
        done = subprocess.run(
            [sys.executable, "-c", _MEASURE, str(result), *argv],
            capture_output=True,
            text=True,
            check=False,
            env=env,
        )
        wall, peak_kb, status = result.read_text().split()
    if int(status) != 0 or done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited with status {status}: {done.stderr[-500:]}")
    return float(wall), int(peak_kb) / 1024.0, done.stdout


#: The plain NumPy Horn hillshade a user would write (pad, eight slices, one expression),
#: run as a child: prints the seconds of the computation alone.
_PLAIN_HORN = """
import sys, time, numpy as np
z = np.load(sys.argv[1]).astype(sys.argv[3]); c = float(sys.argv[2])
t = time.perf_counter()
p = np.pad(z, 1, mode="edge")
a, b, cc = p[:-2, :-2], p[:-2, 1:-1], p[:-2, 2:]
d, f = p[1:-1, :-2], p[1:-1, 2:]
g, h, i = p[2:, :-2], p[2:, 1:-1], p[2:, 2:]
x = ((cc + 2 * f + i) - (a + 2 * d + g)) / (8 * c)
y = ((a + 2 * b + cc) - (g + 2 * h + i)) / (8 * c)
s = np.array([-0.5, 0.5, 2 ** 0.5]) / 2  # azimuth 315, altitude 45
out = 1 + 254 * np.maximum(0, (s[2] - s[0] * x - s[1] * y) / np.sqrt(1 + x * x + y * y))
print(time.perf_counter() - t)
"""


def _write_geotiff(path: Path, z: np.ndarray, cell: float) -> None:
    """``z`` as a north-up projected GeoTIFF (cell ``cell`` m) that gdaldem reads."""
    import tifffile

    h = z.shape[0]
    tifffile.imwrite(
        path,
        z,
        extratags=[
            (33550, "d", 3, (cell, cell, 0.0), False),  # ModelPixelScale
            (33922, "d", 6, (0.0, 0.0, 0.0, 0.0, h * cell, 0.0), False),  # ModelTiepoint
            (34735, "H", 8, (1, 1, 0, 1, 1024, 0, 1, 1), False),  # GeoKeys: projected model
        ],
    )


def bench_shade(size: int, repeats: int, seed: int = 0) -> dict[str, Any]:
    """``station shade`` against ``gdaldem hillshade`` and a plain NumPy Horn, same run.

    The station's command is the issue's: ``--out s.npy`` (float64, unrounded), az 315,
    alt 45. The three are interleaved ``repeats`` times; each figure is the median.
    """
    from station.scene.orientation import hillshade

    gdaldem = shutil.which("gdaldem")
    station = [sys.executable, "-m", "station.apps.cli"]
    folder = Path(tempfile.mkdtemp(prefix="bench-shade-"))
    try:
        _, z, cell = _write_dem(folder, size, seed)
        dem = folder / "dem.npy"
        np.save(dem, z)
        tif = folder / "dem.tif"
        if gdaldem is not None:
            _write_geotiff(tif, z, cell)
        samples: dict[str, list[float]] = {}

        def add(key: str, value: float) -> None:
            samples.setdefault(key, []).append(value)

        # The plain NumPy runs as a user's script would, with NumPy's own defaults (not
        # the huge-page setting the station's programs make, see ``station.apps``).
        numpy_env = {k: v for k, v in os.environ.items() if k != HUGEPAGE_VARIABLE}
        if _HUGEPAGE_USER is not None:
            numpy_env[HUGEPAGE_VARIABLE] = _HUGEPAGE_USER
        shade = [*station, "shade", "--dem", str(dem), "--cell-size", str(cell)]
        shade += ["--az", "315", "--alt", "45", "--out", str(folder / "s.npy")]
        with progress(f"shade {size}x{size}", repeats) as bar:
            for _ in range(repeats):
                if gdaldem is not None:
                    argv = [gdaldem, "hillshade", "-q", "-az", "315", "-alt", "45"]
                    seconds, mb, _ = _child([*argv, str(tif), str(folder / "g.tif")])
                    add("gdaldem_s", seconds)
                    add("gdaldem_MB", mb)
                seconds, mb, _ = _child(shade)
                add("station_s", seconds)
                add("station_MB", mb)
                for kind, key in (("float32", "numpy_s"), ("float64", "numpy64_s")):
                    _, mb, out = _child(
                        [sys.executable, "-c", _PLAIN_HORN, str(dem), str(cell), kind],
                        env=numpy_env,
                    )
                    add(key, float(out.strip()))
                    add(key.replace("_s", "_MB"), mb)
                precisions: tuple[tuple[type[np.floating], str], ...] = (
                    (np.float64, "inprocess64_s"),
                    (np.float32, "inprocess32_s"),
                )
                for precision, key in precisions:
                    t = time.perf_counter()
                    hillshade(z, cell, cell, 315.0, 45.0, dtype=precision)
                    add(key, time.perf_counter() - t)
                bar.advance()
        result: dict[str, Any] = {k: median(v) for k, v in samples.items()}
        result.update(size=size, repeats=repeats, gdaldem=gdaldem, dem_MB=z.nbytes / 2**20)
        result["command"] = (
            f"station shade --dem dem.npy --cell-size {cell:g} --az 315 --alt 45 --out s.npy"
        )
        ours = np.load(folder / "s.npy")
        if gdaldem is not None:
            import tifffile

            theirs = tifffile.imread(folder / "g.tif").astype(np.float64)
            rounded = np.rint(ours)
            result["vs_gdaldem"] = {
                "pixels_differing_after_rounding": int(np.count_nonzero(rounded != theirs)),
                "max_difference_after_rounding": float(np.abs(rounded - theirs).max()),
                "max_difference_unrounded": float(np.abs(ours - theirs).max()),
                "r": float(np.corrcoef(rounded.ravel(), theirs.ravel())[0, 1]),
            }
            result["time_ratio"] = result["station_s"] / result["gdaldem_s"]
            result["memory_ratio"] = result["station_MB"] / result["gdaldem_MB"]
        result["vs_numpy32"] = result["station_s"] / result["numpy_s"]
        return result
    finally:
        shutil.rmtree(folder, ignore_errors=True)


#: The quick commands whose start-up is timed: ``station --help``, ``station sun``,
#: ``station ident`` (its parser: identifying needs a device) and ``devicesim serve`` (to
#: the line it prints when ready).
STARTUP: dict[str, tuple[list[str], bool]] = {
    "station --help": (["-m", "station.apps.cli", "--help"], False),
    "station sun": (
        ["-m", "station.apps.cli", "sun", "--lat", "46.5", "--lon", "7", "--time"]
        + ["2024-06-21T12:00", "--json"],
        False,
    ),
    "station ident --help": (["-m", "station.apps.cli", "ident", "--help"], False),
    "devicesim serve": (["-m", "devicesim", "serve", "--timing", "fast"], True),
}


def bench_startup(repeats: int) -> dict[str, float]:
    """Median wall seconds from start to exit (or to ready) of each :data:`STARTUP` command."""
    samples: dict[str, list[float]] = {name: [] for name in STARTUP}
    with progress("start-up", repeats * len(STARTUP)) as bar:
        for _ in range(repeats):
            for name, (args, ready) in STARTUP.items():
                bar.note(name)
                seconds, _, _ = _child([sys.executable, *args], ready=ready)
                samples[name].append(seconds)
                bar.advance()
    return {name: median(v) for name, v in samples.items()}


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
    shade: bool = True,
    startup: bool = True,
    shade_repeats: int | None = None,
    startup_repeats: int | None = None,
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
    shade, startup : bool
        Also run :func:`bench_shade` (same size) and :func:`bench_startup`.
    shade_repeats, startup_repeats : int, optional
        Their runs (median); default the builds' repeats, and 3 (``quick``) or 5.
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
    if shade:
        report["shade"] = bench_shade(n, shade_repeats or reps)
    if startup:
        report["startup_s"] = bench_startup(startup_repeats or (3 if quick else 5))
    if shade or startup:
        # Without .pyc files every start compiles the modules it imports (0.1-0.2 s here).
        report["bytecode_cache"] = not sys.flags.dont_write_bytecode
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
    if n == FULL_SIZE:
        parts.append(
            "  targets at 4096^2: paper44, linear3, pair88 total <= 1,500 ms; palette <= 3,000 ms"
        )
    if not report.get("environment", {}).get("blas_pinned", True):
        parts.append("  " + (blas_note() or "note: BLAS may use several threads"))
    sh = report.get("shade")
    if sh:
        gd = sh.get("gdaldem_s") is not None
        rows_sh: list[list[object]] = []
        if gd:
            rows_sh.append(
                [
                    "gdaldem hillshade -az 315 -alt 45 (GeoTIFF)",
                    _f(sh["gdaldem_s"], 3),
                    _f(sh["gdaldem_MB"], 0),
                ]
            )
        rows_sh += [
            [
                sh["command"],
                _f(sh["station_s"], 3),
                _f(sh["station_MB"], 0),
            ],
            [
                "station hillshade in process, float64 / float32",
                f"{_f(sh['inprocess64_s'], 3)} / {_f(sh['inprocess32_s'], 3)}",
                "",
            ],
            [
                "plain NumPy Horn, float64 / float32 (computation)",
                f"{_f(sh['numpy64_s'], 3)} / {_f(sh['numpy_s'], 3)}",
                f"{_f(sh['numpy64_MB'], 0)} / {_f(sh['numpy_MB'], 0)}",
            ],
        ]
        title = (
            f"shade, {sh['size']}^2 float32 DEM ({sh['dem_MB']:.0f} MB); median of {sh['repeats']}"
        )
        parts.append(table(["command", "time s", "peak MB"], rows_sh, title=title))
        if gd:
            v = sh["vs_gdaldem"]
            parts.append(
                f"  station / gdaldem: time {sh['time_ratio']:.2f}x (target <= 2), peak memory "
                f"{sh['memory_ratio']:.2f}x (target <= 3); after rounding "
                f"{v['pixels_differing_after_rounding']} pixels differ, by at most "
                f"{v['max_difference_after_rounding']:g} (r = {v['r']:.6f})"
            )
    startup = report.get("startup_s")
    if startup:
        parts.append(
            table(
                ["command", "start-up s"],
                [[name, _f(sec, 3)] for name, sec in startup.items()],
                title="start-up to exit (devicesim serve: to ready); target <= 0.25 s"
                + ("" if report.get("bytecode_cache", True) else "; no .pyc cache (compiled)"),
            )
        )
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
        shade=not args.skip_shade,
        startup=not args.skip_startup,
    )
    write_json(report, args.json)
    print(format_table(report))
    return 0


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
        type=Integer("a DEM side in 3..8192", 3, 8192),
        metavar="N",
        help=f"side of the synthetic DEM (default {FULL_SIZE}; --quick {QUICK_SIZE})",
    )
    p.add_argument(
        "--repeats",
        type=Integer("a number of builds in 1..1000", 1, 1000),
        metavar="K",
        help="builds per coding (median); default by size",
    )
    p.add_argument("--skip-errors", action="store_true", help="no coding error table")
    p.add_argument(
        "--skip-shade", action="store_true", help="no station shade / gdaldem / NumPy comparison"
    )
    p.add_argument("--skip-startup", action="store_true", help="no start-up times")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)
