"""``TrackballReader``: one thread decodes the port, events reach the callback, a port that
goes away is reported once, exclusive open, and ``close`` leaves nothing behind."""

from __future__ import annotations

import os
import queue
import termios
import threading
import tty

import pytest
import serial

from protocol.trackball import MouseEvent, MouseProtocol, encode, identification
from station.errors import LinkError, PortBusyError
from station.transport.trackball import QUIET_S, TrackballGoneError, TrackballReader

MS, LOGI, MSC = MouseProtocol.MICROSOFT, MouseProtocol.LOGITECH, MouseProtocol.MOUSESYSTEMS
EVENTS = [MouseEvent(3, -4), MouseEvent(0, 0, left=True), MouseEvent(-20, 7, right=True)]
WAIT_S = 5.0


def _take(inbox: queue.Queue[MouseEvent], count: int) -> list[MouseEvent]:
    return [inbox.get(timeout=WAIT_S) for _ in range(count)]


@pytest.mark.parametrize("protocol", [MS, LOGI, MSC, None])
def test_events_reach_the_callback_from_the_reader_thread(
    protocol: MouseProtocol | None,
) -> None:
    port = serial.serial_for_url("loop://", timeout=QUIET_S)
    inbox: queue.Queue[MouseEvent] = queue.Queue()
    threads: set[threading.Thread] = set()

    def on_event(event: MouseEvent) -> None:
        threads.add(threading.current_thread())
        inbox.put(event)

    wire_protocol = protocol or MSC
    with TrackballReader(port, url="loop://", protocol=protocol, on_event=on_event) as reader:
        events = EVENTS * 2  # enough packets for detection
        port.write(b"".join(encode(wire_protocol, e) for e in events))
        assert _take(inbox, len(events)) == events
        assert reader.protocol is wire_protocol
        assert reader.events == len(events)
    assert threads and threading.main_thread() not in threads
    assert not reader.alive


def test_logitech_packet_without_fourth_byte_comes_out_when_the_line_is_quiet() -> None:
    port = serial.serial_for_url("loop://", timeout=QUIET_S)
    inbox: queue.Queue[MouseEvent] = queue.Queue()
    with TrackballReader(port, protocol=LOGI, on_event=inbox.put):
        port.write(identification(LOGI) + encode(MS, MouseEvent(5, 5)))  # no 4th byte
        assert _take(inbox, 1) == [MouseEvent(5, 5)]


class _BrokenPort:
    """A port whose adapter was pulled out after the first read."""

    def __init__(self) -> None:
        self.reads = 0
        self.closed = False

    @property
    def in_waiting(self) -> int:
        return 0

    def read(self, size: int = 1) -> bytes:
        self.reads += 1
        if self.reads > 1:
            raise serial.SerialException("read failed: [Errno 5] Input/output error")
        return encode(MS, MouseEvent(1, 1))

    def close(self) -> None:
        self.closed = True


def test_a_port_that_goes_away_is_reported_once() -> None:
    errors: list[TrackballGoneError] = []
    events: list[MouseEvent] = []
    port = _BrokenPort()
    reader = TrackballReader(
        port, url="/dev/ttyUSB9", protocol=MS, on_event=events.append, on_error=errors.append
    )
    reader._thread.join(WAIT_S)
    assert not reader.alive
    assert events == [MouseEvent(1, 1)]
    assert len(errors) == 1 and reader.error is errors[0]
    assert isinstance(errors[0], LinkError) and "/dev/ttyUSB9" in str(errors[0])
    reader.close()
    reader.close()  # idempotent
    assert port.closed


def _pty() -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    os.close(slave)
    return master, name


def test_real_pty_opened_exclusively_with_the_protocols_byte_format() -> None:
    master, name = _pty()
    inbox: queue.Queue[MouseEvent] = queue.Queue()
    try:
        with TrackballReader.open(name, MS, on_event=inbox.put) as reader:
            with pytest.raises(PortBusyError):
                TrackballReader.open(name, MS, on_event=inbox.put)
            # a pty keeps CS8 whatever the host asks (Linux), but takes the speed
            assert termios.tcgetattr(master)[4] == termios.B1200
            os.write(master, bytes(b | 0x80 for b in encode(MS, MouseEvent(-9, 2))))
            assert _take(inbox, 1) == [MouseEvent(-9, 2)]
            assert reader.url == name
    finally:
        os.close(master)


def test_pty_hung_up_is_a_trackball_gone_error() -> None:
    master, name = _pty()
    errors: queue.Queue[TrackballGoneError] = queue.Queue()
    reader = TrackballReader.open(name, MSC, on_event=lambda e: None, on_error=errors.put)
    try:
        os.close(master)
        error = errors.get(timeout=WAIT_S)
        assert isinstance(error, TrackballGoneError)
        assert errors.empty()
    finally:
        reader.close()


def test_open_failure_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="cannot open"):
        TrackballReader.open("/dev/no-such-trackball", on_event=lambda e: None)
