"""The video output: the displayed frame in shared memory, like the monitor cable.

A viewer (the console's monitor) attaches by name and copies the latest frame whenever it
likes, with no call into the device and no lock, and can never see a torn frame.  The
layout below is the contract (also SPEC.md section 4); the station's reader re-states it
without importing this package.

Layout (all integers little-endian; offsets in bytes)::

    offset size  field
    0      4     magic        b"GMRV"
    4      4     version      u32, 2
    8      8     sequence     u64 seqlock counter: odd while the header is being updated
    16     8     frame        u64 device frame number of the published frame
    24     4     width        u32 pixels
    28     4     height       u32 pixels
    32     4     channels     u32, 4 (R, G, B, X interleaved; X = 0)
    36     4     slot         u32 slot holding the published frame (0 or 1)
    40     8     capacity     u64 bytes of one slot (max_width * max_height * 4)
    48     8     publishes    u64 frames published so far
    56     8     reserved     zero
    64     C     slot 0       C = capacity
    64+C   C     slot 1

A frame of ``width * height * 4`` bytes (row-major, row 0 at the top, RGBX interleaved: byte
``4 * (y * width + x) + channel``, channel 3 always zero) occupies the start of its slot.
Four bytes a pixel is how the device keeps its frame (like an XRGB8888 framebuffer), so
publishing is one copy of the device's buffer, and a reader's ``rgbx[..., :3]`` is the RGB
frame READ_FRAME returns.  (Version 1 carried packed RGB, 3 bytes a pixel.)

Writer (one process): copy the new frame into the slot that is *not* published; then
``sequence += 1`` (odd), write frame, width, height, channels, slot and publishes;
``sequence += 1`` (even).  Every write into a slot is preceded by at least one completed
header update since that slot stopped being published.

Reader: read ``sequence`` (s1; if odd, retry), read the header, copy the frame from its
slot, read ``sequence`` again (s2).  The copy is whole iff ``s1 == s2``: the writer only
ever writes into the slot a reader is copying after a flip, and a flip changes the
sequence.  Otherwise retry.  A reader that finds the same ``sequence`` as last time has
nothing new.  (The argument relies on loads and stores not being reordered across the
sequence reads, which holds on x86-64; on weakly ordered CPUs a rare torn copy is
possible, as with any lock-free scheme written without fences.)

Segment names are ``gmrv_<pid>_<token>``: the pid is the owning server's, so a segment
left behind by a server that died can be recognised as orphaned.
"""

from __future__ import annotations

import secrets
import struct
from multiprocessing import shared_memory

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAGIC", "VERSION", "HEADER_SIZE", "NAME_PREFIX", "VideoWriter", "segment_name",
]

MAGIC = b"GMRV"
VERSION = 2
HEADER_SIZE = 64
NAME_PREFIX = "gmrv_"
CHANNELS = 4  #: R, G, B, X (X = 0)

_SEQ = struct.Struct("<Q")  # at offset 8
_SEQ_OFFSET = 8
#: frame, width, height, channels, slot, capacity, publishes - from offset 16
_BODY = struct.Struct("<QIIIIQQ")
_BODY_OFFSET = 16
_PREAMBLE = struct.Struct("<4sI")


def segment_name(pid: int) -> str:
    """A fresh segment name for the server with process id ``pid``."""
    return f"{NAME_PREFIX}{pid}_{secrets.token_hex(4)}"


class VideoWriter:
    """The single writer of a video segment (the device server).

    Parameters
    ----------
    name
        Segment name (see ``segment_name``); created exclusively, so it must not exist.
    max_width, max_height
        The largest frame the device can be configured for; each slot holds one.
    """

    def __init__(self, name: str, max_width: int, max_height: int) -> None:
        if max_width < 1 or max_height < 1:
            raise ValueError("video size must be positive")
        self.capacity = max_width * max_height * CHANNELS
        self._shm: shared_memory.SharedMemory | None = shared_memory.SharedMemory(
            name=name, create=True, size=HEADER_SIZE + 2 * self.capacity
        )
        self.name = name
        self._seq = 0
        self._slot = 1  # nothing published: the first frame goes to slot 0
        self._publishes = 0
        buf = self._buf
        _PREAMBLE.pack_into(buf, 0, MAGIC, VERSION)
        _SEQ.pack_into(buf, _SEQ_OFFSET, 0)
        _BODY.pack_into(buf, _BODY_OFFSET, 0, 0, 0, CHANNELS, self._slot, self.capacity, 0)

    @property
    def _buf(self) -> memoryview:
        if self._shm is None:
            raise ValueError("video segment is closed")
        buf = self._shm.buf
        assert buf is not None
        return buf

    @property
    def publishes(self) -> int:
        """Frames published so far."""
        return self._publishes

    def publish(self, frame_number: int, frame: NDArray[np.uint8]) -> None:
        """Make ``frame`` the published frame, without tearing any reader.

        ``frame`` is (H, W, 4) uint8 RGBX with X = 0 (the device's ``frame_rgbx``, copied as
        it is: one memcpy), or (H, W, 3) RGB, which is written with X = 0.
        """
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] not in (3, CHANNELS):
            raise ValueError(
                f"frame must be (H, W, 4) or (H, W, 3) uint8, got {frame.shape} {frame.dtype}"
            )
        height, width = int(frame.shape[0]), int(frame.shape[1])
        size = width * height * CHANNELS
        if size > self.capacity:
            raise ValueError(f"frame {width}x{height} exceeds the video capacity")
        buf = self._buf
        slot = 1 - self._slot
        start = HEADER_SIZE + slot * self.capacity
        target = np.frombuffer(buf, dtype=np.uint8, count=size, offset=start)
        target = target.reshape(height, width, CHANNELS)
        if frame.shape[2] == CHANNELS:
            np.copyto(target, frame)
        else:
            np.copyto(target[..., :3], frame)
            target[..., 3] = 0
        del target  # release the export so that close() can unmap
        self._publishes += 1
        self._seq += 1  # odd: header being updated
        _SEQ.pack_into(buf, _SEQ_OFFSET, self._seq)
        _BODY.pack_into(
            buf, _BODY_OFFSET, frame_number, width, height, CHANNELS, slot, self.capacity,
            self._publishes,
        )
        self._seq += 1  # even: consistent again
        _SEQ.pack_into(buf, _SEQ_OFFSET, self._seq)
        self._slot = slot

    def close(self, unlink: bool = True) -> None:
        """Unmap the segment and (by default) remove its name; readers keep their mapping."""
        shm, self._shm = self._shm, None
        if shm is None:
            return
        shm.close()
        if unlink:
            shm.unlink()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
