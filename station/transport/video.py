"""The monitor's side of the video output: read the device's frame from shared memory.

The device server publishes its displayed frame into a named shared-memory segment whose
layout is specified in ``protocol/SPEC.md`` section 4 (a seqlock header and two slots of
RGBX frames, 4 bytes a pixel, X = 0).  This reader re-states that layout instead of
importing the simulator, because the station and the device are independent programs that
share only the protocol's documents.  It hands out the RGB part, ``rgbx[..., :3]``.
A reader never sees a torn frame: it copies, then checks that the header's sequence did not
move while it copied, and retries if it did.
"""

from __future__ import annotations

import importlib
import mmap
import os
import struct
import time

import numpy as np
from numpy.typing import NDArray

from station.errors import LinkError

__all__ = ["VideoReader", "VideoError"]

MAGIC = b"GMRV"
VERSION = 2
HEADER_SIZE = 64
CHANNELS = 4  #: bytes a pixel in a slot: R, G, B, X (X = 0)
_PREAMBLE = struct.Struct("<4sI")  # magic, version at 0
_SEQ = struct.Struct("<Q")  # sequence at 8
_BODY = struct.Struct("<QIIIIQQ")  # frame, width, height, channels, slot, capacity, publishes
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
        self.name = name
        self._last_seq: int | None = None
        buf = self._buf
        magic, version = _PREAMBLE.unpack_from(buf, 0)
        if magic != MAGIC or version != VERSION:
            self.close()
            raise VideoError(f"{name!r} is not a version-{VERSION} video output")

    @property
    def _buf(self) -> mmap.mmap:
        if self._map is None:
            raise VideoError("video reader is closed")
        return self._map

    def sequence(self) -> int:
        """The header's sequence counter: it changes whenever a new frame is published."""
        value: int = _SEQ.unpack_from(self._buf, 8)[0]
        return value

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame as ``(frame_number, rgb)``, or ``None`` if nothing new was
        published since the last call (or nothing yet).

        ``rgb`` is (H, W, 3) uint8, a view of this reader's own copy of the RGBX frame
        (``rgbx[..., :3]``, so not C-contiguous: ``np.ascontiguousarray`` it where packed RGB
        bytes are needed).
        """
        return self._read(only_new=True)

    def latest(self) -> tuple[int, NDArray[np.uint8]] | None:
        """The newest frame even if already read; ``None`` only before the first frame."""
        return self._read(only_new=False)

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

    def _attempt(self, buf: mmap.mmap, only_new: bool) -> object:
        """One seqlock read: the frame, ``None`` (nothing new) or ``_RETRY``."""
        s1 = _SEQ.unpack_from(buf, 8)[0]
        if s1 & 1:
            return _RETRY  # the writer is updating the header
        if only_new and s1 == self._last_seq:
            return None
        frame, width, height, channels, slot, capacity, publishes = _BODY.unpack_from(buf, 16)
        if publishes == 0:
            return None
        size = width * height * CHANNELS
        if (channels != CHANNELS or slot > 1 or size > capacity
                or HEADER_SIZE + 2 * capacity > len(buf)):
            return _RETRY  # read while inconsistent
        start = HEADER_SIZE + slot * capacity
        rgbx = np.frombuffer(buf, dtype=np.uint8, count=size, offset=start).copy()
        if _SEQ.unpack_from(buf, 8)[0] != s1:
            return _RETRY  # a new frame was published while we copied: maybe torn
        self._last_seq = s1
        return int(frame), rgbx.reshape(height, width, CHANNELS)[..., :3]

    def close(self) -> None:
        """Unmap the segment (the device still owns and removes it)."""
        view, self._map = self._map, None
        if view is not None:
            view.close()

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
