"""A simulated serial trackball behind a pseudo-terminal (``devicesim trackball``).

The program creates a pty, prints one JSON line ``{"port", "protocol", "pid", "source",
"fast"}`` on stdout and then behaves as a serial mouse of the chosen protocol
(``protocol/trackball.py``, TRACKBALL.md):

- **Identification.** A real mouse is powered from RTS and sends its identification (``M``,
  ``M3``; nothing for Mouse Systems) when the host raises it.  A pty has no modem lines, so
  the simulator watches the line settings instead: every host that opens the port with
  pyserial sets them (1200 baud, 7N1 or 8N1), the simulator sees the change, sends its
  identification and sets the speed back to 50 baud (which no host asks for), so the
  next host to open is seen too.  Motion starts at the first host's open (time 0 of a
  script); ``--no-wait`` starts at once.
- **Pacing.** A packet leaves when a 1200-baud line would have finished sending it (9 bits
  a byte for 7N1, 10 for 8N1: a Microsoft packet takes 22.5 ms, a Mouse Systems one
  41.7 ms); ``--fast`` sends at once.  A pattern is a position over time sampled at
  ``--rate`` Hz: while the line is busy the motion adds up and leaves in the next packet,
  as a real mouse's counters do.
- **Patterns.** ``circle`` (radius 40 counts, one turn in 4 s), ``sweep`` (x from 0 to 400
  counts and back in 8 s: a day of sun azimuth), ``still`` (nothing but the identification).
- **Scripts** (``--script FILE``): one event per line, ``TIME DX DY [BUTTONS]``; ``TIME`` in
  seconds since the start (non-decreasing), ``DX``/``DY`` integer counts with **dy positive
  up**, ``BUTTONS`` the letters ``L``, ``M``, ``R`` held during the event, or ``-`` (none,
  the default).  ``#`` starts a comment; blank lines are skipped.  A move larger than the
  protocol's packet range is sent as several packets (``protocol.trackball.packets``).
  Each line's packets are sent in order, none merged; after the last line the trackball
  stays still until stopped.  Example::

      # t    dx   dy  buttons
      0.00    5   -3
      0.05    0    0  L       # press left
      0.10   12    4  L       # drag
      0.15    0    0  -       # release

It runs until SIGINT or SIGTERM.  Like ``noisy_line`` this is plumbing around a pty: the
encoding is the shared ``protocol.trackball``.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import termios
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from protocol.trackball import (
    BAUD_RATE,
    MouseEvent,
    MouseProtocol,
    byte_format,
    identification,
    packets,
)

from .pty_link import PtyLink, process_id

__all__ = [
    "ScriptStep",
    "parse_script",
    "PATTERNS",
    "Trackball",
    "run",
    "run_cli",
    "pattern_position",
]

PATTERNS = ("circle", "sweep", "still")
DEFAULT_RATE = 40.0  #: pattern samples per second (a Microsoft line carries at most 44)
_POLL_S = 0.02  #: how often the line settings are looked at while waiting
#: The speed the line is left at while no host has set it up: one no host asks for, so that
#: any host's settings differ from it (a pty has no real speed).
_IDLE_SPEED = termios.B50
_BUTTONS = {"L": "left", "M": "middle", "R": "right"}


@dataclass(frozen=True, slots=True)
class ScriptStep:
    """One line of a script: at ``time`` seconds, send ``event``."""

    time: float
    event: MouseEvent


def parse_script(text: str) -> list[ScriptStep]:
    """The steps of a script (format in the module docstring).

    Raises
    ------
    ValueError
        A malformed line (the message gives its number), or times going backwards.
    """
    steps: list[ScriptStep] = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].split()
        if not line:
            continue
        try:
            if len(line) not in (3, 4):
                raise ValueError("expected TIME DX DY [BUTTONS]")
            when, dx, dy = float(line[0]), int(line[1]), int(line[2])
            letters = line[3] if len(line) == 4 else "-"
            if letters != "-" and (set(letters) - set(_BUTTONS) or not letters):
                raise ValueError(f"buttons must be letters of LMR or '-', not {letters!r}")
            if not math.isfinite(when) or when < 0:
                raise ValueError(f"time must be a number >= 0, not {line[0]!r}")
            if steps and when < steps[-1].time:
                raise ValueError("times must not go backwards")
        except ValueError as exc:
            raise ValueError(f"script line {number}: {exc}: {raw.strip()!r}") from None
        held = {name: letter in letters for letter, name in _BUTTONS.items()}
        steps.append(ScriptStep(when, MouseEvent(dx, dy, **held)))
    return steps


def pattern_position(pattern: str, t: float) -> tuple[int, int]:
    """Where the ball has rolled to after ``t`` seconds of ``pattern`` (integer counts)."""
    if pattern == "circle":
        angle = 2 * math.pi * t / 4.0
        return round(40 * math.cos(angle)) - 40, round(40 * math.sin(angle))
    if pattern == "sweep":
        phase = (t / 8.0) % 1.0
        return round(400 * (1 - abs(2 * phase - 1))), 0
    if pattern == "still":
        return 0, 0
    raise ValueError(f"pattern must be one of {PATTERNS}, not {pattern!r}")


class Trackball:
    """The simulated mouse on its pty: ``port`` is the path for the host."""

    def __init__(self, protocol: MouseProtocol, *, fast: bool = False) -> None:
        self.protocol = protocol
        self.fast = fast
        data_bits, _, stop_bits = byte_format(protocol)
        self.byte_time = (1 + data_bits + stop_bits) / BAUD_RATE
        self.link = PtyLink()
        self.port = self.link.port
        self._settings = self._reset_speed()
        self._line_free = 0.0
        self.opens = 0  #: host opens seen
        self.dropped = 0  #: packets lost because nobody read the line

    # ------------------------------------------------------------------ the host's side

    def _line_settings(self) -> tuple[int, int, int]:
        attrs = termios.tcgetattr(self.link.fileno())  # the master reports the slave's
        return attrs[2], attrs[4], attrs[5]

    def _reset_speed(self) -> tuple[int, int, int]:
        attrs = termios.tcgetattr(self.link.fileno())
        attrs[4] = attrs[5] = _IDLE_SPEED
        termios.tcsetattr(self.link.fileno(), termios.TCSANOW, attrs)
        return self._line_settings()

    def check_open(self) -> bool:
        """Whether a host set the line up since the last look; if so, identify."""
        if self._line_settings() == self._settings:
            return False
        self._settings = self._reset_speed()
        self.opens += 1
        self._send(identification(self.protocol))
        return True

    # ------------------------------------------------------------------ sending

    def _send(self, data: bytes) -> None:
        if not data:
            return
        now = time.monotonic()
        if not self.fast:
            start = max(now, self._line_free)
            self._line_free = start + len(data) * self.byte_time
            self._sleep_until(self._line_free, lambda: False)
        if self.link.write_some(data) < len(data):
            self.dropped += 1

    def send_event(self, event: MouseEvent) -> None:
        """Send ``event`` (several packets for a large move), each paced by the line."""
        for packet in packets(self.protocol, event):
            self._send(packet)

    def line_free_at(self) -> float:
        return 0.0 if self.fast else self._line_free

    def _sleep_until(self, deadline: float, stopping: Callable[[], bool]) -> bool:
        """Sleep until ``deadline``, looking at the line settings; ``False`` if stopped."""
        while not stopping():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return True
            time.sleep(min(remaining, _POLL_S))
            self.check_open()
        return False

    # ------------------------------------------------------------------ playing

    def wait_for_host(self, stopping: Callable[[], bool]) -> bool:
        while not stopping():
            if self.check_open():
                return True
            time.sleep(_POLL_S)
        return False

    def play_script(self, steps: list[ScriptStep], stopping: Callable[[], bool]) -> None:
        start = time.monotonic()
        for step in steps:
            if not self._sleep_until(start + step.time, stopping):
                return
            self.send_event(step.event)

    def play_pattern(self, pattern: str, rate: float, stopping: Callable[[], bool]) -> None:
        start = time.monotonic()
        sent = (0, 0)
        for tick in _ticks(start, rate):
            if not self._sleep_until(max(tick, self.line_free_at()), stopping):
                return
            x, y = pattern_position(pattern, time.monotonic() - start)
            if (x, y) != sent:
                self.send_event(MouseEvent(x - sent[0], y - sent[1]))
                sent = (x, y)

    def idle(self, stopping: Callable[[], bool]) -> None:
        while self._sleep_until(time.monotonic() + 0.2, stopping):
            pass

    def info(self, source: str) -> dict[str, object]:
        return {
            "port": self.port,
            "protocol": self.protocol.value,
            "pid": process_id(),
            "source": source,
            "fast": self.fast,
        }

    def close(self) -> None:
        self.link.close()


def _ticks(start: float, rate: float) -> Iterator[float]:
    k = 1
    while True:
        yield start + k / rate
        k += 1


def run(
    protocol: MouseProtocol,
    *,
    pattern: str = "circle",
    script: Path | None = None,
    rate: float = DEFAULT_RATE,
    fast: bool = False,
    wait: bool = True,
) -> int:
    """``devicesim trackball``: print the start-up line, play, stop on SIGINT/SIGTERM."""
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, not {pattern!r}")
    if not rate > 0:
        raise ValueError(f"rate must be > 0, not {rate}")
    steps = parse_script(script.read_text(encoding="utf-8")) if script is not None else None
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    def stopping() -> bool:
        return stop

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    ball = Trackball(protocol, fast=fast)
    try:
        source = f"script:{script}" if script is not None else f"pattern:{pattern}"
        sys.stdout.write(json.dumps(ball.info(source)) + "\n")
        sys.stdout.flush()
        sys.stdout = sys.stderr
        if wait:
            ball.wait_for_host(stopping)
        else:
            ball._send(identification(protocol))
        if steps is not None:
            ball.play_script(steps, stopping)
        elif pattern != "still":
            ball.play_pattern(pattern, rate, stopping)
        ball.idle(stopping)
    finally:
        ball.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def run_cli(args: argparse.Namespace) -> int:
    """``devicesim trackball`` from parsed arguments (errors as one line, exit 2)."""
    try:
        return run(
            MouseProtocol(args.protocol),
            pattern=args.pattern,
            script=None if args.script is None else Path(args.script),
            rate=args.rate,
            fast=args.fast,
            wait=not args.no_wait,
        )
    except (OSError, ValueError) as exc:
        print(f"devicesim trackball: error: {exc}", file=sys.stderr)
        return 2
