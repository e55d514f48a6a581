"""The device server: one pty, one endpoint, one video clock, in a single-threaded loop.

The loop waits on the pty until bytes arrive or the next vertical blank is due.  Bytes go
through the endpoint in the blocks they arrive in (``PtyLink.read`` gathers up to about
``READ_BATCH`` bytes) and the replies of a block leave in one write, so the per-frame cost
of the protocol stays in the decoder and the device.  The video clock ticks at the
profile's frame rate on a monotonic schedule:

- faithful timing: each tick is the device's vertical blank (``Endpoint.vblank``), which
  applies a requested commit and advances passes; the frame is published after it;
- fast timing: the endpoint makes its own blanks when a command needs one, and the frame is
  published at once after such a blank, before the reply leaves, so a host that got the
  COMMIT reply finds the new picture in the video output; the clock's ticks only publish
  what bank loads changed in between.

A frame is published only when it may have changed.  SIGINT and SIGTERM end the loop
within one frame period; the pty and the video segment are removed on the way out.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from protocol.profile import Profile

from .core import Device
from .endpoint import Endpoint, Timing
from .pty_link import PtyLink, process_id
from .video import VideoWriter, segment_name

__all__ = ["Server", "run"]

#: How long a reply may wait for the host to read the line before it is dropped (the host
#: retries and gets it again from the endpoint's record).
WRITE_TIMEOUT_S = 2.0


class Server:
    """Owns the device, the endpoint, the pty and the video segment of one ``serve`` run."""

    def __init__(self, profile: Profile, timing: Timing = "fast", engine: str = "fast") -> None:
        self.profile = profile
        self.timing: Timing = timing
        self.device = Device(profile, engine=engine)
        self.endpoint = Endpoint(self.device, timing)
        self.pid = process_id()
        self.link: PtyLink | None = None
        self.video: VideoWriter | None = None
        try:
            self.link = PtyLink()
            self.video = VideoWriter(segment_name(self.pid), profile.max_width, profile.max_height)
        except BaseException:
            self.close()
            raise
        self._published = -1  # endpoint generation last published
        self.log: Callable[[str], None] = lambda text: print(text, file=sys.stderr, flush=True)

    def info(self) -> dict[str, Any]:
        """What the start-up line reports: where to connect and what the device is."""
        assert self.link is not None and self.video is not None
        return {
            "port": self.link.port,
            "video": self.video.name,
            "profile": dataclasses.asdict(self.profile),
            "timing": self.timing,
            "pid": self.pid,
            "engine": self.device.engine,
        }

    # ----------------------------------------------------------------- the loop

    def serve(self, stopping: Callable[[], bool]) -> None:
        """Serve until ``stopping()`` is true (checked at least once a frame period)."""
        link, endpoint = self.link, self.endpoint
        assert link is not None
        period = 1.0 / self.profile.frame_rate
        faithful = self.timing == "faithful"
        self._publish()  # the reset picture, so a viewer has a frame from the start
        next_blank = time.monotonic() + period
        while not stopping():
            timeout = next_blank - time.monotonic()
            if timeout > 0 and link.wait(timeout):
                data = link.read()
                if data:
                    blanks = endpoint.vblanks
                    out = endpoint.receive(data)
                    if endpoint.vblanks != blanks:  # fast timing: a commit or pass showed
                        self._publish()
                    self._send(out)
                continue
            now = time.monotonic()
            if now < next_blank:
                continue
            if faithful:
                out = endpoint.vblank()
                self._publish()
                self._send(out)
            else:
                self._publish()
            next_blank += period
            if next_blank <= now:  # fell behind (a long command): skip, do not burst
                next_blank = now + period

    def _publish(self) -> None:
        """Copy the displayed frame into the video output if it may have changed."""
        endpoint = self.endpoint
        if endpoint.generation == self._published or self.video is None:
            return
        self._published = endpoint.generation
        try:
            frame = endpoint.frame_rgbx()  # the device's RGBX buffer: one copy to publish
        except Exception as exc:  # a device bug: the link reports it as INTERNAL, go on
            self.log(f"devicesim: internal error computing the video frame: {exc!r}")
            return
        self.video.publish(self.device.frame_number, frame)

    def _send(self, out: bytes) -> None:
        errors = self.endpoint.internal_errors
        while errors:
            self.log(f"devicesim: internal error: {errors.popleft()}")
        if not out or self.link is None:
            return
        try:
            self.link.write(out, timeout=WRITE_TIMEOUT_S)
        except TimeoutError:
            self.log(f"devicesim: host not reading; dropped {len(out)} reply bytes")

    # ----------------------------------------------------------------- shutdown

    def close(self) -> None:
        """Remove the video segment, close the pty, stop the device's workers."""
        if self.video is not None:
            self.video.close(unlink=True)
            self.video = None
        if self.link is not None:
            self.link.close()
            self.link = None
        self.device.close()


def run(profile: Profile, timing: Timing, engine: str = "fast") -> int:
    """``devicesim serve``: print the start-up JSON line, serve until SIGINT/SIGTERM."""
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    server = Server(profile, timing, engine)
    try:
        sys.stdout.write(json.dumps(server.info()) + "\n")
        sys.stdout.flush()
        sys.stdout = sys.stderr  # nothing else may go to the pipe the launcher reads once
        server.serve(lambda: stop)
    finally:
        server.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
