"""``station render``: show one aspect of a scene on a device and write the picture.

Connects to a device at ``--port`` or starts its own ``devicesim serve`` (with
``--profile``), compiles the aspect, sends it, verifies the picture by the frame CRC that
STATUS reports against the station's prediction of it (``--readback``: reads the frame back
instead, 3 bytes a pixel over the line), writes the scene region as a PNG and (with
``--report``) a JSON report of the error against the float64 reference, the plan, the wire
cost, the whole line (bytes each way of the update, the verification and any read-back, and
their time at 9600, 115200 and 1 Mbaud) and the timing.  ``--no-shading`` is the paper's
case 2, visibility alone: the haze over the unshaded albedo (e.g. an aerial photograph with
its own light).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from datetime import UTC
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from station.apps import arguments as a
from station.apps.jsonout import write_json
from station.apps.sun import parse_time
from station.aspect import Aspect
from station.controller import FrameMismatchError, Station, line_json
from station.transport.connect import connect
from station.transport.link import Link
from station.transport.video import VideoReader

if TYPE_CHECKING:  # the scene package (SciPy, scikit-image) is imported when a scene is built
    from station.scene.bundle import SceneBundle

__all__ = [
    "register",
    "add_profile",
    "add_aspect_arguments",
    "aspect_from_args",
    "render",
    "Rendered",
]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "render",
        help="render an aspect of a scene on the device and write a PNG",
        description="Compile an aspect (sun, haze, albedo) for the device, send it, verify "
        "the picture by CRC (or read it back) and compare it with the float64 reference.",
    )
    p.add_argument("--scene", required=True, help="bundle file or sample:NAME")
    p.add_argument(
        "--coding",
        default="paper44",
        choices=("paper44", "palette", "linear3", "pair88"),
        help="orientation coding for sample scenes (default paper44)",
    )
    add_profile(p, "gmr270; extended for pair88")
    add_aspect_arguments(p)
    p.add_argument("--albedo", default="constant", choices=("constant", "photo"))
    p.add_argument(
        "--colour",
        type=a.COLOUR,
        nargs=3,
        default=(1.0, 1.0, 1.0),
        metavar=("R", "G", "B"),
        help="constant albedo per channel",
    )
    p.add_argument("--monochrome", action="store_true", help="one channel, shown grey")
    p.add_argument(
        "--no-shading",
        action="store_true",
        help="case 2, visibility alone: no sun term, the intensity is the albedo "
        "itself (I' = R), hazed by --visibility; loads no orientation bank; "
        "the sun options may then be omitted (they do not change the picture)",
    )
    p.add_argument("--view", default="plan", choices=("plan", "perspective"))
    p.add_argument("--method", default="auto", choices=("auto", "multipass", "cascade"))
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
    )
    if not common["shading"] and args.sun_az is None and args.sun_el is None and args.time is None:
        return Aspect(sun_azimuth=0.0, sun_elevation=90.0, **common)  # ignored: no shading
    if args.sun_az is not None or args.sun_el is not None:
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
        "wire": report.wire.to_json(),
        "line": line_json(station.line),
        "frame_source": "readback" if readback else "prediction (verified by frame CRC)",
        "timing": {
            "update_ms": round(report.update_ms, 3),
            "compile_ms": round(report.compile_ms, 3),
            "frame_ms": round(frame_ms, 3),
        },
        "frame": report.frame,
    }
    return Rendered(frame, out)


def _main(args: argparse.Namespace) -> int:
    from station.files.images import save_image
    from station.scene.bundle import load_scene

    aspect = aspect_from_args(args)
    scene = load_scene(args.scene, coding=args.coding, view=args.view, albedo=args.albedo)
    for line in scene.warnings:  # a poor coding for this scene, a detected nodata value
        print(f"station render: warning: {line}", file=sys.stderr)
    profile = args.profile or ("extended" if args.coding == "pair88" else "gmr270")
    with connect(args.port, profile=profile) as device:
        result = render(scene, aspect, device.link, device.video, readback=args.readback)
    save_image(args.out, result.frame)
    rep = result.report
    if args.report:
        write_json(Path(args.report), rep)
    e, t, total = rep["error"], rep["timing"], rep["line"]["total"]
    print(
        f"rendered {args.out}: {rep['plan']['coding']}/{rep['plan']['method']} "
        f"{len(rep['plan']['passes'])} passes, {rep['plan']['banks_used']} banks; error rmse "
        f"{e['rmse']:.3f} p99 {e['p99']:.2f} max {e['max']:.2f} DN; line "
        f"{total['sent']} bytes sent, {total['received']} received; "
        f"update {t['update_ms']:.1f} ms"
    )
    return 0
