"""``station sun``: where the sun is for a place and time (apparent elevation, azimuth)."""

from __future__ import annotations

import argparse
from datetime import datetime

from station.apps.arguments import LATITUDE, LONGITUDE
from station.apps.jsonout import dumps
from station.physics.sun import sun_position

__all__ = ["parse_time", "register"]


def parse_time(text: str) -> datetime:
    """An ISO 8601 date-time, with or without a UTC offset (naive = UTC); one-line errors."""
    try:
        return datetime.fromisoformat(text.strip())
    except ValueError:
        raise ValueError(
            f"--time {text!r} is not an ISO 8601 date-time (e.g. 2024-06-21T12:00:00+02:00)"
        ) from None


def _run(args: argparse.Namespace) -> int:
    when = parse_time(args.time)
    pos = sun_position(when, args.lat, args.lon)
    if args.json:
        print(dumps({"azimuth": pos.azimuth, "elevation": pos.elevation}))
    else:
        print(
            f"azimuth {pos.azimuth:.4f} deg (clockwise from north), elevation "
            f"{pos.elevation:.4f} deg (apparent; true {pos.true_elevation:.4f})"
        )
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sun`` subcommand."""
    p = subparsers.add_parser(
        "sun",
        help="sun azimuth and apparent elevation for a place and time",
        description="Sun position (NOAA/Meeus formulas with refraction), valid 1900-2100.",
    )
    p.add_argument("--lat", type=LATITUDE, required=True, help="latitude, -90..90 degrees north")
    p.add_argument("--lon", type=LONGITUDE, required=True, help="longitude, -180..360 degrees east")
    p.add_argument(
        "--time",
        required=True,
        help="ISO 8601 date-time, e.g. 2024-06-21T14:30+02:00 (no offset = UTC)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"azimuth": deg, "elevation": deg} as one JSON line',
    )
    p.set_defaults(func=_run)
