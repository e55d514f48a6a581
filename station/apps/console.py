"""``station console``: the operator's Qt console on a device (or one screenshot of it).

Takes the scene (``--scene``, or ``--dem`` built in memory) and aspect flags of
``station render``; starts its own ``devicesim serve`` unless
``--port`` names a device; ``--trackball PORT`` reads a serial trackball, ``sim`` starts
the trackball simulator.  Qt is imported only inside the command, so ``station --help``
and every headless path stay free of it.  Without a display (no ``DISPLAY`` or
``WAYLAND_DISPLAY``, and ``QT_QPA_PLATFORM`` not ``offscreen``) and without
``--screenshot`` it says so in one line and exits 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from datetime import UTC, datetime

from station.apps.arguments import PNG_FILE, Integer
from station.apps.build_options import read_dem
from station.apps.render import (
    add_aspect_arguments,
    add_dem_options,
    add_light_options,
    add_look_options,
    add_profile,
    add_scene_argument,
    add_scene_options,
    aspect_from_args,
    check_dem_options,
    load_scene_arg,
    scene_from_dem,
    scene_spec,
)
from station.aspect import Aspect

__all__ = ["register", "has_display", "default_aspect"]

FRAMES = Integer("a number of frames in 1..10000", 1, 10_000)
WINDOW_SIDE = Integer("a window side in 200..16384 pixels", 200, 16_384)
JACKSBORO = (36.7, -84.4)
DEFAULT_TIME = datetime(2026, 6, 21, 14, 0, tzinfo=UTC)  #: 10:00 EDT at the solstice


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "console",
        help="the operator console (Qt): monitor, aspect, link, error view, trackball",
        description="Open the operator console on a device: the monitor shows the device's "
        "video output; the panels and a trackball change the aspect. With --screenshot, "
        "apply the aspect, write a PNG of the whole window and exit.",
    )
    add_scene_argument(p)
    add_scene_options(p)
    add_dem_options(p, size=False)  # --size is the window's here
    add_profile(p, "gmr270; extended for pair88")
    add_aspect_arguments(p)
    add_light_options(p)
    add_look_options(p)
    p.add_argument("--port", help="device port (path or pyserial URL); default: start one")
    p.add_argument("--trackball", metavar="PORT|sim", help="serial trackball, or the simulator")
    p.add_argument("--video", metavar="URL", help="the device's video stream, tcp://HOST:PORT "
                   "(devicesim serve --video-stream); default: its shared memory")  # fmt: skip
    p.add_argument("--screenshot", type=PNG_FILE, metavar="F.png", help="write a PNG and exit")
    p.add_argument("--frames", type=FRAMES, default=1, metavar="N",
                   help="new pictures to paint before the screenshot (default 1)")  # fmt: skip
    p.add_argument("--size", type=WINDOW_SIDE, nargs=2, default=(1400, 900), metavar=("W", "H"),
                   help="window size (default 1400 900)")  # fmt: skip
    p.set_defaults(func=_main)


def has_display() -> bool:
    """True when Qt can show a window here (or was asked to draw offscreen)."""
    if os.environ.get("QT_QPA_PLATFORM", "").startswith("offscreen"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_aspect(args: argparse.Namespace) -> Aspect:
    """The command line's aspect, or 10:00 local time at the solstice at the scene's place."""
    if args.sun_az is None and args.sun_el is None and args.time is None:
        lat = JACKSBORO[0] if args.lat is None else args.lat
        lon = JACKSBORO[1] if args.lon is None else args.lon
        args = argparse.Namespace(**{**vars(args), "time": DEFAULT_TIME.isoformat(),
                                     "lat": lat, "lon": lon})  # fmt: skip
    return aspect_from_args(args)


def _main(args: argparse.Namespace) -> int:
    if args.screenshot is None and not has_display():
        print(
            "station console: no display (set DISPLAY or WAYLAND_DISPLAY, or use "
            "--screenshot F.png with QT_QPA_PLATFORM=offscreen)",
            file=sys.stderr,
        )
        return 2
    if args.frames < 1:
        raise ValueError("--frames must be at least 1")
    if args.screenshot is not None and not has_display():
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    check_dem_options(args)
    if args.dem is not None:  # built once, here, in memory (a recording saves it)
        dem = read_dem(args)
        aspect = default_aspect(args)
        scene = scene_from_dem(args, dem)
    else:  # loaded once, here: refuses a --coding/--view the bundle was not built with
        scene = load_scene_arg(str(args.scene), args)
        aspect = default_aspect(args)
    from station.console.app import ConsoleOptions, run_console  # Qt from here on

    coding, view = scene_spec(args)
    options = ConsoleOptions(
        scene=None if args.dem is not None else args.scene,
        coding=coding,
        view=view,
        albedo=args.albedo,
        profile=args.profile,
        port=args.port,
        trackball=args.trackball,
        video=args.video,
        screenshot=args.screenshot,
        frames=args.frames,
        size=(args.size[0], args.size[1]),
        place=(aspect.lat, aspect.lon)
        if aspect.lat is not None and aspect.lon is not None and args.lat is not None
        else None,  # the scene's centre, where its DEM says (station.console.app)
    )
    return run_console(options, aspect, scene)
