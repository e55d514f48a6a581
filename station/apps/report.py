"""Accuracy and update-cost tables of the compiler on the Jacksboro scene (re-runnable).

``station report [--quick] [--json FILE]`` (or ``python -m station.apps.report``) starts
``devicesim serve`` (one per profile), renders every case x coding x method through the
real link and prints two Markdown tables: the error against the float64 reference (DN:
rmse, p99, max; computed on the station's prediction of the frame, verified by the
device's frame CRC) and what typical updates cost on the wire (bytes, LUT slices, banks,
passes, milliseconds) and on the whole line (bytes each way of the update and of its
verification, seconds at 9600, 115200 and 1 Mbaud). The functions take a
``connect(profile_name)`` context-manager factory that gives a ``DeviceConnection``, so the
same tables can be produced against any device.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from station.apps.arguments import JSON_FILE, StationParser
from station.apps.bench.harness import median, table, write_json
from station.apps.progress import progress
from station.aspect import Aspect
from station.controller import BAUD_RATES, Station
from station.errors import PlanError, StationError
from station.transport.connect import DeviceConnection, connect

if TYPE_CHECKING:  # the scene package (SciPy, scikit-image) is imported when a scene is built
    from station.scene.bundle import SceneBundle

__all__ = ["CASES", "error_table", "update_costs", "markdown", "main", "register"]

SUN: dict[str, Any] = dict(sun_azimuth=315.0, sun_elevation=45.0)
CODINGS = ("paper44", "palette", "linear3", "pair88")
# (label, albedo, visibility_km, monochrome, shading)
CASES = (
    ("illumination (Fig. 4)", "constant", math.inf, False, True),
    ("shading + visibility, colour (Fig. 6)", "constant", 10.0, False, True),
    ("shading + visibility, mono", "constant", 10.0, True, True),
    ("albedo x shading, mono (Fig. 5)", "photo", math.inf, True, True),
    ("albedo x shading, colour", "photo", math.inf, False, True),
    ("albedo x shading + visibility, mono", "photo", 10.0, True, True),
    ("albedo x shading + visibility, colour", "photo", 10.0, False, True),
    ("visibility (case 2), mono, constant albedo", "constant", 10.0, True, False),
    ("visibility (case 2), colour, constant albedo", "constant", 10.0, False, False),
    ("visibility (case 2), mono, photo albedo", "photo", 10.0, True, False),
    ("visibility (case 2), colour, photo albedo", "photo", 10.0, False, False),
)
# Case 2 (no shading) reads no orientation bank: one coding stands for all.
CASE2_CODINGS = ("paper44",)

#: Opens the device for a profile name (``connect`` by default).
Connect = Callable[[str], contextlib.AbstractContextManager[DeviceConnection]]


def _profile(coding: str) -> str:
    return "extended" if coding == "pair88" else "gmr270"


def _local(profile: str) -> DeviceConnection:
    """A fresh ``devicesim serve`` of ``profile``, its link and its video output."""
    return connect(profile=profile)


def _scene(coding: str, albedo: str) -> SceneBundle:
    from station.scene.bundle import load_scene

    return load_scene("sample:jacksboro", coding=coding, albedo=albedo)


def error_table(
    device: Connect = _local,
    codings: tuple[str, ...] = CODINGS,
    cases: tuple[tuple[str, str, float, bool, bool], ...] = CASES,
    methods: tuple[str, ...] = ("cascade", "multipass"),
) -> list[dict[str, Any]]:
    """One row per case x coding x method: error stats, plan summary, wire cost."""
    rows: list[dict[str, Any]] = []
    with progress("error table", len(codings) * len(cases)) as bar:
        for coding in codings:
            with device(_profile(coding)) as dev:
                for label, albedo, vis, mono, shading in cases:
                    bar.advance(note=f"{coding} {label}")
                    if not shading and coding not in CASE2_CODINGS:
                        continue
                    try:
                        scene = _scene(coding, albedo)
                    except (StationError, AttributeError, ImportError) as exc:
                        rows.append(
                            dict(
                                case=label,
                                coding=coding,
                                method="-",
                                note=f"scene unavailable: {exc}",
                            )
                        )
                        continue
                    for method in methods if math.isfinite(vis) or albedo == "photo" else ("auto",):
                        aspect = Aspect(
                            **SUN,
                            visibility_km=vis,
                            albedo=albedo,
                            monochrome=mono,
                            method=method,
                            shading=shading,
                        )
                        station = Station(dev.link, scene, video=dev.video)
                        try:
                            rep = station.apply(aspect)
                        except PlanError as exc:
                            rows.append(
                                dict(
                                    case=label,
                                    coding=coding,
                                    method=method,
                                    note=f"PlanError: {exc}",
                                )
                            )
                            continue
                        err = station.error()
                        rows.append(
                            dict(
                                case=label,
                                coding=coding,
                                method=rep.plan.method,
                                rmse=err.rmse,
                                p99=err.p99,
                                max=err.max,
                                passes=len(rep.plan.passes),
                                banks=rep.plan.banks_used,
                                bytes=rep.wire.bytes,
                                note=""
                                if shading
                                else "no orientation bank: " + ", ".join(sorted(rep.plan.banks)),
                            )
                        )
    return rows


def update_costs(device: Connect = _local, repeats: int = 7) -> list[dict[str, Any]]:
    """Wire cost (of the first) and median latency (of ``repeats``) of typical updates."""
    base = Aspect(**SUN)
    scenarios: list[tuple[str, str, Aspect, Aspect]] = []
    for coding in CODINGS:
        scenarios.append((coding, "sun move", base, base.with_(sun_azimuth=300.0)))
    for coding in ("paper44", "palette"):
        scenarios.append(
            (coding, "sun move, sun below horizon", base, base.with_(sun_elevation=-3.0))
        )
    hz = base.with_(visibility_km=10.0, method="multipass", monochrome=True)
    scenarios += [
        ("paper44", "haze change, multipass mono", hz, hz.with_(visibility_km=4.0)),
        ("paper44", "sun move, multipass mono haze", hz, hz.with_(sun_azimuth=300.0)),
        (
            "paper44",
            "haze change, cascade mono",
            hz.with_(method="cascade"),
            hz.with_(method="cascade", visibility_km=4.0),
        ),
        (
            "palette",
            "haze change, multipass colour",
            base.with_(visibility_km=10.0, method="multipass"),
            base.with_(visibility_km=4.0, method="multipass"),
        ),
        (
            "linear3",
            "haze change, cascade colour",
            base.with_(visibility_km=10.0),
            base.with_(visibility_km=4.0),
        ),
        ("paper44", "no change", base, base),
    ]
    v2 = base.with_(visibility_km=10.0, shading=False)  # case 2: the sun changes nothing
    scenarios += [
        ("paper44", "haze change, case 2 constant colour", v2, v2.with_(visibility_km=4.0)),
        ("paper44", "sun move, case 2", v2, v2.with_(sun_azimuth=300.0)),
    ]
    rows: list[dict[str, Any]] = []
    with progress("update costs", len(scenarios)) as bar:
        for coding, label, first, second in scenarios:
            bar.advance(note=f"{coding} {label}")
            with device(_profile(coding)) as dev:
                station = Station(dev.link, _scene(coding, "constant"), video=dev.video)
                station.apply(first)
                station.verify()
                reps = []
                verify0 = station.line["verify"]
                verify = verify0
                for i in range(repeats):  # back and forth: every update is of the same kind
                    reps.append(station.apply(second if i % 2 == 0 else first))
                    if i == 0:
                        station.verify()
                        verify = station.line["verify"] - verify0
                rep = reps[0]
                line = rep.line + verify
                rows.append(
                    dict(
                        coding=coding,
                        update=label,
                        change=rep.change,
                        **rep.wire.to_json(),
                        line_sent=line.sent,
                        line_received=line.received,
                        verify_bytes=verify.total,
                        **{f"s_at_{b}": round(line.seconds(b), 4) for b in BAUD_RATES},
                        update_ms=median([r.update_ms for r in reps]),
                        compile_ms=median([r.compile_ms for r in reps]),
                    )
                )
    return rows


def markdown(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """``rows`` as a Markdown table of ``columns`` (a missing value is an empty cell)."""
    return table(columns, [[r.get(c, "") for c in columns] for r in rows], markdown=True)


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="illumination cases only")
    parser.add_argument(
        "--json", type=JSON_FILE, metavar="FILE", help="also write the rows as JSON (.json)"
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``report`` to the station's command line."""
    p = subparsers.add_parser(
        "report",
        help="error and update-cost tables of every case, coding and method",
        description=__doc__.split("\n\n")[0],
    )
    _add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    cases = CASES[:1] if args.quick else CASES
    errors = error_table(cases=cases)
    costs = update_costs()
    print("## Error against the float64 reference (Jacksboro, sun 315/45, DN)\n")
    print(
        markdown(
            errors,
            ["case", "coding", "method", "rmse", "p99", "max", "passes", "banks", "bytes", "note"],
        )
    )
    print("\n## Update costs\n")
    print(
        markdown(
            costs,
            [
                "coding",
                "update",
                "change",
                "bytes",
                "luts",
                "banks",
                "passes",
                "commits",
                "line_sent",
                "line_received",
                "verify_bytes",
                *(f"s_at_{b}" for b in BAUD_RATES),
                "update_ms",
                "compile_ms",
            ],
        )
    )
    write_json({"errors": errors, "updates": costs}, args.json)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m station.apps.report``: the same as ``station report``."""
    parser = StationParser(
        prog="python -m station.apps.report", description=__doc__.split("\n\n")[0]
    )
    _add_arguments(parser)
    try:
        return _run(parser.parse_args(argv))
    except StationError as exc:
        print(f"station report: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
