"""The monitor's side of the video output: read the device's frame from shared memory.

The device server publishes its displayed frame into a named shared-memory segment whose
layout is specified in ``protocol/SPEC.md`` section 4 (a seqlock header and two slots of
RGBX frames, 4 bytes a pixel, X = 0) and defined in ``protocol.video_layout``, which the
device's writer uses too: the station and the device are independent programs that share
only the protocol.  This reader hands out the RGB part, ``rgbx[..., :3]``.
A reader never sees a torn frame: it copies, then checks that the header's sequence did not
move while it copied, and retries if it did.
"""

from __future__ import annotations

import importlib
import mmap
import os
import time

import numpy as np
from numpy.typing import NDArray

from protocol import video_layout as layout
from protocol.video_layout import CHANNELS, HEADER_SIZE, MAGIC, VERSION
from station.errors import LinkError

__all__ = ["VideoReader", "VideoError"]

_SETTLE_S = 2.0  #: longest wait for a consistent read before giving up
_RETRY = object()


class VideoError(LinkError):
    """The video segment is missing, not a device's video output, or closed."""


def _map(name: str) -> mmap.mmap:
    """Map an existing segment read-only, without the resource tracker.

    ``multiprocessing.shared_memory.SharedMemory(name)`` would, up to Python 3.12, register
    the segment with the resource tracker as if this reader owned it: at exit the tracker
    unlinks the device's segment and warns about a "leaked" block (CPython gh-82300; 3.13
    added ``track=False``).  Unregistering right after attaching, the usual workaround,
    corrupts the tracker's bookkeeping when writer and reader share a tracker (the same
    process, as in tests), because its cache is one set per tracker.  So the reader opens
    the POSIX segment itself and maps it read-only: it cannot disturb the writer, and there
    is nothing to track.
    """
    try:
        posixshmem = importlib.import_module("_posixshmem")  # what SharedMemory itself uses
    except ImportError:  # pragma: no cover - not a POSIX system
        raise VideoError("the video output needs POSIX shared memory") from None
    try:
        fd: int = posixshmem.shm_open("/" + name, os.O_RDONLY, mode=0o600)
    except FileNotFoundError:
        raise VideoError(f"no video output named {name!r}") from None
    try:
        size = os.fstat(fd).st_size
        if size < HEADER_SIZE:
            raise VideoError(f"{name!r} is too small to be a video output")
        return mmap.mmap(fd, size, access=mmap.ACCESS_READ)
    finally:
        os.close(fd)


def _rgb(got: tuple[int, NDArray[np.uint8]] | None) -> tuple[int, NDArray[np.uint8]] | None:
    """The RGB view ``rgbx[..., :3]`` of a read frame."""
    return None if got is None else (got[0], got[1][..., :3])


class VideoReader:
    """Reads frames that a device server publishes into shared memory ``name``.

    Parameters
    ----------
    name
        The segment name the device reported (``"video"`` in its start-up line).

    Examples
    --------
    >>> with VideoReader(device.video) as video:  # doctest: +SKIP
    ...     got = video.read()
    ...     if got is not None:
    ...         frame_number, rgb = got
    """

    def __init__(self, name: str) -> None:
        self._map: mmap.mmap | None = _map(name)
        self._view: memoryview | None = memoryview(self._map)
        self.name = name
        self._last_seq: int | None = None
        magic, version = layout.read_preamble(self._buf)
        if magic != MAGIC or version != VERSION:
            self.close()
            raise VideoError(f"{name!r} is not a version-{VERSION} video output")

    @property
    def _buf(self) -> memoryview:
        if self._view is None:
            raise VideoError("video reader is closed")
        return self._view

    def sequence(self) -> int:
        """The header's sequence counter: it changes whenever a new frame is published."""
        return layout.read_sequence(self._buf)

    def frame_number(self) -> int | None:
        """The number of the newest published frame, from the header alone (no copy of the
        frame: cheap enough to poll); ``None`` before the first frame."""
        buf = self._buf
        deadline = time.monotonic() + _SETTLE_S
        while True:
            s1 = layout.read_sequence(buf)
            if not s1 & 1:
                frame, *_, publishes = layout.read_header(buf)
                if layout.read_sequence(buf) == s1:
                    return int(frame) if publishes else None
            if time.monotonic() > deadline:
                raise VideoError("the video header never settled (is the writer stuck?)")
            time.sleep(0)

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame as ``(frame_number, rgb)``, or ``None`` if nothing new was
        published since the last call (or nothing yet).

        ``rgb`` is (H, W, 3) uint8, a view of this reader's own copy of the RGBX frame
        (``rgbx[..., :3]``, so not C-contiguous: ``np.ascontiguousarray`` it where packed RGB
        bytes are needed).
        """
        return _rgb(self._read(only_new=True))

    def read_rgbx(self) -> tuple[int, NDArray[np.uint8]] | None:
        """Like ``read``, but the whole (H, W, 4) RGBX copy (X = 0): what a QImage lies over."""
        return self._read(only_new=True)

    def latest(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame even if already read; ``None`` only before the first frame."""
        return _rgb(self._read(only_new=False))

    def _read(self, only_new: bool) -> tuple[int, NDArray[np.uint8]] | None:
        buf = self._buf
        tries = 0
        deadline = 0.0
        while True:
            got = self._attempt(buf, only_new)
            if got is not _RETRY:
                return got  # type: ignore[return-value]
            # The writer is mid-update or published during the copy.  It may be a thread
            # of this process waiting for the GIL, or a process the OS put aside, so yield
            # instead of spinning, and give up only after a generous time.
            tries += 1
            if tries == 1:
                deadline = time.monotonic() + _SETTLE_S
            elif time.monotonic() > deadline:
                raise VideoError("the video header never settled (is the writer stuck?)")
            time.sleep(0 if tries < 50 else 1e-4)

    def _attempt(self, buf: memoryview, only_new: bool) -> object:
        """One seqlock read: the frame, ``None`` (nothing new) or ``_RETRY``."""
        s1 = layout.read_sequence(buf)
        if s1 & 1:
            return _RETRY  # the writer is updating the header
        if only_new and s1 == self._last_seq:
            return None
        header = layout.read_header(buf)
        frame, width, height, _, _, _, publishes = header
        if publishes == 0:
            return None
        span = layout.frame_span(header, len(buf))
        if span is None:
            return _RETRY  # read while inconsistent
        start, size = span
        rgbx = np.frombuffer(buf, dtype=np.uint8, count=size, offset=start).copy()
        if layout.read_sequence(buf) != s1:
            return _RETRY  # a new frame was published while we copied: maybe torn
        self._last_seq = s1
        return int(frame), rgbx.reshape(height, width, CHANNELS)

    def close(self) -> None:
        """Unmap the segment (the device still owns and removes it)."""
        view, self._view = self._view, None
        if view is not None:
            view.release()
        mapped, self._map = self._map, None
        if mapped is not None:
            mapped.close()

    @property
    def closed(self) -> bool:
        return self._map is None

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_map", None) is not None:
            self.close()
