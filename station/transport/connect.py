"""Open "a device": the one place that turns ``--port URL`` (or nothing) into a live link.

Every program reaches a display processor the same way: with a port (a device path or a
pyserial URL) it opens the link there; without one it starts a local ``devicesim serve``
(``device_process``), opens the link to its pty and attaches to its video output.  What it
opened comes back as one :class:`DeviceConnection`, closed in the reverse order (video,
link, device process), so a program never leaks a server or a shared-memory mapping, and a
failure half-way closes what was already open.

Errors are the transport's own (``LinkError`` and its subclasses) with a one-line message:
the command line prints them as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

from station.transport.device_process import DeviceProcess, DeviceStartError
from station.transport.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT, DEFAULT_WINDOW, Link
from station.transport.video import VideoReader

__all__ = ["DeviceConnection", "connect"]


@dataclass(eq=False)
class DeviceConnection:
    """An open link to a device, its video output and the local server, if we started one.

    Attributes
    ----------
    link
        The identified link (``link.profile`` is the device's profile).
    video
        The device's video output when we know where it is (a device we started), else
        ``None``: the station then reads frames back over the link.
    process
        The ``devicesim serve`` we started, or ``None`` for a device at a given port.
    """

    link: Link
    video: VideoReader | None = None
    process: DeviceProcess | None = None

    @property
    def port(self) -> str:
        """Where the link is: the given URL or the local server's pty."""
        return self.link.url

    def close(self) -> None:
        """Close the video reader and the link, then stop the server (idempotent)."""
        video, self.video = self.video, None
        process, self.process = self.process, None
        try:
            if video is not None:
                video.close()
        finally:
            try:
                self.link.close()
            finally:
                if process is not None:
                    process.stop()

    def __enter__(self) -> DeviceConnection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def connect(
    port: str | None = None,
    *,
    profile: str = "gmr270",
    timing: str = "fast",
    timeout: float = DEFAULT_TIMEOUT,
    retries: int = DEFAULT_RETRIES,
    window: int = DEFAULT_WINDOW,
) -> DeviceConnection:
    """Open the device at ``port``, or start a local ``devicesim serve`` when it is None.

    Parameters
    ----------
    port : str, optional
        A serial device path or pyserial URL (``socket://host:port``, ``rfc2217://...``).
    profile, timing : str
        The profile and timing of a device we start (ignored with ``port``: a device
        reports its own profile when the link identifies it).
    timeout, retries, window
        The link's reply timeout (s), resends and bulk window (see ``Link``).

    Raises
    ------
    LinkError
        The port cannot be opened, nothing answered, the server did not start
        (``DeviceStartError``) or its video output is unusable (``VideoError``).

    Examples
    --------
    >>> with connect() as device:  # doctest: +SKIP
    ...     print(device.link.profile.name, device.video is not None)
    gmr270 True
    """
    if port is not None:
        return DeviceConnection(Link.open(port, timeout=timeout, retries=retries, window=window))
    try:
        process = DeviceProcess.start(profile=profile, timing=timing)
    except DeviceStartError as exc:
        raise DeviceStartError(_one_line(str(exc))) from None
    video: VideoReader | None = None
    try:
        video = VideoReader(process.video)
        link = Link.open(process.port, timeout=timeout, retries=retries, window=window)
    except BaseException:
        if video is not None:
            video.close()
        process.stop()
        raise
    return DeviceConnection(link, video, process)


def _one_line(message: str) -> str:
    """A start-up failure in one line: what failed, and the last thing the server said.

    The server's stderr may be a usage text or a traceback; its last line names the cause.
    """
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    if len(lines) <= 1:
        return message.strip()
    head = lines[0].split("; it said:", 1)[0]
    return f"{head}; it said: {lines[-1]}"
