"""``station ident``: open the link, identify the device and print what it offers."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from station.apps.arguments import Integer, Number
from station.apps.jsonout import dumps
from station.transport.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT, Link


def identity_json(link: Link) -> dict[str, Any]:
    """One flat JSON object: the device's identity, every profile field and the frame rate.

    The protocol's ``frame_rate_mhz`` (millihertz: 30000 is 30 frames/s) is kept as the
    device sent it; ``frame_rate_hz`` beside it is the same rate in frames a second.
    """
    identity = link.identity
    profile = link.profile
    assert identity is not None and profile is not None
    out: dict[str, Any] = {
        "device": identity.device,
        "version": identity.version,
        "timing": identity.timing,
        "port": link.url,
    }
    fields = dataclasses.asdict(profile)
    out["profile"] = fields.pop("name")
    out.update(fields)
    out["frame_rate_hz"] = float(profile.frame_rate)  # frame_rate_mhz is in millihertz
    out["bank_pairs"] = profile.bank_pairs
    out["round_trip_ms"] = link.stats.as_dict()["rtt_median_ms"]
    return out


def _ident(args: argparse.Namespace) -> int:
    with Link.open(args.port, timeout=args.timeout, retries=args.retries) as link:
        print(dumps(identity_json(link), indent=args.indent))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``ident`` to the station's command line."""
    parser = subparsers.add_parser(
        "ident",
        help="identify the device on a serial port and print its profile as JSON",
        description="Open PORT (a device path or a pyserial URL such as socket://host:port), "
        "send IDENTIFY and print the device's identity and profile as one JSON "
        "object.",
    )
    parser.add_argument("--port", required=True, help="serial device path or pyserial URL")
    parser.add_argument(
        "--timeout",
        type=Number("a timeout > 0 and at most 3600 s", 0.0, 3600.0, lo_open=True),
        default=DEFAULT_TIMEOUT,
        help=f"seconds to wait for a reply (default {DEFAULT_TIMEOUT})",
    )
    parser.add_argument(
        "--retries",
        type=Integer("a number of retries in 0..100", 0, 100),
        default=DEFAULT_RETRIES,
        help=f"resends before giving up (default {DEFAULT_RETRIES})",
    )
    parser.add_argument(
        "--indent", type=Integer("an indent in 0..16", 0, 16), default=None, help="pretty-print"
    )
    parser.set_defaults(func=_ident)
