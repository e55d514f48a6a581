"""The video output: the displayed frame in shared memory, like the monitor cable.

A viewer (the console's monitor) attaches by name and copies the latest frame whenever it
likes, with no call into the device and no lock, and can never see a torn frame.  The
layout and the seqlock rules are the contract of SPEC.md section 4, defined once in
``protocol.video_layout`` for this writer and the station's reader.

Four bytes a pixel is how the device keeps its frame (like an XRGB8888 framebuffer), so
publishing is one copy of the device's buffer, and a reader's ``rgbx[..., :3]`` is the RGB
frame READ_FRAME returns.  Every write into a slot is preceded by at least one completed
header update since that slot stopped being published.

Segment names are ``gmrv_<pid>_<token>``: the pid is the owning server's, so a segment
left behind by a server that died can be recognised as orphaned.
"""

from __future__ import annotations

import secrets
from multiprocessing import shared_memory

import numpy as np
from numpy.typing import NDArray

from protocol import video_layout as layout
from protocol.video_layout import CHANNELS, NAME_PREFIX

__all__ = ["VideoWriter", "segment_name"]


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
        self.capacity = layout.frame_size(max_width, max_height)
        self._shm: shared_memory.SharedMemory | None = shared_memory.SharedMemory(
            name=name, create=True, size=layout.segment_size(self.capacity)
        )
        self.name = name
        self._seq = 0
        self._slot = 1  # nothing published: the first frame goes to slot 0
        self._publishes = 0
        buf = self._buf
        layout.write_preamble(buf)
        layout.write_sequence(buf, 0)
        layout.write_header(buf, (0, 0, 0, CHANNELS, self._slot, self.capacity, 0))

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
        size = layout.frame_size(width, height)
        if size > self.capacity:
            raise ValueError(f"frame {width}x{height} exceeds the video capacity")
        buf = self._buf
        slot = 1 - self._slot
        start = layout.slot_offset(slot, self.capacity)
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
        layout.write_sequence(buf, self._seq)
        layout.write_header(
            buf, (frame_number, width, height, CHANNELS, slot, self.capacity, self._publishes)
        )
        self._seq += 1  # even: consistent again
        layout.write_sequence(buf, self._seq)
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
