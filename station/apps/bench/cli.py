"""``station bench``: device frames and link (``device``), scene builds, physics figures.

The frame figures come from the simulator's own benchmark, run as a separate program
(``python -m devicesim.bench_frame --json``) so the station keeps to the protocol and never
imports the device; the link figures come from ``station.apps.bench.link``.
"""

from __future__ import annotations

import argparse
from typing import Any

from station.apps.arguments import JSON_FILE, PROFILE_NAMES
from station.apps.bench import accuracy as accuracy_bench
from station.apps.bench import console as console_bench
from station.apps.bench import faults as faults_bench
from station.apps.bench import physics as physics_bench
from station.apps.bench import scale as scale_bench
from station.apps.bench import scene as scene_bench
from station.apps.bench import shadows as shadows_bench
from station.apps.bench import stress as stress_bench
from station.apps.bench.harness import cell, device_bench, table, write_json
from station.apps.bench.link import FULL, QUICK, format_line_budget, run_link_bench

__all__ = ["register", "run_frame_bench", "format_table"]

FRAME_BENCH_TIMEOUT_S = 1800.0
FRAME_SIZES = (512, 1024, 2048, 4096)  #: the extended profile's range, for ``bench device``
QUICK_FRAME_SIZES = (512, 1024)  #: ``--quick``: the sizes that take seconds, not minutes
#: program shapes of ``frame[size][shape]`` (the simulator's ``SHAPE_NAMES``), in order
FRAME_SHAPES = (
    "two_bank",
    "cascade",
    "pair",
    "pair_ranked",
    "three_bank",
    "general",
    "write_back",
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    bench = subparsers.add_parser("bench", help="benchmarks", description="Benchmarks.")
    sub = bench.add_subparsers(dest="bench_command", required=True, metavar="BENCHMARK")
    device = sub.add_parser(
        "device",
        help="device frame speed and link rates against same-run baselines",
        description=(
            "Time device frames (fast path, staged reference, float32 NumPy, np.copyto) and "
            "the link (raw pty rate, bank loads, LUT round trips, commit to video frame)."
        ),
    )
    device.add_argument("--quick", action="store_true", help="fewer repeats (under a minute)")
    device.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    device.add_argument(
        "--profile",
        default="gmr270",
        choices=PROFILE_NAMES,
        help="device profile for the link part (default gmr270)",
    )
    device.add_argument(
        "--skip-frame", action="store_true", help="only the link part (no device frame benchmark)"
    )
    device.set_defaults(func=_bench_device)
    scene_bench.add_parser(sub)
    accuracy_bench.add_parser(sub)
    physics_bench.add_parser(sub)
    scale_bench.add_parser(sub)
    faults_bench.add_parser(sub)
    console_bench.add_parser(sub)
    stress_bench.add_parser(sub)
    shadows_bench.add_parser(sub)


def run_frame_bench(quick: bool) -> dict[str, Any]:
    """The simulator's frame benchmark, run as a separate program; its per-size results."""
    sizes = QUICK_FRAME_SIZES if quick else FRAME_SIZES
    options = ["--sizes", *(str(n) for n in sizes), *(["--quick"] if quick else [])]
    return device_bench(options, "frame", FRAME_BENCH_TIMEOUT_S, "frame benchmark")


def format_table(report: dict[str, Any]) -> str:
    """A readable table of ``report`` (the structure written with ``--json``)."""
    parts: list[str] = []
    frames = {k: v for k, v in (report.get("frame") or {}).items() if isinstance(v, dict)}
    if frames:
        keys: list[str] = []
        for row in frames.values():
            keys += [k for k, v in row.items() if k not in keys and isinstance(v, (int, float))]
        parts.append(
            table(
                ["device frame (ms; ratios plain)", *(f"{n}^2" for n in frames)],
                [[key, *(row.get(key, "") for row in frames.values())] for key in keys],
                indent=0,
            )
        )
        shapes = [
            s for s in FRAME_SHAPES if any(isinstance(r.get(s), dict) for r in frames.values())
        ]
        if shapes:
            parts.append(
                table(
                    ["program shape: ms (x copy, x two-bank)", *(f"{n}^2" for n in frames)],
                    [
                        [shape, *(_shape_cell(row.get(shape)) for row in frames.values())]
                        for shape in shapes
                    ],
                    indent=0,
                )
            )
    link = report.get("link")
    if link:
        targets = link["targets"]
        rows: list[list[object]] = [
            ["raw pty (baseline)", link["raw_pty_MBps"], "MB/s"],
            ["bank load, verified", link["bank_load_MBps"], "MB/s"],
            [
                "  bank load / raw (paired)",
                link["bank_load_vs_raw"],
                f"target >= {targets['bank_load_vs_raw_min']:.2f}: "
                + cell(targets["bank_load_ok"]),
            ],
            [
                "LUT round trip, median",
                link["lut_rtt_us_median"],
                f"us  target < {targets['lut_rtt_us_max']:.0f}: " + cell(targets["lut_rtt_ok"]),
            ],
            ["LUT round trip, p99", link["lut_rtt_us_p99"], "us"],
            ["commit to video, median", link["commit_to_frame_ms_median"], "ms"],
            ["commit to video, p99", link["commit_to_frame_ms_p99"], "ms"],
            ["  same, faithful timing", link["commit_to_frame_ms_median_faithful"], "ms"],
        ]
        parts.append(table(["link", "", ""], rows, align="lrl"))
        breakdown = link.get("rtt_breakdown_us")
        if breakdown:
            parts.append(
                table(
                    ["LUT round trip breakdown", "us (median)"],
                    [[k, v] for k, v in breakdown.items()],
                    align="lr",
                )
            )
        moves = link.get("sun_move_ms")
        if moves:
            ok = targets.get("sun_move_ok")
            rows = [[k, v] for k, v in moves.items()]
            rows.append(["target: median <= 2 ms", "" if ok is None else cell(ok)])
            parts.append(table(["sun move, apply -> video", "ms"], rows, align="lr"))
        if link.get("line_budget"):
            parts.append(format_line_budget(link["line_budget"]))
    return "\n".join(parts)


def _shape_cell(figures: object) -> str:
    if not isinstance(figures, dict):
        return ""
    return f"{figures['ms']:.3f} ({figures['over_copy']:.2f}, {figures['over_two_bank']:.2f})"


def _bench_device(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {}
    if not args.skip_frame:
        report["frame"] = run_frame_bench(args.quick)
    report["link"] = run_link_bench(QUICK if args.quick else FULL, profile=args.profile)
    report["quick"] = bool(args.quick)
    write_json(report, args.json)
    print(format_table(report))
    return 0
