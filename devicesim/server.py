"""The device server: one pty, one endpoint, one video clock, in a single-threaded loop.

The loop waits on the pty until bytes arrive, the line can take more replies, or the next
vertical blank is due.  Bytes go through the endpoint in the blocks they arrive in and the
replies of a block leave together, so the per-frame cost of the protocol stays in the
decoder and the device.  The video clock ticks at the profile's frame rate on a monotonic
schedule:

- faithful timing: each tick is the device's vertical blank (``Endpoint.tick``), which
  applies a requested commit and advances passes; the frame is published after it;
- fast timing: the endpoint makes its own blanks when a command needs one, and the frame is
  published at once after such a blank, before the reply leaves, so a host that got the
  COMMIT reply finds the new picture in the video output; a tick makes a blank only when
  bank loads or passes wait to be shown, and publishes them (on a large frame, not at every
  tick of a long load: ``SHOW_SPACING``).

The device reads no more than it can answer (SPEC.md section 2.7).  Replies wait in an
output buffer of ``output_limit`` bytes (two of the largest frames) and leave with
non-blocking writes as fast as the host reads them; the endpoint runs commands only while
their replies fit (``Endpoint.receive(..., max_output=...)``) and keeps the rest of its
input.  The server reads the pty only while the endpoint holds less than ``input_limit``
input (one largest frame, plus the commands held for a blank), and never more than makes
up that amount.  So a host that sends without reading fills the pty and then blocks in its
own write: back-pressure through the line instead of memory in the device.  None of this
waits: the video clock keeps ticking while the host is not reading.

A frame is published only when it may have changed.  SIGINT and SIGTERM end the loop
within one frame period; the pty and the video segment are removed on the way out.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from types import FrameType
from typing import Any

from protocol.framing import max_encoded_size
from protocol.profile import Profile

from .core import Device
from .endpoint import HISTORY, MAX_HELD, Endpoint, Timing
from .pty_link import PtyLink, process_id
from .video import VideoWriter, segment_name
from .video_stream import VideoStream, parse_address

__all__ = [
    "Server",
    "run",
    "largest_frame",
    "output_limit",
    "input_limit",
    "held_bytes_limit",
]


#: Fast timing: a tick that shows bank loads in progress (a blank, the frame computed,
#: published and its CRC made) is followed by this many times its cost without one, so a
#: long load into a large frame spends at most a fifth of the device's time re-showing it.
SHOW_SPACING = 4.0


def largest_frame(profile: Profile) -> int:
    """Bytes on the wire of the largest frame, delimiters included."""
    return max_encoded_size(profile.max_payload) + 2


def output_limit(profile: Profile) -> int:
    """Reply bytes a server keeps for a host that reads slowly: two of the largest frames.
    Past it no command runs until the host has read some."""
    return 2 * largest_frame(profile)


def input_limit(profile: Profile) -> int:
    """The server reads the pty only while ``Endpoint.backlog`` is below this (one largest
    frame in bytes, plus the commands held for a blank), and never more than up to it."""
    return largest_frame(profile) + MAX_HELD


def held_bytes_limit(profile: Profile) -> int:
    """The most bytes of frames and replies a server for ``profile`` holds at once.

    Its input (``input_limit`` of complete frames, and one frame still arriving), the
    commands held for a blank (``MAX_HELD``), the output buffer (``output_limit`` plus the
    one reply that may pass it) and the endpoint's record of recent replies (``HISTORY``),
    each at most one largest frame.  The server's memory beyond its fixed state (banks,
    LUTs, frames, code) stays under this, whatever bytes arrive and whether or not the host
    reads: 8.7 MB for the default ``max_payload``.
    """
    return (2 + MAX_HELD + 3 + HISTORY) * largest_frame(profile)


class Server:
    """Owns the device, the endpoint, the pty and the video segment of one ``serve`` run."""

    def __init__(
        self,
        profile: Profile,
        timing: Timing = "fast",
        engine: str = "fast",
        video_stream: str | None = None,
    ) -> None:
        self.profile = profile
        self.timing: Timing = timing
        self.device = Device(profile, engine=engine)
        self.endpoint = Endpoint(self.device, timing)
        self.output_limit = output_limit(profile)
        self.input_limit = input_limit(profile)
        self._out: deque[memoryview] = deque()
        self._out_bytes = 0
        self._more = False  # the endpoint stopped at the output limit with work left
        self.pid = process_id()
        self.link: PtyLink | None = None
        self.video: VideoWriter | None = None
        self.stream: VideoStream | None = None
        try:
            self.link = PtyLink()
            self.video = VideoWriter(segment_name(self.pid), profile.max_width, profile.max_height)
            if video_stream is not None:
                self.stream = VideoStream(*parse_address(video_stream))
        except BaseException:
            self.close()
            raise
        self._published = -1  # the endpoint's ``picture`` last published
        self._crc_due = False  # a picture was published whose CRC was not made yet
        self._show_after = 0.0  # fast timing: no tick shows bank loads before this time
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
            **({"video_stream": self.stream.url} if self.stream is not None else {}),
        }

    # ----------------------------------------------------------------- the loop

    def serve(self, stopping: Callable[[], bool]) -> None:
        """Serve until ``stopping()`` is true (checked at least once a frame period)."""
        link, endpoint = self.link, self.endpoint
        assert link is not None
        period = 1.0 / self.profile.frame_rate
        self._publish()  # the reset picture, so a viewer has a frame from the start
        next_blank = time.monotonic() + period
        while not stopping():
            if self._more and self.room > 0:
                self._receive(b"")  # go on with the work the output limit stopped
            busy = self._more and self.room > 0  # more to do at once: do not sleep
            backlog = endpoint.backlog
            reading = self.room > 0 and backlog < self.input_limit
            timeout = 0.0 if busy else max(0.0, next_blank - time.monotonic())
            if not busy and reading and self._crc_due:
                # Idle with a new picture: make its CRC now (STATUS carries it, and a host
                # asks STATUS before its next update), unless a command is already waiting.
                readable, _ = link.poll(0.0, read=True, write=False)
                if not readable:
                    self._crc_due = False
                    started = time.monotonic()
                    try:
                        self.endpoint.frame_crc()
                    except Exception:  # a device bug: STATUS will report it, go on
                        pass
                    self._show_after += SHOW_SPACING * (time.monotonic() - started)
                    continue
            readable, writable = link.poll(timeout, read=reading, write=bool(self._out))
            if writable:
                self._write()
            if readable:
                data = link.read(self.input_limit - backlog)
                if data:
                    self._receive(data)
            now = time.monotonic()
            if now < next_blank:
                continue
            room = max(self.room, 0)
            picture = endpoint.picture
            if self.timing == "fast" and now < self._show_after:
                out = endpoint.receive(b"", max_output=room)  # bank loads wait to be shown
                self._publish()
            else:
                out = endpoint.tick(max_output=room)
                self._publish()
                if endpoint.picture != picture:  # what showing them cost spaces the next
                    done = time.monotonic()
                    self._show_after = done + SHOW_SPACING * (done - now)
            self._more = bool(endpoint.backlog) and len(out) >= room
            self._queue(out)
            next_blank += period
            if next_blank <= now:  # fell behind (a long command): skip, do not burst
                next_blank = now + period

    @property
    def room(self) -> int:
        """Reply bytes the output buffer may still take."""
        return self.output_limit - self._out_bytes

    def _receive(self, data: bytes) -> None:
        """Run the endpoint on ``data`` (or on what it kept) while the replies fit."""
        endpoint = self.endpoint
        blanks = endpoint.vblanks
        room = self.room
        out = endpoint.receive(data, max_output=room)
        # it stopped at the limit, not for want of a frame or a blank: go on when there is room
        self._more = bool(endpoint.backlog) and len(out) >= room
        if endpoint.vblanks != blanks:  # fast timing: a commit or pass showed
            self._publish()
        self._queue(out)

    def _publish(self) -> None:
        """Copy the displayed frame into the video output if it may have changed."""
        endpoint = self.endpoint
        if endpoint.picture == self._published or self.video is None:
            return
        self._published = endpoint.picture
        self._crc_due = True
        try:
            frame = endpoint.frame_rgbx()  # the device's RGBX buffer: one copy to publish
        except Exception as exc:  # a device bug: the link reports it as INTERNAL, go on
            self.log(f"devicesim: internal error computing the video frame: {exc!r}")
            return
        self.video.publish(endpoint.frame_number, frame)
        if self.stream is not None:
            self.stream.publish(endpoint.frame_number, frame)

    def _queue(self, out: bytes) -> None:
        """Keep ``out`` for the host and send what the line takes now."""
        errors = self.endpoint.internal_errors
        while errors:
            self.log(f"devicesim: internal error: {errors.popleft()}")
        if out:
            self._out.append(memoryview(out))
            self._out_bytes += len(out)
            self._write()

    def _write(self) -> None:
        """Send queued replies until the line's buffer is full (never blocks)."""
        link, out = self.link, self._out
        assert link is not None
        while out:
            head = out[0]
            sent = link.write_some(head)
            self._out_bytes -= sent
            if sent < len(head):
                if sent:
                    out[0] = head[sent:]
                return
            out.popleft()

    # ----------------------------------------------------------------- shutdown

    def close(self) -> None:
        """Remove the video segment, close the pty, stop the device's workers."""
        if self.video is not None:
            self.video.close(unlink=True)
            self.video = None
        if self.stream is not None:
            self.stream.close()
            self.stream = None
        if self.link is not None:
            self.link.close()
            self.link = None
        self.device.close()


def run(
    profile: Profile, timing: Timing, engine: str = "fast", video_stream: str | None = None
) -> int:
    """``devicesim serve``: print the start-up JSON line, serve until SIGINT/SIGTERM."""
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    server = Server(profile, timing, engine, video_stream)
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
