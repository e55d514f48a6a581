"""``station figures --out DIR``: the paper's Figures 4, 5 and 6, rendered through the device.

Each sheet is a grid of frames read back from an emulated display processor (started here
unless ``--port`` names one) after ``Station.apply`` of one aspect, titled with the aspect
and the frame's error against the float64 reference:

- Figure 4: a sun sweep on constant albedo (the plan view of Jacksboro);
- Figure 5: albedo from the deshaded aerial photograph, under several suns;
- Figure 6: a perspective view under a range of visibilities;
- beyond the paper, ``--only shadows``: a low sun over Jacksboro without and with cast
  shadows and sky light (``shadows.png``; its exact reference marches the DEM and integrates
  the sky densely, about a minute of work, so the default run leaves it out).

``DIR/figures.json`` holds the per-frame errors and update costs. The sweep and the sheet
are the demo's (``station.apps.recording``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from station.apps.arguments import Integer
from station.apps.jsonout import write_json
from station.apps.progress import Tracker, progress
from station.apps.recording import Recording, SheetLayout, contact_sheet, plan_json
from station.sessions.api import Session

__all__ = [
    "register",
    "FigureSpec",
    "FIGURES",
    "SHADOW_SHEET",
    "SHADOW_SUNS",
    "render_figures",
    "render_shadow_sheet",
]


@dataclass(frozen=True)
class Panel:
    """One frame of a sheet: a sun and a visibility."""

    azimuth: float
    elevation: float
    visibility_km: float = math.inf

    def label(self, haze: bool) -> str:
        if haze:
            return "clear" if math.isinf(self.visibility_km) else f"V {self.visibility_km:g} km"
        return f"az {self.azimuth:g} el {self.elevation:g}"


@dataclass(frozen=True)
class FigureSpec:
    """One sheet: the scene and the aspects of its panels."""

    key: str
    title: str
    scene: str
    view: str = "plan"
    albedo: str = "constant"
    haze: bool = False  #: panels differ by visibility (titles name it)
    panels: tuple[Panel, ...] = field(default_factory=tuple)


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec(
        "fig4",
        "Figure 4 - sun sweep, constant albedo",
        "sample:jacksboro",
        panels=(
            Panel(315, 45),
            Panel(45, 30),
            Panel(135, 20),
            Panel(225, 60),
            Panel(270, 10),
            Panel(180, 75),
        ),
    ),
    FigureSpec(
        "fig5",
        "Figure 5 - albedo from the deshaded photograph",
        "sample:jacksboro",
        albedo="photo",
        panels=(Panel(315, 45), Panel(90, 20), Panel(180, 60), Panel(270, 10)),
    ),
    FigureSpec(
        "fig6",
        "Figure 6 - perspective view, range of visibilities",
        "sample:jacksboro",
        view="perspective",
        haze=True,
        # The default perspective camera sees the terrain from 22 to 51 km away, so the
        # range that shows the haze thickening spans tens to hundreds of km.
        panels=tuple(Panel(135, 35, v) for v in (math.inf, 400, 200, 100, 50, 20)),
    ),
)


#: The key of the shadow sheet (beyond the paper; not rendered unless asked for).
SHADOW_SHEET = "shadows"
#: Low suns of the shadow sheet (azimuth, elevation): the issue's 10 degrees from the
#: north-west, and a morning sun from the south-east.
SHADOW_SUNS = ((300.0, 10.0), (135.0, 12.0))


def _layout(n: int, shape: tuple[int, ...]) -> SheetLayout:
    """Two columns for 2 or 4 panels, else up to three; panels keep the frame's aspect."""
    h, w = shape[:2]
    panel_w = 4.0
    return SheetLayout(
        columns=2 if n in (2, 4) else min(3, n),
        panel_width=panel_w,
        panel_height=panel_w * h / w + 0.45,
        title_height=0.7,
        dpi=110,
        panel_title_size=8.5,
        top=0.95,
    )


def render_figure(
    session: Session,
    spec: FigureSpec,
    out: Path,
    panels: int | None = None,
    coding: str | None = None,
    bar: Tracker | None = None,
) -> dict[str, Any]:
    """Render one sheet through the device; returns its JSON record."""
    chosen = spec.panels[:panels] if panels else spec.panels
    session.scene(spec.scene, view=spec.view, albedo=spec.albedo, coding=coding)
    frames: list[np.ndarray] = []
    titles: list[str] = []
    records: list[dict[str, Any]] = []
    recording = Recording(session)
    for panel in chosen:
        session.sun(panel.azimuth, panel.elevation)
        session.haze(panel.visibility_km)
        take = recording.record()
        err = take.error.to_json()
        titles.append(f"{panel.label(spec.haze)} - RMS {err['rmse']:.2f} DN, max {err['max']:.3g}")
        frames.append(take.frame)
        if bar is not None:
            bar.advance(note=f"{spec.key} {panel.label(spec.haze)}")
        records.append(
            {
                "title": titles[-1],
                "sun": [panel.azimuth, panel.elevation],
                "visibility_km": None if math.isinf(panel.visibility_km) else panel.visibility_km,
                "error": err,
                **take.update(),
            }
        )
    program = session.station.program
    plan = program.plan.to_json() if program is not None else {}
    subtitle = (
        f"{spec.scene}, {spec.view} view, {plan.get('coding', '?')} coding, "
        f"{plan.get('method', '?')}, through the {session.profile.name} device"
    )
    file = f"{spec.key}.png"
    contact_sheet(
        out / file,
        frames,
        titles,
        f"{spec.title}\n{subtitle}",
        _layout(len(frames), frames[0].shape),
    )
    return {
        "title": spec.title,
        "file": file,
        "scene": spec.scene,
        "view": spec.view,
        "albedo": spec.albedo,
        "plan": plan_json(plan),
        "frames": records,
        "aggregate": recording.pool.stats(),
    }


def render_shadow_sheet(
    session: Session,
    out: Path,
    *,
    scene_spec: str = "sample:jacksboro",
    suns: tuple[tuple[float, float], ...] = SHADOW_SUNS,
    bar: Tracker | None = None,
) -> dict[str, Any]:
    """The shadow sheet: each sun without, then with cast shadows and sky light.

    Its own station on the session's link (the session's station is not used after it).
    Each panel is titled with its error against the float64 reference of its own aspect;
    a shadowed one also with its share of wrong-side shadow pixels.
    """
    from station.apps.render import shadow_json
    from station.aspect import Aspect
    from station.controller import Station
    from station.scene.bundle import load_scene

    scene = load_scene(scene_spec)  # the station gives a sample its horizon banks when asked
    station = Station(session.link, scene, tone=session.tone, video=session.video)
    frames: list[np.ndarray] = []
    titles: list[str] = []
    records: list[dict[str, Any]] = []
    for az, el in suns:
        plain = Aspect(sun_azimuth=az, sun_elevation=el)
        for aspect in (plain, plain.with_(shadows=True, skylight=True)):
            report = station.apply(aspect)
            frame = np.asarray(station.frame())
            err = station.error(frame).to_json()
            record: dict[str, Any] = {
                "sun": [az, el],
                "shadows": aspect.shadows,
                "skylight": aspect.skylight,
                "error": err,
                "wire": {"bytes": report.wire.bytes, "banks": report.wire.banks},
            }
            label = f"az {az:g} el {el:g}"
            if aspect.shadows:
                program = station.program
                assert program is not None
                record["shadow"] = shadow_json(scene, aspect, program)
                wrong = 100 * record["shadow"]["wrong_side_share"]
                label += f", shadows + sky light (wrong side {wrong:.2f} %)"
            else:
                label += ", shading only"
            record["title"] = f"{label}\nRMS {err['rmse']:.2f} DN, max {err['max']:.3g}"
            titles.append(record["title"])
            frames.append(frame)
            records.append(record)
            if bar is not None:
                bar.advance(note=f"{SHADOW_SHEET} {label}")
    file = f"{SHADOW_SHEET}.png"
    program = station.program
    plan = program.plan.to_json() if program is not None else {}
    subtitle = (
        f"{scene_spec}, plan view, {plan.get('coding', '?')} coding, constant albedo, "
        f"through the {session.profile.name} device"
    )
    contact_sheet(
        out / file,
        frames,
        titles,
        f"Low sun without and with cast shadows and sky light\n{subtitle}",
        replace(_layout(len(frames), frames[0].shape), panel_height=_panel_height(frames[0])),
    )
    return {"title": "cast shadows and sky light", "file": file, "frames": records}


def _panel_height(frame: np.ndarray) -> float:
    """A panel of the shadow sheet: the frame's aspect and two title lines."""
    h, w = frame.shape[:2]
    return 4.0 * float(h) / float(w) + 0.75


def render_figures(
    out: Path,
    *,
    port: str | None = None,
    panels: int | None = None,
    only: tuple[str, ...] = (),
    coding: str | None = None,
    echo: Callable[[str], object] | None = print,
) -> dict[str, Any]:
    """Write ``out/fig4.png``, ``fig5.png``, ``fig6.png`` and ``out/figures.json``
    (``only`` naming ``SHADOW_SHEET``: also ``out/shadows.png``)."""
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {}
    specs = [spec for spec in FIGURES if not only or spec.key in only]
    count = sum(len(spec.panels[:panels] if panels else spec.panels) for spec in specs)
    shadows = SHADOW_SHEET in only
    count += 2 * len(SHADOW_SUNS) if shadows else 0
    with Session.open(port) as session, progress("figures", count) as bar:
        if shadows:  # its own station on the link: the session's figures come after it
            result[SHADOW_SHEET] = render_shadow_sheet(session, out, bar=bar)
            if echo is not None:
                echo(f"{SHADOW_SHEET}: {out / result[SHADOW_SHEET]['file']}")
        for spec in specs:
            result[spec.key] = render_figure(session, spec, out, panels, coding, bar)
            if echo is not None:
                agg = result[spec.key]["aggregate"]
                echo(
                    f"{spec.key}: {out / result[spec.key]['file']} "
                    f"({len(result[spec.key]['frames'])} frames, RMS {agg['rmse']:.2f} DN, "
                    f"max {agg['max']:.2f})"
                )
    result["elapsed_s"] = round(time.perf_counter() - started, 3)
    write_json(out / "figures.json", result)
    return result


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "figures",
        help="render the paper's Figures 4, 5 and 6 through the device",
        description="Render Figures 4 (sun sweep), 5 (photo albedo) and 6 (visibilities) "
        "through an emulated device; write DIR/fig4.png, fig5.png, fig6.png and "
        "DIR/figures.json with the per-frame errors.",
    )
    p.add_argument("--out", type=Path, default=Path("out/figures"), help="output folder")
    p.add_argument("--port", help="use this device instead of starting one")
    p.add_argument(
        "--only",
        nargs="+",
        choices=[*(f.key for f in FIGURES), SHADOW_SHEET],
        default=(),
        help=f"render only these figures ({SHADOW_SHEET}: the low-sun sheet with and "
        "without cast shadows and sky light, beyond the paper and not in the default run)",
    )
    p.add_argument(
        "--coding", help="orientation coding (paper44, palette, linear3, ...; default: the scene's)"
    )
    p.add_argument(
        "--panels",
        type=Integer("a number of panels in 1..100", 1, 100),
        default=None,
        help=argparse.SUPPRESS,
    )  # quick tests
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    render_figures(
        args.out, port=args.port, panels=args.panels, only=tuple(args.only), coding=args.coding
    )
    return 0
