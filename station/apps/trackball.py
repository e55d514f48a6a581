"""``station trackball``: print what a serial trackball sends, one line per packet.

The tool a person runs to see that a trackball works (as ``evtest`` is for input devices):
``station trackball --port /dev/ttyUSB0 --json`` prints ``{"dx", "dy", "left", "middle",
"right"}`` per decoded packet, dy positive up.  ``--port sim`` starts a simulated trackball
(``devicesim trackball``) and reads it, so a newcomer can see the whole path work.
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType

from protocol.trackball import MouseEvent, MouseProtocol
from station.apps.arguments import Integer
from station.apps.jsonout import dumps
from station.transport.device_process import TrackballProcess
from station.transport.trackball import TrackballGoneError, TrackballReader

__all__ = ["register", "event_json", "format_event"]

_PROTOCOLS = ("auto", *(p.value for p in MouseProtocol))


def event_json(event: MouseEvent) -> dict[str, int | bool]:
    """The JSON object printed for one event."""
    return {
        "dx": event.dx,
        "dy": event.dy,
        "left": event.left,
        "middle": event.middle,
        "right": event.right,
    }


def format_event(event: MouseEvent) -> str:
    """One line for a person: motion and the buttons held (``L``, ``M``, ``R``)."""
    held = "".join(k for k, v in zip("LMR", event.buttons, strict=True) if v) or "-"
    return f"dx {event.dx:+5d}  dy {event.dy:+5d}  buttons {held}"


def _trackball(args: argparse.Namespace) -> int:
    protocol = None if args.protocol == "auto" else MouseProtocol(args.protocol)
    sim: TrackballProcess | None = None
    port = args.port
    previous = None
    if port == "sim":
        previous = _terminate_as_interrupt()  # SIGTERM still stops the simulator we start
        sim = TrackballProcess.start_trackball(
            (protocol or MouseProtocol.MICROSOFT).value,
            pattern=args.pattern,
            script=args.script,
            fast=args.fast,
        )
        port = sim.port
    inbox: queue.SimpleQueue[MouseEvent | TrackballGoneError] = queue.SimpleQueue()
    try:
        with TrackballReader.open(port, protocol, on_event=inbox.put, on_error=inbox.put):
            seen = 0
            while args.count is None or seen < args.count:
                item = inbox.get()
                if isinstance(item, TrackballGoneError):
                    raise item
                line = dumps(event_json(item)) if args.json else format_event(item)
                sys.stdout.write(line + "\n")
                sys.stdout.flush()
                seen += 1
    finally:
        if sim is not None:
            sim.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _terminate_as_interrupt() -> signal.Handlers | int | Callable[..., object] | None:
    """Make SIGTERM raise ``KeyboardInterrupt``; the handler it replaced (``None`` when not
    on the main thread, where no handler can be set)."""

    def on_term(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, on_term)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``trackball`` to the station's command line."""
    parser = subparsers.add_parser(
        "trackball",
        help="print the packets a serial trackball sends (one line each)",
        description="Open PORT at 1200 baud in the byte format of the protocol and print one "
        'line per decoded packet (with --json: {"dx", "dy", "left", "middle", '
        "\"right\"}, dy positive up) until --count packets or Ctrl-C.  PORT 'sim' starts a "
        "simulated trackball (devicesim trackball).",
    )
    parser.add_argument(
        "--port", required=True, help="serial device path, pyserial URL, or 'sim' for the simulator"
    )
    parser.add_argument(
        "--protocol",
        default="auto",
        choices=_PROTOCOLS,
        help="mouse protocol (default auto: detected from the stream)",
    )
    parser.add_argument(
        "--count",
        type=Integer("a packet count in 1..1000000000", 1, 10**9),
        default=None,
        metavar="N",
        help="stop after N packets (default: run until Ctrl-C)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    sim = parser.add_argument_group("with --port sim")
    sim.add_argument(
        "--pattern",
        default="circle",
        choices=("circle", "sweep", "still"),
        help="the simulator's motion (default circle)",
    )
    sim.add_argument("--script", metavar="FILE", help="the simulator plays this script")
    sim.add_argument("--fast", action="store_true", help="no 1200-baud pacing")
    parser.set_defaults(func=_trackball)
