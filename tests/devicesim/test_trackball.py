"""The simulated trackball: its script format, its patterns, and its pty (identification
when a host sets the line up, packets in the protocol's bytes)."""

from __future__ import annotations

import time

import pytest
import serial

from devicesim.trackball import Trackball, parse_script, pattern_position
from protocol.trackball import MouseEvent, MouseProtocol, encode, identification

SCRIPT = """\
# t    dx   dy  buttons
0.00    5   -3
0.05    0    0  L       # press left
0.10   12    4  LMR

0.15    0    0  -
"""


def test_script_lines_become_events() -> None:
    steps = parse_script(SCRIPT)
    assert [s.time for s in steps] == [0.0, 0.05, 0.10, 0.15]
    assert [s.event for s in steps] == [
        MouseEvent(5, -3),
        MouseEvent(0, 0, left=True),
        MouseEvent(12, 4, left=True, middle=True, right=True),
        MouseEvent(0, 0),
    ]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0.0 1", "line 1: expected TIME DX DY"),
        ("0.0 1 2\nx 1 2", "line 2: could not convert"),
        ("0.0 1.5 2", "line 1: invalid literal"),
        ("0.0 1 2 LX", "line 1: buttons must be letters"),
        ("1.0 1 2\n0.5 0 0", "line 2: times must not go backwards"),
        ("-1 0 0", "line 1: time must be a number >= 0"),
    ],
)
def test_bad_script_lines_are_named(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_script(text)


def test_patterns_start_at_rest_and_move() -> None:
    for pattern in ("circle", "sweep", "still"):
        assert pattern_position(pattern, 0.0) == (0, 0)
    assert pattern_position("circle", 1.0) == (-40, 40)  # a quarter turn
    assert pattern_position("sweep", 4.0) == (400, 0)  # half way: the far end
    assert pattern_position("still", 3.0) == (0, 0)
    with pytest.raises(ValueError, match="pattern"):
        pattern_position("zigzag", 0.0)


def _read(port: serial.Serial, count: int) -> bytes:
    data = b""
    deadline = time.monotonic() + 5
    while len(data) < count and time.monotonic() < deadline:
        data += port.read(count - len(data))
    return data


@pytest.mark.parametrize("protocol", list(MouseProtocol))
def test_identifies_when_a_host_sets_the_line_up(protocol: MouseProtocol) -> None:
    ball = Trackball(protocol, fast=True)
    try:
        assert not ball.check_open()  # nobody there yet
        for _ in range(2):  # and again for the next host
            with serial.Serial(ball.port, 1200, timeout=0.1) as host:
                assert ball.check_open()
                assert not ball.check_open()
                ident = identification(protocol)
                assert _read(host, len(ident)) == ident
                event = MouseEvent(300, -7, right=True)
                ball.send_event(event)
                wire = encode(protocol, event)
                assert _read(host, len(wire)) == wire
        assert ball.opens == 2
    finally:
        ball.close()


def test_paced_like_a_1200_baud_line() -> None:
    ball = Trackball(MouseProtocol.MOUSESYSTEMS)
    try:
        assert ball.byte_time == pytest.approx(10 / 1200)  # 8N1
        with serial.Serial(ball.port, 1200, timeout=0.1) as host:
            ball.send_event(MouseEvent(1, 1))
            assert _read(host, 5) == encode(MouseProtocol.MOUSESYSTEMS, MouseEvent(1, 1))
    finally:
        ball.close()
    ms = Trackball(MouseProtocol.MICROSOFT)
    ms.close()
    assert ms.byte_time == pytest.approx(9 / 1200)  # 7N1
