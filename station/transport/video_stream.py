"""The video output of a remote device: the compressed frame stream of SPEC.md section 4.4.

A device reached over ``socket://`` or ``rfc2217://`` shares no memory with the station;
``devicesim serve --video-stream HOST:PORT`` sends its published frames over a second
connection, like a monitor cable, and ``VideoStreamReader`` receives them on one thread,
keeping the newest.  It reads like ``VideoReader`` (``read``, ``read_rgbx``, ``latest``,
``sequence``), so a monitor can use either.
"""

from __future__ import annotations

import socket
import threading
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import NDArray

from protocol.video_stream import StreamDecoder, StreamError
from station.errors import LinkError

__all__ = ["VideoStreamReader", "VideoStreamError", "stream_address"]

CONNECT_TIMEOUT_S = 5.0


class VideoStreamError(LinkError):
    """The video stream cannot be reached or carried something that is not one."""


def stream_address(url: str) -> tuple[str, int]:
    """``(host, port)`` of a stream URL, ``tcp://HOST:PORT`` (or bare ``HOST:PORT``)."""
    parts = urlsplit(url if "://" in url else f"tcp://{url}")
    if parts.scheme != "tcp" or parts.hostname is None or parts.port is None:
        raise VideoStreamError(f"a video stream is tcp://HOST:PORT, not {url!r}")
    return parts.hostname, parts.port


class VideoStreamReader:
    """Receives a device's video stream at ``url`` (``tcp://HOST:PORT``).

    ``error`` holds what ended the stream early (``None`` while it runs or after ``close``).
    """

    def __init__(self, url: str) -> None:
        self.url = url
        try:
            self._sock = socket.create_connection(stream_address(url), timeout=CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise VideoStreamError(f"cannot reach the video stream at {url}: {exc}") from None
        self._sock.settimeout(0.2)
        self._lock = threading.Lock()
        self._latest: tuple[int, NDArray[np.uint8]] | None = None
        self._count = 0
        self._read_count = 0
        self._stop = False
        self.error: Exception | None = None
        self.bytes_received = 0
        self._thread = threading.Thread(target=self._run, name="video-stream-reader")
        self._thread.start()

    def _run(self) -> None:
        decoder = StreamDecoder()
        try:
            while not self._stop:
                try:
                    data = self._sock.recv(1 << 20)
                except TimeoutError:
                    continue
                if not data:
                    if not self._stop:
                        self.error = VideoStreamError("the device closed its video stream")
                    return
                self.bytes_received += len(data)
                decoder.feed(data)
                while (got := decoder.next_frame()) is not None:
                    rgb = np.frombuffer(got.rgb, np.uint8).reshape(got.height, got.width, 3)
                    with self._lock:
                        self._latest = (got.frame, rgb)
                        self._count += 1
        except (OSError, StreamError) as exc:
            if not self._stop:
                self.error = VideoStreamError(f"video stream {self.url}: {exc}")

    def sequence(self) -> int:
        """Frames received so far: it changes whenever a new frame arrived.

        Raises
        ------
        VideoStreamError
            The stream ended early (``error``) and its last frame was already read.
        """
        if self.error is not None and self._count == self._read_count:
            raise self.error
        return self._count

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame as ``(frame_number, rgb)`` if it arrived since the last call."""
        with self._lock:
            if self._latest is None or self._count == self._read_count:
                return None
            self._read_count = self._count
            return self._latest

    def read_rgbx(self) -> tuple[int, NDArray[np.uint8]] | None:
        """Like ``read``, but as a new (H, W, 4) RGBX array (X = 0), the shared-memory layout.

        Raises
        ------
        VideoStreamError
            The stream ended early (``error``) and its last frame was already taken.
        """
        got = self.read()
        if got is None:
            if self.error is not None:
                raise self.error
            return None
        number, rgb = got
        h, w, _ = rgb.shape
        rgbx = np.zeros((h, w, 4), np.uint8)
        rgbx[..., :3] = rgb
        return number, rgbx

    def latest(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame even if already read; ``None`` before the first one."""
        with self._lock:
            return self._latest

    def close(self) -> None:
        """Stop receiving and disconnect (idempotent)."""
        self._stop = True
        self._thread.join()
        self._sock.close()

    def __enter__(self) -> VideoStreamReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
