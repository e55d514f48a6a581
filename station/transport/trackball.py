"""The operator's trackball: a serial mouse read by one thread, events to a callback.

``TrackballReader.open(url)`` opens the port with pyserial's ``serial_for_url`` (a device
path such as ``/dev/ttyUSB0``, or any pyserial URL) exclusively, at 1200 baud with the byte
format of the protocol (7N1 for Microsoft and Logitech, 8N1 for Mouse Systems and for an
unknown protocol: a 7N1 mouse reads correctly on an 8N1 port once the decoder masks bit 7).
One reader thread owns the port, feeds a ``protocol.trackball.MouseDecoder`` and calls
``on_event(MouseEvent)`` for each packet, from that thread (keep the callback short: a
console hands the event on to its own thread).  When the line has been quiet for a few byte
times the reader tells the decoder (``MouseDecoder.idle``), so a Logitech packet without a
4th byte is not held back.

A port that goes away (unplugged adapter, simulator stopped) ends the thread and is
reported once: ``on_error(TrackballGoneError)`` if given, and ``error`` holds it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

import serial

from protocol.connection import NEED_DATA
from protocol.trackball import BAUD_RATE, MouseDecoder, MouseEvent, MouseProtocol, byte_format
from station.errors import DeviceGoneError, LinkError, PortBusyError

__all__ = ["TrackballReader", "TrackballGoneError", "QUIET_S", "EventCallback"]

#: A read that waits this long and gets nothing means the line is quiet (6 byte times).
QUIET_S = 0.05
EventCallback = Callable[[MouseEvent], None]
ErrorCallback = Callable[["TrackballGoneError"], None]


class TrackballGoneError(DeviceGoneError):
    """The trackball's port went away (EIO, hang-up, adapter unplugged)."""


class _Port(Protocol):
    """What the reader needs of a pyserial port."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def close(self) -> None: ...


class TrackballReader:
    """A trackball on a serial port; use ``TrackballReader.open`` (or the constructor with
    an already open port), and ``close`` or a ``with`` block.

    Attributes
    ----------
    url
        Where the port is.
    decoder
        The ``MouseDecoder`` (``decoder.protocol`` once detected).
    events
        Events handed to the callback so far.
    error
        The ``TrackballGoneError`` that ended the reader, or ``None``.
    """

    def __init__(
        self,
        port: _Port,
        *,
        url: str = "",
        protocol: MouseProtocol | None = None,
        on_event: EventCallback,
        on_error: ErrorCallback | None = None,
    ) -> None:
        self.url = url
        self.decoder = MouseDecoder(protocol)
        self.events = 0
        self.error: TrackballGoneError | None = None
        self._port = port
        self._on_event = on_event
        self._on_error = on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"trackball {url}", daemon=True)
        self._thread.start()

    @classmethod
    def open(
        cls,
        url: str,
        protocol: MouseProtocol | None = None,
        *,
        on_event: EventCallback,
        on_error: ErrorCallback | None = None,
        exclusive: bool = True,
    ) -> TrackballReader:
        """Open ``url`` for ``protocol`` (``None``: detect it) and start reading.

        Raises
        ------
        PortBusyError
            Another program holds the port.
        LinkError
            The port cannot be opened.
        """
        data_bits, parity, stop_bits = byte_format(protocol or MouseProtocol.MOUSESYSTEMS)
        try:
            port = serial.serial_for_url(
                url,
                baudrate=BAUD_RATE,
                bytesize=data_bits,
                parity=parity,
                stopbits=stop_bits,
                timeout=QUIET_S,
                exclusive=exclusive,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            text = str(exc)
            if "exclusively lock" in text or isinstance(exc.__context__, BlockingIOError):
                raise PortBusyError(f"port busy: {url} is in use by another program") from None
            raise LinkError(f"cannot open the trackball's port {url!r}: {text}") from None
        return cls(port, url=url, protocol=protocol, on_event=on_event, on_error=on_error)

    @property
    def protocol(self) -> MouseProtocol | None:
        """The protocol in use (``None`` while it is being detected)."""
        return self.decoder.protocol

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        port = self._port
        while not self._stop.is_set():
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError, TypeError, ValueError) as exc:
                if not self._stop.is_set():
                    self._fail(exc)
                return
            if data:
                self.decoder.receive_data(data)
            else:
                self.decoder.idle()
            while (event := self.decoder.next_event()) is not NEED_DATA:
                assert isinstance(event, MouseEvent)
                self.events += 1
                self._on_event(event)

    def _fail(self, exc: BaseException) -> None:
        self.error = TrackballGoneError(f"trackball on {self.url or 'its port'} went away: {exc}")
        if self._on_error is not None:
            self._on_error(self.error)

    def close(self) -> None:
        """Stop the reader thread (waiting for it) and close the port; idempotent."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join()
        self._port.close()

    def __enter__(self) -> TrackballReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "reading" if self.alive else "stopped"
        name = self.protocol.value if self.protocol else "detecting"
        return f"TrackballReader({self.url!r}, {name}, {state}, events={self.events})"
