"""Accuracy and update-cost tables of the compiler on the Jacksboro scene (re-runnable).

``python -m station.apps.report [--quick] [--json FILE]`` starts ``devicesim serve``
(one per profile), renders every case x coding x method through the real link and prints
two Markdown tables: the error against the float64 reference (DN: rmse, p99, max) and what
typical updates cost on the wire (bytes, LUT slices, banks, passes, milliseconds).
The functions take a ``connect(profile_name)`` context-manager factory, so the same tables
can be produced against any device (the tests use an in-process one).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import statistics
import sys
from collections.abc import Callable, Iterator
from typing import Any

from station.aspect import Aspect
from station.errors import PlanError, StationError

__all__ = ["CASES", "error_table", "update_costs", "markdown", "main"]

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

Connect = Callable[[str], contextlib.AbstractContextManager[Any]]


def _profile(coding: str) -> str:
    return "extended" if coding == "pair88" else "gmr270"


def _scene(coding: str, albedo: str) -> Any:
    from station.scene.bundle import load_scene

    return load_scene("sample:jacksboro", coding=coding, albedo=albedo)


def error_table(connect: Connect, codings: tuple[str, ...] = CODINGS,
                cases: tuple[tuple[str, str, float, bool, bool], ...] = CASES,
                methods: tuple[str, ...] = ("cascade", "multipass")) -> list[dict[str, Any]]:
    """One row per case x coding x method: error stats, plan summary, wire cost."""
    from station.controller import Station

    rows: list[dict[str, Any]] = []
    for coding in codings:
        with connect(_profile(coding)) as link:
            for label, albedo, vis, mono, shading in cases:
                if not shading and coding not in CASE2_CODINGS:
                    continue
                try:
                    scene = _scene(coding, albedo)
                except (StationError, AttributeError, ImportError) as exc:
                    rows.append(dict(case=label, coding=coding, method="-",
                                     note=f"scene unavailable: {exc}"))
                    continue
                for method in methods if math.isfinite(vis) or albedo == "photo" else ("auto",):
                    aspect = Aspect(**SUN, visibility_km=vis, albedo=albedo, monochrome=mono,
                                    method=method, shading=shading)
                    station = Station(link, scene, video=getattr(link, "video", None))
                    try:
                        rep = station.apply(aspect)
                    except PlanError as exc:
                        rows.append(dict(case=label, coding=coding, method=method,
                                         note=f"PlanError: {exc}"))
                        continue
                    err = station.error()
                    rows.append(dict(case=label, coding=coding, method=rep.plan["method"],
                                     rmse=err.rmse, p99=err.p99, max=err.max,
                                     passes=len(rep.plan["passes"]),
                                     banks=rep.plan["banks_used"], bytes=rep.wire.bytes,
                                     note="" if shading else "no orientation bank: "
                                     + ", ".join(sorted(rep.plan["banks"]))))
    return rows


def update_costs(connect: Connect, repeats: int = 7) -> list[dict[str, Any]]:
    """Wire cost (of the first) and median latency (of ``repeats``) of typical updates."""
    from station.controller import Station

    base = Aspect(**SUN)
    scenarios: list[tuple[str, str, Aspect, Aspect]] = []
    for coding in CODINGS:
        scenarios.append((coding, "sun move", base, base.with_(sun_azimuth=300.0)))
    for coding in ("paper44", "palette"):
        scenarios.append((coding, "sun move, sun below horizon", base,
                          base.with_(sun_elevation=-3.0)))
    hz = base.with_(visibility_km=10.0, method="multipass", monochrome=True)
    scenarios += [
        ("paper44", "haze change, multipass mono", hz, hz.with_(visibility_km=4.0)),
        ("paper44", "sun move, multipass mono haze", hz, hz.with_(sun_azimuth=300.0)),
        ("paper44", "haze change, cascade mono", hz.with_(method="cascade"),
         hz.with_(method="cascade", visibility_km=4.0)),
        ("palette", "haze change, multipass colour", base.with_(visibility_km=10.0,
                                                                method="multipass"),
         base.with_(visibility_km=4.0, method="multipass")),
        ("linear3", "haze change, cascade colour", base.with_(visibility_km=10.0),
         base.with_(visibility_km=4.0)),
        ("paper44", "no change", base, base),
    ]
    v2 = base.with_(visibility_km=10.0, shading=False)  # case 2: the sun changes nothing
    scenarios += [
        ("paper44", "haze change, case 2 constant colour", v2, v2.with_(visibility_km=4.0)),
        ("paper44", "sun move, case 2", v2, v2.with_(sun_azimuth=300.0)),
    ]
    rows: list[dict[str, Any]] = []
    for coding, label, first, second in scenarios:
        with connect(_profile(coding)) as link:
            station = Station(link, _scene(coding, "constant"), video=getattr(link, "video", None))
            station.apply(first)
            reps = []
            for i in range(repeats):  # back and forth: every update is of the same kind
                reps.append(station.apply(second if i % 2 == 0 else first))
            rep = reps[0]
            rows.append(dict(coding=coding, update=label, change=rep.change,
                             **rep.wire.to_json(),
                             update_ms=statistics.median(r.update_ms for r in reps),
                             compile_ms=statistics.median(r.compile_ms for r in reps)))
    return rows


def markdown(rows: list[dict[str, Any]], columns: list[str]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3f}" if abs(v) < 100 else f"{v:.0f}"
        return str(v)

    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        out.append("| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |")
    return "\n".join(out)


@contextlib.contextmanager
def _device(profile: str) -> Iterator[Any]:
    """A fresh ``devicesim serve`` and a link to it (video too, for update latency)."""
    from station.transport.device_process import DeviceProcess
    from station.transport.link import Link
    from station.transport.video import VideoReader

    with DeviceProcess.start(profile=profile) as dev, Link.open(dev.port) as link:
        video = None
        with contextlib.suppress(StationError, OSError):
            video = VideoReader(dev.video)
        try:
            yield _WithVideo(link, video)
        finally:
            if video is not None:
                video.close()


class _WithVideo:
    """A link that also hands its video reader to the Station (see ``Station(video=)``)."""

    def __init__(self, link: Any, video: Any) -> None:
        self._link, self.video = link, video

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m station.apps.report",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="illumination cases only")
    parser.add_argument("--json", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    cases = CASES[:1] if args.quick else CASES
    errors = error_table(_device, cases=cases)
    costs = update_costs(_device)
    print("## Error against the float64 reference (Jacksboro, sun 315/45, DN)\n")
    print(markdown(errors, ["case", "coding", "method", "rmse", "p99", "max", "passes",
                            "banks", "bytes", "note"]))
    print("\n## Update costs\n")
    print(markdown(costs, ["coding", "update", "change", "bytes", "luts", "banks", "passes",
                           "commits", "update_ms", "compile_ms"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"errors": errors, "updates": costs}, fh, indent=2, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
