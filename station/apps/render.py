"""``station render``: show one aspect of a scene on a device and write the picture.

Connects to a device at ``--port`` or starts its own ``devicesim serve`` (with
``--profile``), compiles the aspect, sends it, verifies the picture by the frame CRC that
STATUS reports against the station's prediction of it (``--readback``: reads the frame back
instead, 3 bytes a pixel over the line), writes the scene region as a PNG and (with
``--report``) a JSON report of the error against the float64 reference, the plan, the wire
cost, the whole line (bytes each way of the update, the verification and any read-back, and
their time at 9600, 115200 and 1 Mbaud) and the timing.  ``--no-shading`` is the paper's
case 2, visibility alone: the haze over the unshaded albedo (e.g. an aerial photograph with
its own light).  ``--dem FILE`` builds the scene from a DEM in memory (with ``--coding``,
``--view`` and the options of ``station scene build``) instead of loading one (``--scene``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from station.apps import arguments as a
from station.apps.build_options import (
    add_build_options,
    build_from_args,
    given_build_options,
    read_dem,
)
from station.apps.jsonout import write_json
from station.apps.sun import parse_time
from station.aspect import Aspect
from station.controller import FrameMismatchError, Station, line_json
from station.transport.connect import connect
from station.transport.link import Link
from station.transport.video import VideoReader

if TYPE_CHECKING:  # the scene package (SciPy, scikit-image) is imported when a scene is built
    from station.scene.bundle import SceneBundle
    from station.scene.dem import Dem

__all__ = [
    "register",
    "add_profile",
    "add_aspect_arguments",
    "add_scene_options",
    "add_look_options",
    "add_dem_options",
    "check_dem_options",
    "add_scene_argument",
    "scene_from_dem",
    "scene_spec",
    "check_scene_options",
    "load_scene_arg",
    "plan_summary",
    "plural",
    "wire_json",
    "aspect_from_args",
    "render",
    "Rendered",
    "error_warnings",
    "add_light_options",
    "shadow_json",
]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "render",
        help="render an aspect of a scene on the device and write a PNG",
        description="Compile an aspect (sun, haze, albedo) for the device, send it, verify "
        "the picture by CRC (or read it back) and compare it with the float64 reference.",
    )
    add_scene_argument(p)
    add_scene_options(p)
    add_dem_options(p)
    add_profile(p, "gmr270; extended for pair88")
    add_aspect_arguments(p)
    add_look_options(p)
    add_light_options(p)
    p.add_argument("--port", help="device port (path or pyserial URL); default: start one")
    p.add_argument(
        "--out",
        type=a.IMAGE_FILE,
        required=True,
        help="PNG (or .npy) file to write (the scene region)",
    )
    p.add_argument("--report", type=a.JSON_FILE, help="JSON report file (.json)")
    p.add_argument(
        "--readback",
        action="store_true",
        help="read the frame back over the link (786 KB at 512 x 512) instead of trusting "
        "the CRC-verified prediction; also checks the two agree pixel for pixel",
    )
    p.set_defaults(func=_main)


CODINGS = ("paper44", "palette", "linear3", "pair88")
VIEWS = ("plan", "perspective")
#: What ``--coding`` and ``--view`` mean when none is given (a sample scene is built so).
DEFAULT_CODING, DEFAULT_VIEW = "paper44", "plan"
#: The scene shown when neither ``--scene`` nor ``--dem`` is given.
DEFAULT_SCENE = "sample:jacksboro"


def add_scene_options(p: argparse.ArgumentParser) -> None:
    """``--coding`` and ``--view``: how a sample scene is built (a bundle keeps its own)."""
    p.add_argument(
        "--coding",
        default=None,
        choices=CODINGS,
        help=f"orientation coding a sample scene is built with (default {DEFAULT_CODING}; "
        "a bundle file has its own, and another one is an error)",
    )
    p.add_argument(
        "--view",
        default=None,
        choices=VIEWS,
        help=f"view a sample scene is built with (default {DEFAULT_VIEW}; a bundle file "
        "has its own, and another one is an error)",
    )


def add_look_options(p: argparse.ArgumentParser) -> None:
    """``--albedo``, ``--colour``, ``--monochrome``, ``--no-shading`` and ``--method``."""
    p.add_argument(
        "--albedo",
        default="constant",
        choices=("constant", "photo"),
        help="the surface's albedo: constant (--colour) or the deshaded aerial photo "
        "(a sample scene's own, or a bundle built with --photo)",
    )
    p.add_argument(
        "--colour",
        type=a.COLOUR,
        nargs=3,
        default=(1.0, 1.0, 1.0),
        metavar=("R", "G", "B"),
        help="constant albedo per channel, each 0..1",
    )
    p.add_argument("--monochrome", action="store_true", help="one channel, shown grey")
    p.add_argument(
        "--no-shading",
        action="store_true",
        help="case 2, visibility alone: no sun term, the intensity is the albedo "
        "itself (I' = R), hazed by --visibility; loads no orientation bank; "
        "the sun options may then be omitted (they do not change the picture)",
    )
    p.add_argument(
        "--method",
        default="auto",
        choices=("auto", "multipass", "cascade"),
        help="how the processors combine the terms: multipass (one pass per term, "
        "written back), cascade (processors chained in one frame) or auto (the "
        "compiler picks the cheaper)",
    )


def add_dem_options(p: argparse.ArgumentParser, *, size: bool = True) -> None:
    """``--dem FILE`` and the options of ``station scene build`` its scene is built with.

    ``size=False`` leaves out ``--size`` (the perspective picture's) for a program that
    has a ``--size`` of its own (the console's window); such a scene is 512 x 384.
    """
    g = p.add_argument_group(
        "a DEM instead of a scene (built in memory now, as station scene build builds it)"
    )
    g.add_argument(
        "--dem",
        default=None,
        metavar="FILE",
        help="DEM to build the scene from: GeoTIFF (.tif), ESRI grid (.asc), .npy/.npz, "
        "sample:NAME or synthetic:WxH; --coding and --view say how; not with --scene",
    )
    add_build_options(g, given=True, size=size)


class _Given(argparse.Action):
    """Stores the value and notes that the option was given (its default is a value too)."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_given", True)


def add_scene_argument(p: argparse.ArgumentParser) -> None:
    """``--scene``: a bundle file or a sample, ``sample:jacksboro`` when neither it nor
    ``--dem`` is given."""
    p.add_argument(
        "--scene",
        default=DEFAULT_SCENE,
        action=_Given,
        help="scene bundle file (.scene, made by station scene build) or sample:NAME; "
        "not with --dem",
    )


def check_dem_options(args: argparse.Namespace) -> None:
    """Refuse ``--dem`` with ``--scene``, and a build option without ``--dem`` (ValueError)."""
    if args.dem is not None and getattr(args, "scene_given", False):
        raise ValueError(
            "give --scene or --dem, not both: --scene shows a built scene, --dem builds one "
            "from a DEM now"
        )
    given = given_build_options(args) if args.dem is None else []
    if given:
        flag = given[0]
        raise ValueError(
            f"{flag} applies to a scene built from --dem; a scene bundle keeps what "
            f"it was built with (rebuild it: station scene build {flag} ...)"
        )


def scene_from_dem(args: argparse.Namespace, dem: Dem | None = None) -> SceneBundle:
    """The scene of ``--dem`` (``dem`` if read already), built in memory with ``--coding``,
    ``--view`` and the build options, as ``station scene build`` builds it; the DEM's
    warnings and the build's are in ``SceneBundle.warnings``."""
    coding, view = scene_spec(args)
    albedo = "photo" if args.albedo == "photo" or args.photo is not None else "constant"
    dem = read_dem(args) if dem is None else dem
    return build_from_args(dem, args, coding=coding, view=view, albedo=albedo)


def scene_spec(args: argparse.Namespace) -> tuple[str, str]:
    """The (coding, view) to build a sample scene with: the options, or the defaults."""
    return args.coding or DEFAULT_CODING, args.view or DEFAULT_VIEW


def check_scene_options(spec: str, bundle: SceneBundle, args: argparse.Namespace) -> None:
    """Refuse ``--coding``/``--view`` that a bundle file was not built with (ValueError)."""
    if spec.startswith("sample:"):
        return
    m = bundle.manifest()
    geometry = m.get("geometry") or {}
    own = {"coding": m.get("orientation"), "view": geometry.get("view")}
    for name in ("coding", "view"):
        asked = getattr(args, name, None)
        if asked is not None and own[name] is not None and asked != str(own[name]):
            raise ValueError(
                f"--{name} {asked} does not apply to {spec}: a scene bundle keeps the "
                f"{name} it was built with ({own[name]}); rebuild it with station scene "
                f"build --{name} {asked}, or leave --{name} out"
            )


def load_scene_arg(spec: str, args: argparse.Namespace) -> SceneBundle:
    """``--scene``: a bundle file (with a hint when it is a DEM), or a sample built now."""
    from station.errors import SceneError
    from station.scene.bundle import load_scene

    coding, view = scene_spec(args)
    try:
        scene = load_scene(spec, coding=coding, view=view, albedo=args.albedo)
    except SceneError as exc:
        if "not a scene bundle" not in str(exc):
            raise
        raise SceneError(
            f"{exc}; to show a DEM give it as --dem {spec}, or make a scene of it: "
            f"station scene build --dem {spec} --out {Path(spec).with_suffix('.scene').name}"
        ) from None
    check_scene_options(spec, scene, args)
    return scene


def check_sample(spec: str) -> None:
    """A ``sample:NAME`` that names no sample fails now, before the sun is looked at."""
    from station.errors import SceneError
    from station.scene.dem import SAMPLES

    name = spec.removeprefix("sample:")
    if spec.startswith("sample:") and name not in SAMPLES:
        raise SceneError(f"unknown sample scene {name!r}; known: {', '.join(SAMPLES)}")


def add_profile(p: argparse.ArgumentParser, default: str) -> None:
    """``--profile``: one of the known device profiles, checked before a device starts."""
    p.add_argument("--profile", default=None, choices=a.PROFILE_NAMES, help=a.profile_help(default))


def add_aspect_arguments(p: argparse.ArgumentParser) -> None:
    """The sun (azimuth/elevation, or time and place) and ``--visibility``, each checked."""
    sun = p.add_argument_group("sun (azimuth/elevation, or time and place)")
    sun.add_argument(
        "--sun-az", type=a.AZIMUTH, help="sun azimuth, degrees clockwise from north (mod 360)"
    )
    sun.add_argument("--sun-el", type=a.ELEVATION, help="sun elevation, -90..90 degrees")
    sun.add_argument("--time", help="ISO 8601 date and time (naive = UTC)")
    sun.add_argument("--lat", type=a.LATITUDE, help="latitude, -90..90 degrees north")
    sun.add_argument("--lon", type=a.LONGITUDE, help="longitude, -180..360 degrees east")
    p.add_argument(
        "--visibility",
        type=a.VISIBILITY,
        default=math.inf,
        help="visibility in km, > 0 (default inf: no haze)",
    )


def aspect_from_args(args: argparse.Namespace) -> Aspect:
    """The Aspect the command line asks for (ValueError when the sun is incomplete)."""
    common: dict[str, Any] = dict(
        visibility_km=args.visibility,
        albedo=args.albedo,
        colour=tuple(args.colour),
        method=args.method,
        monochrome=bool(args.monochrome),
        shading=not getattr(args, "no_shading", False),
        shadows=bool(getattr(args, "shadows", False)),
        skylight=bool(getattr(args, "skylight", False)),
    )
    if not common["shading"] and args.sun_az is None and args.sun_el is None and args.time is None:
        return Aspect(sun_azimuth=0.0, sun_elevation=90.0, **common)  # ignored: no shading
    if args.sun_az is not None or args.sun_el is not None:
        if args.time is not None or args.lat is not None or args.lon is not None:
            raise ValueError(
                "give the sun either as --sun-az and --sun-el or as --time, --lat and --lon, "
                "not both (one would be ignored)"
            )
        if args.sun_az is None or args.sun_el is None:
            raise ValueError("give both --sun-az and --sun-el")
        return Aspect(sun_azimuth=args.sun_az, sun_elevation=args.sun_el, **common)
    if args.time is None or args.lat is None or args.lon is None:
        raise ValueError("give --sun-az and --sun-el, or --time, --lat and --lon")
    when = parse_time(args.time)
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return Aspect(time=when, lat=args.lat, lon=args.lon, **common)


@dataclass(frozen=True)
class Rendered:
    """What ``render`` gives: the frame (verified prediction, or read back) and the report."""

    frame: np.ndarray
    report: dict[str, Any]


def render(
    scene: SceneBundle,
    aspect: Aspect,
    link: Link,
    video: VideoReader | None = None,
    *,
    readback: bool = False,
) -> Rendered:
    """Apply ``aspect`` through a Station; returns the frame and the report.

    The frame is verified by CRC (``Station.verify``, raising ``FrameMismatchError``);
    with ``readback`` it is also read back and must equal the prediction pixel for pixel.
    """
    station = Station(link, scene, video=video, readback=readback)
    report = station.apply(aspect)
    t0 = time.perf_counter()
    station.verify()
    frame = station.predicted_frame()
    if readback:
        shown = station.frame()
        if not np.array_equal(shown, frame):
            differ = int(np.any(shown != frame, axis=-1).sum())
            raise FrameMismatchError(
                f"the frame read back differs from the prediction in {differ} pixels "
                "although their CRCs agreed"
            )
        frame = shown
    frame_ms = (time.perf_counter() - t0) * 1e3
    err = station.error(frame)
    out = {
        "scene": scene.meta.get("provenance", {}).get("source"),
        "aspect": aspect.to_json(),
        "sun": dict(zip(("azimuth", "elevation"), aspect.sun(), strict=True)),
        "error": err.to_json(),
        "plan": report.plan.to_json(),
        "wire": wire_json(report.wire.to_json()),
        "line": line_json(station.line),
        "frame_source": "readback" if readback else "prediction (verified by frame CRC)",
        "timing": {
            "update_ms": round(report.update_ms, 3),
            "compile_ms": round(report.compile_ms, 3),
            "frame_ms": round(frame_ms, 3),
        },
        "frame": report.frame,
        "warnings": error_warnings(str(report.plan.coding), aspect, err.rmse),
    }
    if aspect.shadows and station.program is not None:
        out["shadow"] = shadow_json(scene, aspect, station.program)
    return Rendered(frame, out)


def add_light_options(p: argparse.ArgumentParser) -> None:
    """``--shadows`` and ``--skylight`` (beyond the paper; a sample scene gets its horizon
    banks when asked, a bundle file needs ``station scene build --horizon``)."""
    p.add_argument(
        "--shadows",
        action="store_true",
        help="cast shadows: the sun is tested against the horizon interpolated between the "
        "two azimuth sectors either side of it (two horizon banks on the device)",
    )
    p.add_argument(
        "--skylight",
        action="store_true",
        help="sky light: a share of the light comes from the sky, by each cell's sky-view "
        "factor (one more bank)",
    )


def shadow_json(scene: SceneBundle, aspect: Aspect, program: Any) -> dict[str, Any]:
    """The report's ``shadow``: the device's shadow mask against the exact reference."""
    from station.compiler.metrics import wrong_side_share
    from station.scene.horizon import reference_light

    plan = program.plan.shadow
    vis, _ = reference_light(scene, aspect.with_(skylight=False))
    assert vis is not None
    device = program.sun_visible()  # as the LUTs compute it (1 where no bank is needed)
    return {
        "wrong_side_share": round(wrong_side_share(device, vis, scene.attributes.mask), 6),
        "banks": list(plan.banks) if plan is not None and plan.banks is not None else None,
        "weight": round(plan.weight, 6) if plan is not None else None,
        "bank": plan.bank if plan is not None else None,
        "sector": plan.sector if plan is not None else None,
        "sectors": plan.sectors if plan is not None else None,
        "reason": (plan.reason or None) if plan is not None else None,
    }


def error_warnings(coding: str, aspect: Aspect, rmse: float) -> list[str]:
    """One line when the frame's error exceeds the bound of its orientation coding
    (``station.scene.codings.ERROR_BOUND_DN``): the picture is worse than the coding
    promises, so the user hears it (another coding, or a smoother DEM, would do better)."""
    from station.scene.codings import ERROR_BOUND_DN

    bound = ERROR_BOUND_DN.get(coding)
    if bound is None or not aspect.shading or rmse <= bound:
        return []
    better = [c for c in ERROR_BOUND_DN if ERROR_BOUND_DN[c] < bound]
    hint = f"; the finer codings ({', '.join(better)}) keep to less" if better else ""
    return [
        f"error {rmse:.2f} DN rms exceeds the {bound:g} DN rms that coding {coding} keeps to "
        f"on ordinary terrain{hint}"
    ]


def plural(n: int, word: str) -> str:
    """``1 bank``, ``2 banks``, ``0 passes``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}es" if word.endswith("s") else f"{n} {word}s"


def plan_summary(plan: dict[str, Any]) -> str:
    """``paper44/cascade 2 passes, 1 bank``; the method only when passes ran."""
    passes, banks = len(plan["passes"]), int(plan["banks_used"])
    how = (
        f"{plan['coding']}/{plan['method']} {plural(passes, 'pass')}"
        if passes
        else (f"{plan['coding']}, no passes")
    )
    return f"{how}, {plural(banks, 'bank')}"


def wire_json(wire: dict[str, Any]) -> dict[str, Any]:
    """The update's wire cost with its byte counts named by direction."""
    total, sent = int(wire["bytes"]), int(wire["bytes_sent"])
    rest = {k: v for k, v in wire.items() if k not in ("bytes", "bytes_sent")}
    return {"bytes_total": total, "bytes_sent": sent, "bytes_received": total - sent, **rest}


def _main(args: argparse.Namespace) -> int:
    from station.files.images import save_image

    check_dem_options(args)
    spec = str(args.scene)
    if args.dem is not None:
        dem = read_dem(args)  # the DEM's problems first, then the sun's, then the build
        aspect = aspect_from_args(args)
        scene = scene_from_dem(args, dem)
    elif spec.startswith("sample:"):
        check_sample(spec)  # the scene's problems first, then the sun's
        aspect = aspect_from_args(args)
        scene = load_scene_arg(spec, args)
    else:
        scene = load_scene_arg(spec, args)
        aspect = aspect_from_args(args)
    for line in scene.warnings:  # a poor coding for this scene, a detected nodata value
        print(f"station render: warning: {line}", file=sys.stderr)
    coding = str(scene.manifest()["orientation"])
    profile = args.profile or ("extended" if coding == "pair88" else "gmr270")
    with connect(args.port, profile=profile) as device:
        result = render(scene, aspect, device.link, device.video, readback=args.readback)
    save_image(args.out, result.frame)
    rep = result.report
    if args.report:
        write_json(Path(args.report), rep)
    for line in rep["warnings"]:
        print(f"station render: warning: {line}", file=sys.stderr)
    e, t, total = rep["error"], rep["timing"], rep["line"]["total"]
    print(
        f"rendered {args.out}: {plan_summary(rep['plan'])}; error rmse "
        f"{e['rmse']:.3f} p99 {e['p99']:.2f} max {e['max']:.2f} DN; line "
        f"{total['sent']} bytes sent, {total['received']} received; "
        f"update {t['update_ms']:.1f} ms"
    )
    return 0
