"""The video stream (SPEC.md section 4.4): the monitor cable of a device reached remotely.

Shared memory (section 4.1) only reaches viewers on the device's own machine; a device
behind ``socket://`` or ``rfc2217://`` needs its picture to travel too, and not as a
786 KB READ_FRAME per frame over the command line.  The stream is a second byte stream
(a TCP connection): a greeting, then one record per published frame, compressed, the
first one of a connection and every change of frame size a *key* record (the RGB bytes),
the others *delta* records (the RGB bytes XOR the previous frame's, mostly zeros when
little changed).  Every record carries the frame's CRC-32, the same as STATUS
``frame_crc``, so a viewer knows it decoded the device's picture exactly.

Sans-I/O, standard library only: ``StreamEncoder`` makes the bytes for a writer,
``StreamDecoder`` is fed bytes and gives frames.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

__all__ = [
    "GREETING",
    "RECORD",
    "KEY",
    "DELTA",
    "StreamFrame",
    "StreamEncoder",
    "StreamDecoder",
    "StreamError",
]

GREETING = b"GMRS\x01\x00\x00\x00"  #: magic ``GMRS`` and version 1 (u32 LE)
#: frame u64, width u32, height u32, kind u8, 3 reserved, crc32 u32, body length u32
RECORD = struct.Struct("<QIIB3xII")
KEY, DELTA = 0, 1
MAX_SIDE = 1 << 16
LEVEL = 1  #: zlib level: the stream must keep up with the video rate


class StreamError(ValueError):
    """The bytes are not a video stream (bad greeting, record or compressed body)."""


@dataclass(frozen=True)
class StreamFrame:
    """One decoded frame: ``rgb`` is ``width * height * 3`` bytes, row-major RGB."""

    frame: int
    width: int
    height: int
    rgb: bytes
    crc: int


def _xor(a: bytes, b: bytes) -> bytes:
    n = len(a)
    return (int.from_bytes(a, "little") ^ int.from_bytes(b, "little")).to_bytes(n, "little")


class StreamEncoder:
    """Records for one connection (the first is a key record)."""

    def __init__(self) -> None:
        self._previous: tuple[int, int, bytes] | None = None

    def greeting(self) -> bytes:
        return GREETING

    def record(self, frame: int, width: int, height: int, rgb: bytes) -> bytes:
        """The record of frame ``frame`` (``rgb``: ``width * height * 3`` bytes)."""
        if len(rgb) != width * height * 3:
            raise ValueError(f"{len(rgb)} bytes are not a {width}x{height} RGB frame")
        prev = self._previous
        if prev is not None and prev[:2] == (width, height):
            kind, raw = DELTA, _xor(rgb, prev[2])
        else:
            kind, raw = KEY, rgb
        body = zlib.compress(raw, LEVEL)
        self._previous = (width, height, bytes(rgb))
        return RECORD.pack(frame, width, height, kind, zlib.crc32(rgb), len(body)) + body


class StreamDecoder:
    """Feed bytes with ``feed``; ``next_frame`` gives each whole frame or ``None``."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._greeted = False
        self._previous: StreamFrame | None = None

    def feed(self, data: bytes) -> None:
        self._buf += data

    def next_frame(self) -> StreamFrame | None:
        buf = self._buf
        if not self._greeted:
            if len(buf) < len(GREETING):
                return None
            if bytes(buf[: len(GREETING)]) != GREETING:
                raise StreamError("not a version-1 video stream (bad greeting)")
            del buf[: len(GREETING)]
            self._greeted = True
        if len(buf) < RECORD.size:
            return None
        frame, width, height, kind, crc, length = RECORD.unpack_from(buf)
        if kind not in (KEY, DELTA) or not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
            raise StreamError(f"bad record header (kind {kind}, {width}x{height})")
        if len(buf) < RECORD.size + length:
            return None
        body = bytes(buf[RECORD.size : RECORD.size + length])
        del buf[: RECORD.size + length]
        try:
            raw = zlib.decompress(body)
        except zlib.error as exc:
            raise StreamError(f"damaged record body: {exc}") from None
        if len(raw) != width * height * 3:
            raise StreamError(f"record of {len(raw)} bytes for a {width}x{height} frame")
        prev = self._previous
        if kind == DELTA:
            if prev is None or (prev.width, prev.height) != (width, height):
                raise StreamError("a delta record without a key frame of its size")
            raw = _xor(raw, prev.rgb)
        if zlib.crc32(raw) != crc:
            raise StreamError(f"frame {frame}: CRC mismatch after decoding")
        self._previous = StreamFrame(frame, width, height, raw, crc)
        return self._previous
