"""``station bench scale``: how the cost of a scene grows with its size.

For square synthetic DEMs of 512^2 .. 4096^2 cells (the ``extended`` profile's frames):

- the device's frame time at one and two threads against its copy bound, from the
  device's own benchmark run as a separate program (``python -m devicesim.bench_frame``,
  its JSON taken as it is: the station never imports the device);
- the scene build, stage by stage, as the build times itself (``SceneBundle.timings``),
  from an ``.npz`` file so ``read_dem`` is a real read;
- the perspective view of the DEM (default camera, 512 x 384 picture);
- the first full load of the scene over the pty into a local ``devicesim serve``;
- the peak memory of each of these stages.

Each size runs in a child process of its own, so no size inherits another's heap. Memory is
the kernel's peak resident set (``ru_maxrss``), reset before each stage by writing ``5`` to
``/proc/self/clear_refs``: it counts every byte the stage touches (NumPy, SciPy's C buffers,
the interpreter) at no cost to the times taken in the same run, which ``tracemalloc`` would
slow and whose count misses memory that does not pass through it. Where the reset is not
available the peak is the child's since it started (the JSON says which). A stage's memory
(``over_base_MB``) is its peak less the child's resident set before any DEM existed, so the
inputs it needs (the DEM, the normals, the scene) count; the target compares it with the
DEM's float64 bytes. ``own_MB`` is the peak less the resident set as the stage began (memory
freed earlier but kept by the allocator can hide part of it).

The machines are shared and noisy, so each size also times ``np.copyto`` of the DEM's
float64 grid in its child (``dem_copy_ms``) and gives the stages as ratios to it. The
exponent of each quantity is the least-squares slope of log(value) on log(pixels): 1 is
linear in the DEM's area. The issue's targets are checked at 4096^2 when it was measured.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from station.apps.arguments import JSON_FILE, PNG_FILE, Integer
from station.apps.bench.harness import (
    blas_note,
    device_bench,
    environment,
    median,
    run_json_program,
    table,
    write_json,
)
from station.apps.progress import progress
from station.errors import StationError
from station.scene.codings import ORIENTATION_CODINGS

if TYPE_CHECKING:  # NumPy, SciPy and the scene modules load in the child that measures
    from station.scene.bundle import SceneBundle

__all__ = [
    "FULL_SIZES",
    "QUICK_SIZES",
    "TARGETS",
    "add_parser",
    "fit_exponent",
    "format_table",
    "measure_size",
    "plot",
    "run",
]

FULL_SIZES: tuple[int, ...] = (512, 1024, 2048, 4096)
QUICK_SIZES: tuple[int, ...] = (256, 512)
PROFILE = "extended"
TARGET_SIZE = 4096
TARGETS: dict[str, float] = {
    "perspective_ms_max": 3000.0,  # a perspective view of a 4096^2 DEM
    "palette_build_ms_max": 3000.0,  # a palette build of a 4096^2 DEM
    "memory_over_dem_max": 10.0,  # peak memory of a stage / the DEM's float64 bytes
}
FRAME_TIMEOUT_S = 1800.0
CHILD_TIMEOUT_S = 1800.0
_SEED = 1
_CELL = 30.0  # metres, the synthetic DEM's cells


# --------------------------------------------------------------------------- the child


def _peak_mb() -> float:
    """This process's peak resident set since start or the last reset (MB)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak / 1024  # bytes there, KiB here


def _device_peak_mb() -> float:
    """The largest peak resident set of a finished child process (the device server)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak / 1024


def _rss_mb() -> float:
    """This process's resident set now (MB); the peak where /proc is missing."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return _peak_mb()
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _reset_peak() -> bool:
    """Reset the kernel's peak resident set to the present one (Linux >= 4.0)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def _stage(fn: Callable[[], Any], repeats: int, base_mb: float) -> tuple[list[Any], dict[str, Any]]:
    """Run ``fn`` ``repeats`` times: its results, and its times (ms) and peak memory (MB)."""
    gc.collect()
    reset = _reset_peak()
    start = _rss_mb()
    results, times = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        results.append(fn())
        times.append((time.perf_counter() - t) * 1e3)
    peak = _peak_mb()
    return results, {
        "ms": median(times),
        "samples_ms": times,
        "peak_rss_MB": peak,
        "start_rss_MB": start,
        "over_base_MB": peak - base_mb,
        "own_MB": peak - start,
        "peak_reset": reset,
    }


def _import_load_modules() -> None:
    import station.aspect
    import station.controller
    import station.transport.connect  # noqa: F401


def _full_load(bundle: SceneBundle) -> dict[str, float]:
    """The first update of a fresh station on a fresh local device: every bank and LUT.

    Its time (ms, until the picture is in the video output), the part of it spent
    compiling the aspect, and the bytes it sent."""
    from station.aspect import Aspect
    from station.compiler.prepare import forget_prepared
    from station.controller import Station
    from station.transport.connect import connect

    forget_prepared()  # a repeat must prepare the scene again, as a first load does
    with connect(None, profile=PROFILE, timing="fast") as device:
        station = Station(device.link, bundle, video=device.video)
        report = station.apply(Aspect(sun_azimuth=135.0, sun_elevation=30.0))
    return {
        "ms": report.update_ms,
        "compile_ms": report.compile_ms,
        "bytes": float(report.wire.bytes),
    }


def _repeats(n: int, quick: bool) -> int:
    return 1 if quick or n >= 2048 else 3


def measure_size(n: int, coding: str, quick: bool, workdir: Path) -> dict[str, Any]:
    """Every station-side figure of one size (run in a child process of its own)."""
    import numpy as np

    from station.scene.bundle import build_scene
    from station.scene.dem import load_dem
    from station.scene.orientation import horn_normals
    from station.scene.synthetic import synthetic_dem
    from station.scene.views import perspective_view

    _import_load_modules()  # so that the load's memory is its data, not the modules
    gc.collect()
    base = _rss_mb()
    reps = _repeats(n, quick)
    path = workdir / f"dem{n}.npz"
    grid = synthetic_dem((n, n), seed=_SEED, cell=_CELL).elevation
    np.savez(path, elevation=grid, cell_x=_CELL, cell_y=_CELL)
    scratch = np.empty_like(grid)
    np.copyto(scratch, grid)
    copies = []
    for _ in range(5):
        t = time.perf_counter()
        np.copyto(scratch, grid)
        copies.append((time.perf_counter() - t) * 1e3)
    del grid, scratch
    out: dict[str, Any] = {"n": n, "pixels": n * n, "dem_bytes": 8 * n * n}
    out["dem_copy_ms"] = median(copies)

    kept: list[SceneBundle] = []  # the last build only, so that no repeat holds two

    def build() -> dict[str, float]:
        kept.clear()
        kept.append(build_scene(str(path), coding=coding))
        timings = kept[0].timings
        return {} if timings is None else dict(timings.stages)

    stages, build_stage = _stage(build, reps, base)
    out["build_ms"] = {k: median([s.get(k, 0.0) * 1e3 for s in stages]) for k in stages[0]}
    out["build_total_ms"] = build_stage["ms"]
    bundle = kept.pop()
    out["banks"] = list(bundle.banks)

    loads, load_stage = _stage(partial(_full_load, bundle), reps, base)
    # the update alone; the stage's time includes starting the device
    out["load_ms"] = median([x["ms"] for x in loads])
    out["load_compile_ms"] = median([x["compile_ms"] for x in loads])
    out["load_bytes"] = int(loads[-1]["bytes"])
    out["load_MBps"] = out["load_bytes"] / 1e3 / max(out["load_ms"] - out["load_compile_ms"], 1e-3)
    del bundle

    dem = load_dem(path)
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    albedo = np.broadcast_to(np.ones(3), normals.shape)

    def view() -> float:
        attrs, geometry = perspective_view(
            dem.elevation, dem.cell_x, dem.cell_y, normals, albedo, dem.nodata
        )
        return float(geometry["sky_fraction"])

    sky, persp = _stage(view, 1 if quick or n >= 4096 else 3, base)
    out["perspective_ms"] = persp["ms"]
    out["perspective_sky_fraction"] = sky[-1]
    out["stages"] = {"build": build_stage, "load": load_stage, "perspective": persp}
    out["peak_rss_MB"] = {k: v["peak_rss_MB"] for k, v in out["stages"].items()}
    out["peak_rss_MB"]["device"] = _device_peak_mb()
    out["over_base_MB"] = {k: v["over_base_MB"] for k, v in out["stages"].items()}
    out["own_MB"] = {k: v["own_MB"] for k, v in out["stages"].items()}
    out["base_rss_MB"] = base
    out["peak_reset"] = all(v["peak_reset"] for v in out["stages"].values())
    out["vs_dem_copy"] = {
        k: out[k] / out["dem_copy_ms"] for k in ("build_total_ms", "perspective_ms", "load_ms")
    }
    return out


def _child_main(argv: Sequence[str]) -> int:
    """``python -m station.apps.bench.scale N CODING QUICK OUT``: one size, JSON to OUT.

    The child side of ``station bench scale``, which is the command to run."""
    if len(argv) != 4 or not argv[0].isdigit() or argv[1] not in ORIENTATION_CODINGS:
        print("usage: python -m station.apps.bench.scale N CODING 0|1 OUT.json", file=sys.stderr)
        print("(the child of `station bench scale`; run that instead)", file=sys.stderr)
        return 2
    n, coding, quick, out = int(argv[0]), argv[1], argv[2] == "1", Path(argv[3])
    result = measure_size(n, coding, quick, out.parent)
    out.write_text(json.dumps(result))
    return 0


# --------------------------------------------------------------------------- the parent


def _frame_bench(sizes: Sequence[int], quick: bool) -> dict[str, Any]:
    """The device's frame benchmark at ``sizes``, per size as it reports it."""
    options = ["--sizes", *(str(n) for n in sizes), *(["--quick"] if quick else [])]
    return device_bench(options, "frame", FRAME_TIMEOUT_S, "frame benchmark")


def _frame_figures(frame: dict[str, Any] | None) -> dict[str, Any]:
    """The frame time at one and two threads and the copy bound, from the device's JSON."""
    if not frame:
        return {"frame_ms": None, "copy_ms": None, "frame_over_copy": None}
    times = {"threads_1": frame.get("fast_ms_1thread"), "threads_2": frame.get("fast_ms_2threads")}
    copy = frame.get("copy_ms")
    return {
        "frame_ms": times,
        "copy_ms": copy,
        "frame_over_copy": {
            k: (v / copy if isinstance(v, (int, float)) and copy else None)
            for k, v in times.items()
        },
        "frame_over_copy_paired": frame.get("fast_over_copy"),  # default threads, per round
    }


def fit_exponent(pixels: Sequence[float], values: Sequence[float | None]) -> float | None:
    """The least-squares slope of log(value) against log(pixels); None with < 2 points."""
    pts = [
        (math.log(p), math.log(v))
        for p, v in zip(pixels, values, strict=True)
        if v is not None and math.isfinite(v) and v > 0 and p > 0
    ]
    if len(pts) < 2 or len({x for x, _ in pts}) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


def _quantities(row: dict[str, Any]) -> dict[str, float | None]:
    """The figures of one size whose growth is fitted, by name."""
    frame = row.get("frame_ms") or {}
    q: dict[str, float | None] = {
        "frame_ms.threads_1": frame.get("threads_1"),
        "frame_ms.threads_2": frame.get("threads_2"),
        "copy_ms": row.get("copy_ms"),
        "dem_copy_ms": row["dem_copy_ms"],
        "build_total_ms": row["build_total_ms"],
    }
    q.update({f"build_ms.{k}": v for k, v in row["build_ms"].items()})
    q.update(perspective_ms=row["perspective_ms"], load_ms=row["load_ms"])
    q.update({f"over_base_MB.{k}": v for k, v in row["over_base_MB"].items()})
    return q


def _exponents(rows: Sequence[dict[str, Any]]) -> dict[str, float | None]:
    pixels = [float(r["pixels"]) for r in rows]
    per = [_quantities(r) for r in rows]
    names = list(per[0]) if per else []
    return {k: fit_exponent(pixels, [q.get(k) for q in per]) for k in names}


def _targets(rows: Sequence[dict[str, Any]], coding: str) -> dict[str, Any]:
    """Each target of the issue with the figure seen at 4096^2 (None if not measured)."""
    at = next((r for r in rows if r["n"] == TARGET_SIZE), None)

    def verdict(seen: float | None, limit: float) -> dict[str, Any]:
        return {"seen": seen, "max": limit, "ok": None if seen is None else seen <= limit}

    persp = at["perspective_ms"] if at else None
    build = at["build_total_ms"] if at and coding == "palette" else None
    per_stage = (
        {k: v * 2**20 / at["dem_bytes"] for k, v in at["over_base_MB"].items()} if at else {}
    )
    memory = verdict(max(per_stage.values()) if per_stage else None, TARGETS["memory_over_dem_max"])
    memory["per_stage"] = per_stage
    return {
        "size": TARGET_SIZE,
        "perspective_ms": verdict(persp, TARGETS["perspective_ms_max"]),
        "palette_build_ms": verdict(build, TARGETS["palette_build_ms_max"]),
        "memory_over_dem": memory,
    }


def run(
    sizes: Sequence[int] | None = None, *, quick: bool = False, coding: str = "palette"
) -> dict[str, Any]:
    """The whole scale benchmark as a JSON-ready dict (``sizes`` default by ``quick``)."""
    ns = tuple(sizes) if sizes else (QUICK_SIZES if quick else FULL_SIZES)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    with (
        tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp,
        progress("scale", len(ns) + 1) as bar,
    ):
        bar.note("device frames")
        frames: dict[str, Any] = {}
        try:
            frames = _frame_bench(ns, quick)
        except StationError as exc:  # the rest still measures; the report says why
            notes.append(f"no device frame figures: {exc}")
        bar.advance()
        for n in ns:
            bar.note(f"{n}^2")
            out = Path(tmp) / f"size{n}.json"
            args = [sys.executable, "-m", "station.apps.bench.scale"]
            args += [str(n), coding, "1" if quick else "0", str(out)]
            row = run_json_program(args, out, CHILD_TIMEOUT_S, f"the {n}^2 measurement")
            row.update(_frame_figures(frames.get(str(n))))
            rows.append(row)
            bar.advance()
    return {
        "benchmark": "scale",
        "quick": bool(quick),
        "coding": coding,
        "profile": PROFILE,
        "view_picture": [512, 384],
        "memory": "peak resident set (ru_maxrss) per stage, reset by /proc/self/clear_refs",
        "environment": environment(),
        "sizes": rows,
        "exponents": _exponents(rows),
        "targets": _targets(rows, coding),
        "notes": notes,
        "elapsed_s": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------- output


def _f(v: object, digits: int = 1) -> str:
    return "-" if not isinstance(v, (int, float)) else f"{v:,.{digits}f}"


def _cell(group: str, key: str, row: dict[str, Any]) -> object:
    """``row[group][key]``, None where the group is missing."""
    return (row.get(group) or {}).get(key)


def format_table(report: dict[str, Any]) -> str:
    """The report as plain tables: figures per size with their exponents, then the targets."""
    rows: list[dict[str, Any]] = report["sizes"]
    exps: dict[str, float | None] = report["exponents"]
    body: list[list[object]] = []

    def line(name: str, get: Callable[[dict[str, Any]], object], digits: int = 1) -> None:
        body.append([name, *(_f(get(r), digits) for r in rows), _f(exps.get(name), 2)])

    def extra(name: str, cells: Sequence[str]) -> None:
        body.append([name, *cells, ""])

    line("frame_ms.threads_1", partial(_cell, "frame_ms", "threads_1"), 2)
    line("frame_ms.threads_2", partial(_cell, "frame_ms", "threads_2"), 2)
    line("copy_ms", lambda r: r.get("copy_ms"), 2)
    extra(
        "  frame / copy, 1 | 2 threads",
        [" | ".join(_f(v, 2) for v in (r.get("frame_over_copy") or {}).values()) for r in rows],
    )
    line("dem_copy_ms", lambda r: r["dem_copy_ms"], 2)
    stages = [s for s in (rows[0]["build_ms"] if rows else {}) if s != "constant_albedo"]
    for stage in stages:
        line(f"build_ms.{stage}", partial(_cell, "build_ms", stage))
    line("build_total_ms", lambda r: r["build_total_ms"])
    extra("  build / dem copy", [_f(r["build_total_ms"] / r["dem_copy_ms"], 0) for r in rows])
    line("perspective_ms", lambda r: r["perspective_ms"])
    line("load_ms", lambda r: r["load_ms"])
    extra("  of it compiling", [_f(r["load_compile_ms"]) for r in rows])
    extra("  MB sent / MB/s", [f"{r['load_bytes'] / 1e6:.1f} / {r['load_MBps']:.1f}" for r in rows])
    for stage in ("build", "load", "perspective"):
        line(f"over_base_MB.{stage}", partial(_cell, "over_base_MB", stage))
    extra(
        "  own growth build|load|persp.",
        [" | ".join(_f(v, 0) for v in r["own_MB"].values()) for r in rows],
    )
    extra("  DEM float64 MB", [_f(r["dem_bytes"] / 2**20) for r in rows])
    extra("  device server peak MB", [_f(r["peak_rss_MB"]["device"]) for r in rows])
    title = (
        f"scale: synthetic DEMs, {report['coding']} build, {report['profile']} profile, "
        "perspective picture 512x384 (ms; MB of peak memory above the child's start)"
    )
    parts = [table(["quantity", *(f"{r['n']}^2" for r in rows), "exponent"], body, title=title)]
    parts.append(_targets_text(report["targets"]))
    note = blas_note()
    parts += [f"  note: {n}" for n in report.get("notes", [])] + ([f"  {note}"] if note else [])
    return "\n".join(parts)


def _targets_text(targets: dict[str, Any]) -> str:
    labels = {
        "perspective_ms": ("perspective view", "ms"),
        "palette_build_ms": ("palette build", "ms"),
        "memory_over_dem": ("peak memory / DEM float64 bytes", "x"),
    }
    lines = [f"  targets at {targets['size']}^2:"]
    for key, (what, unit) in labels.items():
        t = targets[key]
        state = "not measured" if t["ok"] is None else ("ok" if t["ok"] else "not ok")
        lines.append(f"    {what} <= {t['max']:g} {unit}: {_f(t['seen'], 1)} {unit}  {state}")
    stages = targets["memory_over_dem"].get("per_stage") or {}
    if stages:
        lines.append("      by stage: " + ", ".join(f"{k} {v:.1f} x" for k, v in stages.items()))
    return "\n".join(lines)


def _tick(value: float, _position: object) -> str:
    return f"{value:,.0f}" if value >= 1 else f"{value:g}"


def plot(report: dict[str, Any], path: Path) -> None:
    """Log-log picture of time (and memory) against pixels, each with its fitted exponent."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import FuncFormatter

    rows = report["sizes"]
    px = [r["pixels"] for r in rows]
    exps = report["exponents"]
    fig, (ax, axm) = plt.subplots(1, 2, figsize=(11, 4.6), width_ratios=(3, 2))
    series = [
        ("frame_ms.threads_1", "device frame, 1 thread", "o-"),
        ("frame_ms.threads_2", "device frame, 2 threads", "o--"),
        ("copy_ms", "frame copy bound", "k:"),
        ("build_total_ms", f"{report['coding']} build", "s-"),
        ("perspective_ms", "perspective view", "D-"),
        ("load_ms", "full load over the pty", "^-"),
    ]
    per = [_quantities(r) for r in rows]
    for key, name, style in series:
        ys = [q.get(key) for q in per]
        pts = [(x, y) for x, y in zip(px, ys, strict=True) if y]
        if pts:
            e = exps.get(key)
            label = f"{name} (N^{e:.2f})" if e is not None else name
            ax.plot(*zip(*pts, strict=True), style, label=label, ms=4)
    ax.axhline(TARGETS["perspective_ms_max"], color="grey", lw=0.8, ls="-.")
    ax.annotate(
        "3 s target (perspective, palette build)",
        (0.0, TARGETS["perspective_ms_max"]),
        xycoords=("axes fraction", "data"),
        xytext=(4, 3),
        textcoords="offset points",
        ha="left",
        fontsize=7,
    )
    ax.set(xscale="log", yscale="log", xlabel="DEM cells N", ylabel="time (ms)")
    ax.set_title("cost against size (exponent of N in the legend)", fontsize=10)
    low, high = ax.get_ylim()
    ax.set_ylim(low, high * 100)  # room above the curves for the legend
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, which="both", alpha=0.3)
    for k, marker in (("build", "s-"), ("load", "^-"), ("perspective", "D-")):
        e = exps.get(f"over_base_MB.{k}")
        ys = [r["over_base_MB"][k] for r in rows]
        axm.plot(px, ys, marker, ms=4, label=f"{k} (N^{e:.2f})" if e is not None else k)
    axm.plot(
        px,
        [TARGETS["memory_over_dem_max"] * r["dem_bytes"] / 2**20 for r in rows],
        "k:",
        label="10x DEM float64 (target)",
    )
    axm.set(xscale="log", yscale="log", xlabel="DEM cells N", ylabel="peak memory (MB)")
    axm.set_title("peak memory per stage, above the process's start", fontsize=10)
    axm.legend(fontsize=7, loc="upper left")
    for a in (ax, axm):
        a.yaxis.set_major_formatter(FuncFormatter(_tick))
    axm.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- command


def _main(args: argparse.Namespace) -> int:
    report = run(args.sizes, quick=args.quick, coding=args.coding)
    write_json(report, args.json)
    if args.png is not None:
        plot(report, args.png)
    print(format_table(report))
    return 0


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``scale`` to the ``station bench`` subcommands."""
    p = bench_subparsers.add_parser(
        "scale",
        help="cost against size: frame, build stages, perspective, load, memory",
        description=(
            "Measure, for synthetic DEMs of 512^2 to 4096^2, the device frame at 1 and 2 "
            "threads against its copy bound, the scene build per stage, the perspective "
            "view, the full load over the pty and the peak memory of each stage; fit the "
            "exponent of each against the pixels and check the targets at 4096^2."
        ),
    )
    p.add_argument("--quick", action="store_true", help="sizes 256 and 512, one repeat")
    p.add_argument(
        "--sizes",
        type=Integer("a DEM side in 3..4096", 3, 4096),
        nargs="+",
        metavar="N",
        help="DEM sides (default 512 1024 2048 4096; --quick 256 512)",
    )
    p.add_argument(
        "--coding",
        default="palette",
        choices=list(ORIENTATION_CODINGS),
        help="orientation coding of the build (default palette, the target's)",
    )
    p.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    p.add_argument("--png", type=PNG_FILE, metavar="FILE", help="draw the log-log plot here")
    p.set_defaults(func=_main)


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
