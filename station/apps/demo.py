"""``station demo``: a day and a haze range on the built-in scene, through the device.

The quick start's main command. It starts an emulated device (or uses ``--port``), loads
the Jacksboro scene, then moves the sun from sunrise to sunset of one day at the scene's
place (by date, time and place, in steps of local time) and sweeps the visibility through
a range of hazes. Every aspect change goes through the compiler and controller, which send
only what changed; the frame of each is read back, saved as PNG and measured against the
float64 reference. ``DIR/summary.json`` records, per update, what went over the wire and
how long it took, and the error of every frame and of all of them together.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import date, datetime, timedelta, timezone
from pathlib import Path
from typing import Any

from station.apps.arguments import Integer, Number
from station.apps.jsonout import write_json
from station.apps.progress import progress
from station.apps.recording import Recording, SheetLayout, contact_sheet
from station.files.images import load_image, save_image
from station.physics.sun import sun_position
from station.sessions.api import Session

__all__ = ["register", "run_demo", "day_times", "DemoPlan", "format_table", "by_change"]

JACKSBORO = (36.7, -84.4)  #: the DEM's place (DESIGN section 7)
SUMMER_SOLSTICE = date(2026, 6, 21)
EDT = -4.0  #: Eastern Daylight Time, the local time at Jacksboro in June
UTC_OFFSET = Number("a UTC offset in -14..14 hours", -14.0, 14.0)
STEP = Number("a step in 1..720 minutes", 1.0, 720.0)
FRAMES = Integer("a number of frames in 1..1000", 1, 1000)
SUNRISE_ELEVATION = -0.8333  #: true elevation of the sun's centre at sunrise (upper limb)


@dataclass(frozen=True)
class DemoPlan:
    """What the demo sweeps."""

    day: date = SUMMER_SOLSTICE
    utc_offset_h: float = EDT
    step_min: float = 30.0
    lat: float = JACKSBORO[0]
    lon: float = JACKSBORO[1]
    visibilities_km: tuple[float, ...] = (50.0, 20.0, 10.0, 5.0, 2.0, math.inf)
    haze_time: str = "10:00"  #: local time of the haze sweep
    scene: str = "sample:jacksboro"
    coding: str | None = None
    max_frames: int | None = None  #: cap on the day's frames (tests)

    @property
    def tz(self) -> timezone:
        return timezone(timedelta(hours=self.utc_offset_h))


def _crossing(lo: datetime, hi: datetime, lat: float, lon: float) -> datetime:
    """The instant between ``lo`` and ``hi`` at which the sun crosses the sunrise elevation."""

    def above(t: datetime) -> bool:
        return sun_position(t, lat, lon).true_elevation > SUNRISE_ELEVATION

    rising = not above(lo)
    for _ in range(40):  # bisection to well under a second
        mid = lo + (hi - lo) / 2
        if above(mid) == rising:
            hi = mid
        else:
            lo = mid
    return lo + (hi - lo) / 2


def day_times(plan: DemoPlan) -> list[datetime]:
    """Sunrise, every ``step_min`` of local time between, and sunset (tz-aware, local).

    Raises ``ValueError`` on a day without sunrise and sunset at that latitude.
    """
    start = datetime(plan.day.year, plan.day.month, plan.day.day, tzinfo=plan.tz)
    hours = [start + timedelta(minutes=10 * i) for i in range(24 * 6 + 1)]
    up = [sun_position(t, plan.lat, plan.lon).true_elevation > SUNRISE_ELEVATION for t in hours]
    rises = [i for i in range(len(up) - 1) if not up[i] and up[i + 1]]
    sets = [i for i in range(len(up) - 1) if up[i] and not up[i + 1]]
    if not rises or not sets or sets[-1] < rises[0]:
        raise ValueError(f"no sunrise and sunset on {plan.day} at {plan.lat}, {plan.lon}")
    sunrise = _crossing(hours[rises[0]], hours[rises[0] + 1], plan.lat, plan.lon)
    sunset = _crossing(hours[sets[-1]], hours[sets[-1] + 1], plan.lat, plan.lon)
    step = timedelta(minutes=plan.step_min)
    t = start
    while t <= sunrise:
        t += step
    times = [sunrise.replace(microsecond=0)]
    while t < sunset:
        times.append(t)
        t += step
    times.append(sunset.replace(microsecond=0))
    if plan.max_frames is not None and len(times) > plan.max_frames:
        keep = (
            [round(i * (len(times) - 1) / (plan.max_frames - 1)) for i in range(plan.max_frames)]
            if plan.max_frames > 1
            else [len(times) // 2]
        )
        times = [times[i] for i in keep]
    return times


def _km(v: float) -> str:
    return "off" if math.isinf(v) else f"{v:g} km"


def run_demo(
    out: Path,
    plan: DemoPlan = DemoPlan(),
    *,
    port: str | None = None,
    echo: Callable[[str], object] | None = print,
) -> dict[str, Any]:
    """Run the demo, write ``out/frames/*.png`` and ``out/summary.json``; return the summary."""
    started = time.perf_counter()
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    times = day_times(plan)
    hh, mm = (int(x) for x in plan.haze_time.split(":"))
    haze_at = datetime(plan.day.year, plan.day.month, plan.day.day, hh, mm, tzinfo=plan.tz)
    frames: list[dict[str, Any]] = []
    updates: list[dict[str, Any]] = []
    steps: list[tuple[str, datetime, float]] = [("time", t, math.inf) for t in times]
    steps.append(("time", haze_at, math.inf))  # the haze sweep's time, still clear
    steps += [("haze", haze_at, v) for v in plan.visibilities_km]
    with progress("demo", len(steps)) as bar, Session.open(port) as session:
        bar.note(f"loading {plan.scene}")
        session.scene(plan.scene, coding=plan.coding)
        session.place(plan.lat, plan.lon)
        recording = Recording(session)
        if echo is not None:
            for line in _table_head(plan.scene, session.profile.name, plan):
                echo(line)
        for number, (kind, when, visibility) in enumerate(steps):
            session.time(when)
            session.haze(visibility)
            take = recording.record()
            label = when.strftime("%H%M") if kind == "time" else _km(visibility).replace(" ", "")
            name = f"{number:02d}_{kind}_{label}.png"
            save_image(frames_dir / name, take.frame)
            az, el = session.aspect.sun()
            entry = take.update()
            updates.append(entry)
            frames.append(
                {
                    "file": f"frames/{name}",
                    "change": entry["change"],
                    "sweep": "day" if number < len(times) else "haze",
                    "local_time": when.isoformat(),
                    "sun": [round(az, 3), round(el, 3)],
                    "visibility_km": None if math.isinf(visibility) else visibility,
                    "error": take.error.to_json(),
                }
            )
            if echo is not None:
                echo(_table_row(number, frames[-1], entry))
            bar.advance(note=frames[-1]["file"])
        profile = session.profile.name
        link_stats = session.stats
        pool = recording.pool
    summary = {
        "scene": plan.scene,
        "profile": profile,
        "place": {"lat": plan.lat, "lon": plan.lon},
        "date": plan.day.isoformat(),
        "utc_offset_h": plan.utc_offset_h,
        "step_min": plan.step_min,
        "frames": frames,
        "updates": updates,
        "error": {"per_frame": [f["error"] for f in frames], "aggregate": pool.stats()},
        "by_change": by_change(updates),
        "link": {"bytes_sent": link_stats.bytes_sent, "bytes_received": link_stats.bytes_received},
        "elapsed_s": round(time.perf_counter() - started, 3),
    }
    summary["sheet"] = "day.png"
    day_sheet(out, frames, out / "day.png")
    write_json(out / "summary.json", summary)
    if echo is not None:
        for line in _table_foot(summary):
            echo(line)
    return summary


def day_sheet(out: Path, frames: list[dict[str, Any]], path: Path, most: int = 12) -> Path:
    """A sheet of up to ``most`` of the frames (evenly through the day, then the hazes)."""
    day = [f for f in frames if f["sweep"] == "day"]
    haze = [f for f in frames if f["sweep"] == "haze" and f["visibility_km"] is not None]
    haze = haze[: most // 3]
    n_day = max(1, min(len(day), most - len(haze)))
    picks = [day[round(i * (len(day) - 1) / max(n_day - 1, 1))] for i in range(n_day)] + haze
    titles = []
    for f in picks:
        vis = f["visibility_km"]
        what = (
            f"{f['local_time'][11:16]} el {f['sun'][1]:.1f}" if vis is None else f"haze {vis:g} km"
        )
        titles.append(f"{what} - RMS {f['error']['rmse']:.2f} DN")
    layout = SheetLayout(
        columns=min(4, len(picks)),
        panel_width=3.2,
        panel_height=2.9,
        title_height=0.4,
        dpi=100,
        panel_title_size=8.0,
        top=0.96,
    )
    return contact_sheet(
        path,
        [load_image(out / f["file"]) for f in picks],
        titles,
        "station demo: a June day at Jacksboro, then a range of hazes "
        "(frames read back from the device)",
        layout,
    )


#: The kinds of update the demo's averages keep apart: a scene load sends the banks, a sun
#: move only tables, a haze change tables and the write-back passes.
KINDS = {"scene": "scene load", "sun": "sun move", "haze": "haze change"}


def _kind(change: str) -> str:
    """``scene``, ``sun`` (sun, time or place moved) or ``haze`` (anything with haze)."""
    parts = change.split("+")
    if "scene" in parts:
        return "scene"
    if "haze" in parts:
        return "haze"
    if parts and set(parts) <= {"sun", "time"}:
        return "sun"
    return change


def by_change(updates: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per kind of update: how many, mean and largest bytes, mean ms, and bank reloads.

    An average over all updates mixes a bank reload (hundreds of kB) into table-only moves
    of a few hundred bytes; split by kind, each figure says what that kind of change costs.
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for u in updates:
        groups.setdefault(_kind(u["change"]), []).append(u)
    out: dict[str, dict[str, Any]] = {}
    for kind, us in groups.items():
        sizes = [u["wire"]["bytes"] for u in us]
        tables_only = [u["wire"]["bytes"] for u in us if u["wire"]["banks"] == 0]
        out[kind] = {
            "updates": len(us),
            "mean_bytes": round(sum(sizes) / len(sizes), 1),
            "max_bytes": max(sizes),
            "mean_update_ms": round(sum(u["update_ms"] for u in us) / len(us), 3),
            "with_bank_loads": len(us) - len(tables_only),
            "mean_bytes_without_bank_loads": (
                round(sum(tables_only) / len(tables_only), 1) if tables_only else None
            ),
        }
    return out


_HEAD = (
    f"{'#':>2} {'change':<12} {'local':>5} {'sun az':>7} {'el':>6} {'haze':>7} "
    f"{'bytes':>8} {'luts':>4} {'banks':>5} {'passes':>6} {'ms':>7} "
    f"{'rms':>5} {'p99':>5} {'max':>5}"
)


def _table_head(scene: str, profile: str, plan: DemoPlan) -> list[str]:
    return [
        f"demo: {scene} on {profile}, {plan.day.isoformat()} at {plan.lat}N {-plan.lon}W",
        _HEAD,
        "-" * len(_HEAD),
    ]


def _table_row(i: int, f: dict[str, Any], u: dict[str, Any]) -> str:
    w, e = u["wire"], f["error"]
    vis = f["visibility_km"]
    return (
        f"{i:>2} {u['change']:<12} {f['local_time'][11:16]:>5} {f['sun'][0]:>7.1f} "
        f"{f['sun'][1]:>6.1f} {'off' if vis is None else f'{vis:g}km':>7} "
        f"{w['bytes']:>8} {w['luts']:>4} {w['banks']:>5} {w['passes']:>6} "
        f"{u['update_ms']:>7.1f} {e['rmse']:>5.2f} {e['p99']:>5.2f} {e['max']:>5.2f}"
    )


def _table_foot(summary: dict[str, Any]) -> list[str]:
    agg = summary["error"]["aggregate"]
    kinds = summary.get("by_change") or by_change(summary["updates"])
    lines = [
        "-" * len(_HEAD),
        f"{len(summary['frames'])} frames; error over all: RMS {agg['rmse']:.2f} DN, "
        f"p99 {agg['p99']:.2f}, max {agg['max']:.2f}; {summary['elapsed_s']:.1f} s in all",
    ]
    for kind, k in kinds.items():
        n = k["updates"]
        line = (
            f"{KINDS.get(kind, kind)}: {n} update{'s' if n != 1 else ''}, "
            f"{k['mean_bytes']:.0f} bytes and {k['mean_update_ms']:.1f} ms on average"
        )
        if k["with_bank_loads"] and k["mean_bytes_without_bank_loads"] is not None:
            line += (
                f" ({k['with_bank_loads']} of them loaded banks; the others "
                f"{k['mean_bytes_without_bank_loads']:.0f} bytes)"
            )
        elif k["with_bank_loads"] and kind != "scene":
            line += " (all reloaded banks)"
        lines.append(line)
    return lines


def format_table(summary: dict[str, Any]) -> str:
    """The readable table ``station demo`` prints, a row as each frame is recorded."""
    plan = DemoPlan(
        day=date.fromisoformat(summary["date"]),
        lat=summary["place"]["lat"],
        lon=summary["place"]["lon"],
    )
    rows = _table_head(summary["scene"], summary["profile"], plan)
    rows += [
        _table_row(i, f, u)
        for i, (f, u) in enumerate(zip(summary["frames"], summary["updates"], strict=True))
    ]
    return "\n".join(rows + _table_foot(summary))


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "demo",
        help="sweep a day and a haze range on the built-in scene through the device",
        description="Start an emulated device, sweep the sun from sunrise to sunset at "
        "Jacksboro (36.7N 84.4W) and a range of visibilities, save the frames "
        "and DIR/summary.json (wire cost and error per update).",
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--port", help="use this device instead of starting one")
    p.add_argument(
        "--date",
        type=date.fromisoformat,
        default=SUMMER_SOLSTICE,
        help="the day (default: %(default)s)",
    )
    p.add_argument(
        "--utc-offset",
        type=UTC_OFFSET,
        default=EDT,
        help="local time zone in hours from UTC (default: %(default)s, EDT)",
    )
    p.add_argument("--step", type=STEP, default=30.0, help="minutes of local time per step, 1..720")
    p.add_argument("--coding", help="orientation coding (default: the scene's default)")
    p.add_argument("--frames", type=FRAMES, default=None, help=argparse.SUPPRESS)  # quick tests
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    plan = DemoPlan(
        day=args.date,
        utc_offset_h=args.utc_offset,
        step_min=args.step,
        coding=args.coding,
        max_frames=args.frames,
    )
    if args.frames is not None:
        plan = dataclasses.replace(plan, visibilities_km=(10.0, math.inf))
    run_demo(args.out, plan, port=args.port)
    print(f"frames and summary.json written to {args.out}")
    return 0
