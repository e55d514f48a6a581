"""The console's trackball: a real one at a port, or the simulator (``--trackball sim``).

``open_trackball`` returns something to ``close()``: the ``TrackballReader`` (one reader
thread calling ``on_event``) and, for ``sim``, the ``devicesim trackball --pattern circle``
program it started.  The station never imports the simulator: it runs it as a program and
reads its pty, as it would read a trackball's serial line.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol.trackball import MouseEvent
from station.transport.device_process import TrackballProcess
from station.transport.trackball import TrackballReader

__all__ = ["Trackball", "open_trackball"]


class Trackball:
    """An open trackball reader, and the simulator process behind it (if any)."""

    def __init__(self, reader: TrackballReader, process: TrackballProcess | None) -> None:
        self.reader = reader
        self.process = process

    def close(self) -> None:
        try:
            self.reader.close()
        finally:
            process, self.process = self.process, None
            if process is not None:
                process.stop()


def open_trackball(
    spec: str, on_event: Callable[[MouseEvent], None], pattern: str = "circle"
) -> Trackball:
    """Open ``spec`` (a port, a pyserial URL, ``sim`` or ``sim:SCRIPT``: the simulator
    playing a script file of ``devicesim trackball``), calling ``on_event`` per packet.

    Raises
    ------
    LinkError
        The port cannot be opened or is busy, or the simulator did not start.
    """
    process: TrackballProcess | None = None
    port = spec
    if spec == "sim" or spec.startswith("sim:"):
        script = spec[4:] or None
        process = TrackballProcess.start_trackball("ms", pattern=pattern, script=script)
        port = process.port
    try:
        reader = TrackballReader.open(port, on_event=on_event)
    except BaseException:
        if process is not None:
            process.stop()
        raise
    return Trackball(reader, process)
