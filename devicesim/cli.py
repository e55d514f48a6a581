"""The ``devicesim`` command line: ``devicesim serve`` runs an emulated display processor."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from protocol.profile import PROFILES, Profile, get_profile

from .core import ENGINES
from .endpoint import TIMINGS, Timing

__all__ = ["build_parser", "main"]


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        if not sep:
            raise ValueError
        return int(width), int(height)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 512x512, not {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="devicesim",
        description="An emulated GMR-270-style display processor behind a pseudo-terminal.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    serve = sub.add_parser(
        "serve",
        help="serve the device on a new pty until SIGINT/SIGTERM",
        description=(
            "Create a pseudo-terminal and a shared-memory video output, print one JSON line "
            '{"port", "video", "profile", "timing", "pid"} on stdout, then serve the '
            "protocol until SIGINT or SIGTERM."
        ),
    )
    serve.add_argument(
        "--profile",
        default="gmr270",
        choices=sorted(PROFILES),
        help="device profile (default: gmr270)",
    )
    serve.add_argument(
        "--timing",
        default="faithful",
        choices=TIMINGS,
        help="faithful: commits and passes wait for the 30 Hz vertical blank; "
        "fast: they happen at once (default: faithful)",
    )
    serve.add_argument(
        "--size",
        type=_size,
        metavar="WxH",
        help="frame size at start-up, within the profile's maximum",
    )
    serve.add_argument(
        "--engine",
        default="fast",
        choices=ENGINES,
        help="emulation engine: fast path or stage-by-stage reference",
    )
    serve.add_argument(
        "--video-stream",
        metavar="HOST:PORT",
        help="also stream the video output, compressed, to TCP viewers there "
        "(port 0: any free one; SPEC.md section 4.4)",
    )
    line = sub.add_parser(
        "line",
        help="a noisy serial line: a pty proxy that flips, drops and duplicates bytes",
        description=(
            "Open UPSTREAM (a device's pty), create a pty of its own, print one JSON line "
            '{"port", "upstream", "pid", ...} on stdout, then pass bytes both ways, damaging '
            "them at the given per-byte rates (seeded), until SIGINT or SIGTERM."
        ),
    )
    line.add_argument("--upstream", required=True, metavar="PORT", help="the device's pty")
    for name, what in (("flip", "one bit inverted"), ("drop", "lost"), ("dup", "sent twice")):
        line.add_argument(
            f"--{name}",
            type=_rate,
            default=0.0,
            metavar="R",
            help=f"rate of bytes {what}, per byte (default 0)",
        )
    line.add_argument(
        "--direction",
        default="both",
        choices=("both", "to-device", "to-host"),
        help="which way the damage applies (default both)",
    )
    line.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    _add_trackball(sub)
    return parser


def _add_trackball(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    ball = sub.add_parser(
        "trackball",
        help="a serial trackball (Microsoft, Logitech or Mouse Systems mouse) on a pty",
        description=(
            'Create a pty, print one JSON line {"port", "protocol", ...} on stdout, send the '
            "identification when a host opens the port, then move in a pattern or as a "
            "script says (format: devicesim/trackball.py), paced like a 1200-baud line, "
            "until SIGINT or SIGTERM."
        ),
    )
    ball.add_argument("--protocol", required=True, choices=("ms", "logitech", "mousesystems"))
    ball.add_argument(
        "--pattern",
        default="circle",
        choices=("circle", "sweep", "still"),
        help="motion when no --script is given (default circle)",
    )
    ball.add_argument("--script", metavar="FILE", help="timed moves and buttons")
    ball.add_argument(
        "--rate",
        type=float,
        default=40.0,
        metavar="HZ",
        help="pattern samples per second (default 40)",
    )
    ball.add_argument("--fast", action="store_true", help="no 1200-baud pacing")
    ball.add_argument(
        "--no-wait",
        action="store_true",
        help="start moving at once, not when a host opens the port",
    )


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a rate must be a number in 0..1, not {text!r}")
    return value


def _profile(name: str, size: tuple[int, int] | None) -> Profile:
    profile = get_profile(name)
    return profile if size is None else profile.with_size(*size)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "trackball":
        from .trackball import run_cli

        return run_cli(args)
    if args.command == "line":
        from .noisy_line import Faults
        from .noisy_line import run as run_line

        try:
            return run_line(
                args.upstream, Faults(args.flip, args.drop, args.dup), args.direction, args.seed
            )
        except OSError as exc:
            print(f"devicesim: error: {exc}", file=sys.stderr)
            return 2
    try:
        profile = _profile(args.profile, args.size)
    except ValueError as exc:
        parser.error(str(exc))
    from .server import run  # imported late: --help stays quick

    timing: Timing = args.timing
    try:
        return run(profile, timing, args.engine, video_stream=args.video_stream)
    except OSError as exc:
        print(f"devicesim: error: {exc}", file=sys.stderr)
        return 2
