"""The video stream's writer: published frames to TCP viewers (SPEC.md section 4.4).

``devicesim serve --video-stream HOST:PORT`` listens there (port 0: any free one, reported
as ``"video_stream"`` in the start-up line).  The server hands each published frame to
``publish``, which only keeps it (the device's frame buffer is never changed after it was
handed out); one sender thread encodes the newest frame for every viewer and sends it, so
a slow viewer skips frames instead of slowing the device, as a monitor would.
"""

from __future__ import annotations

import selectors
import socket
import threading
from typing import cast

import numpy as np
import numpy.typing as npt

from protocol.video_stream import StreamEncoder

from .core.device import rgb_from_rgbx

__all__ = ["VideoStream", "parse_address"]

U8 = npt.NDArray[np.uint8]


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``:PORT`` or ``PORT`` alone: the loopback address)."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"video stream address must look like 127.0.0.1:0, not {text!r}") from None
    if not 0 <= number < 65536:
        raise ValueError(f"port {number} not in 0..65535")
    return host or "127.0.0.1", number


class _Viewer:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.encoder = StreamEncoder()
        self.out = bytearray(self.encoder.greeting())
        self.sent_frame = -1


class VideoStream:
    """Listens on ``(host, port)`` and streams published frames to every viewer."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._listener = socket.create_server((host, port))
        self._listener.setblocking(False)
        self.host, self.port = self._listener.getsockname()[:2]
        self._lock = threading.Condition()
        self._latest: tuple[int, U8] | None = None
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_w.setblocking(False)
        self._thread = threading.Thread(target=self._run, name="video-stream", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    def publish(self, frame_number: int, rgbx: U8) -> None:
        """Make ``rgbx`` (the device's read-only (H, W, 4) frame) the newest frame."""
        with self._lock:
            self._latest = (frame_number, rgbx)
        try:
            self._wake_w.send(b"\0")
        except (BlockingIOError, OSError):
            pass  # a wake-up is already pending

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ, "accept")
        sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        viewers: dict[socket.socket, _Viewer] = {}
        encoded: tuple[int, int, int, bytes] | None = None  # frame, width, height, rgb
        try:
            while not self._stop:
                for key, _ in sel.select(0.1):
                    if key.data == "accept":
                        try:
                            sock, _addr = self._listener.accept()
                        except BlockingIOError:
                            continue
                        sock.setblocking(False)
                        viewers[sock] = _Viewer(sock)
                        sel.register(sock, selectors.EVENT_READ, "viewer")
                    elif key.data == "wake":
                        self._wake_r.recv(4096)
                    else:
                        sock = cast(socket.socket, key.fileobj)
                        if not _still_there(sock):
                            sel.unregister(sock)
                            viewers.pop(sock).sock.close()
                with self._lock:
                    latest = self._latest
                if latest is not None and viewers and (encoded is None or encoded[0] != latest[0]):
                    rgb = rgb_from_rgbx(latest[1])
                    encoded = (latest[0], rgb.shape[1], rgb.shape[0], rgb.tobytes())
                for viewer in list(viewers.values()):
                    if encoded is not None and not viewer.out and viewer.sent_frame != encoded[0]:
                        viewer.out += viewer.encoder.record(*encoded)
                        viewer.sent_frame = encoded[0]
                    if viewer.out and not _flush(viewer):
                        sel.unregister(viewer.sock)
                        viewers.pop(viewer.sock).sock.close()
                for viewer in viewers.values():
                    want = selectors.EVENT_READ | (selectors.EVENT_WRITE if viewer.out else 0)
                    sel.modify(viewer.sock, want, "viewer")
        finally:
            for viewer in viewers.values():
                viewer.sock.close()
            sel.close()

    def close(self) -> None:
        """Stop the sender, disconnect every viewer, close the listener."""
        self._stop = True
        try:
            self._wake_w.send(b"\0")
        except OSError:
            pass
        self._thread.join()
        self._listener.close()
        self._wake_r.close()
        self._wake_w.close()


def _flush(viewer: _Viewer) -> bool:
    """Send what the socket takes now; False if the viewer is gone."""
    try:
        sent = viewer.sock.send(viewer.out)
    except BlockingIOError:
        return True
    except OSError:
        return False
    del viewer.out[:sent]
    return True


def _still_there(sock: socket.socket) -> bool:
    """A viewer sends nothing: readable means it closed (or sent junk, which is dropped)."""
    try:
        return bool(sock.recv(4096))
    except BlockingIOError:
        return True
    except OSError:
        return False
