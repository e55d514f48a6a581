"""The video output's shared-memory layout (SPEC.md section 4), defined once for both ends.

The device server writes its displayed frame into a named segment and any number of
viewers copy it out, with no call into the device and no lock.  Writer and reader are
different programs that share only the protocol, so the layout lives here, next to the
wire format, and needs nothing but ``struct``.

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
    48     8     publishes    u64 frames published so far (0: no frame yet)
    56     8     reserved     zero
    64     C     slot 0       C = capacity
    64+C   C     slot 1

The published frame is the first ``width * height * 4`` bytes of its slot, row-major, row 0
at the top, byte ``4 * (y * width + x) + channel``, channel 3 (X) always zero.

Seqlock.  Writer: copy the frame into the slot that is *not* published, ``sequence += 1``
(odd), write the header fields (``write_header``), ``sequence += 1`` (even).  Reader: read
``sequence`` (s1; odd: retry), read the header, check it with ``frame_span``, copy the
frame, read ``sequence`` again (s2): the copy is whole iff ``s1 == s2``.  The writer only
writes into the slot a reader may be copying after a flip, and a flip changes the
sequence.  (This relies on loads and stores not being reordered across the sequence
accesses, which holds on x86-64.)
"""

from __future__ import annotations

import struct

__all__ = [
    "MAGIC",
    "VERSION",
    "HEADER_SIZE",
    "CHANNELS",
    "NAME_PREFIX",
    "SEQUENCE_OFFSET",
    "BODY_OFFSET",
    "PREAMBLE",
    "SEQUENCE",
    "BODY",
    "HEADER_FIELDS",
    "Header",
    "segment_size",
    "slot_offset",
    "frame_size",
    "write_preamble",
    "read_preamble",
    "read_sequence",
    "write_sequence",
    "read_header",
    "write_header",
    "frame_span",
]

MAGIC = b"GMRV"
VERSION = 2
HEADER_SIZE = 64  #: bytes before slot 0
CHANNELS = 4  #: bytes a pixel in a slot: R, G, B, X (X = 0)
NAME_PREFIX = "gmrv_"  #: segment names are ``gmrv_<pid>_<token>``, pid of the server

PREAMBLE = struct.Struct("<4sI")  #: magic, version, at offset 0
SEQUENCE_OFFSET = 8
SEQUENCE = struct.Struct("<Q")  #: the seqlock counter, at ``SEQUENCE_OFFSET``
BODY_OFFSET = 16
BODY = struct.Struct("<QIIIIQQ")  #: the fields of ``HEADER_FIELDS``, at ``BODY_OFFSET``
HEADER_FIELDS = ("frame", "width", "height", "channels", "slot", "capacity", "publishes")

#: The header after the sequence, in ``HEADER_FIELDS`` order (what ``BODY`` unpacks to).
Header = tuple[int, int, int, int, int, int, int]

_Buffer = bytearray | memoryview


def segment_size(capacity: int) -> int:
    """Bytes of a segment whose slots hold ``capacity`` bytes each."""
    return HEADER_SIZE + 2 * capacity


def slot_offset(slot: int, capacity: int) -> int:
    """Where slot 0 or 1 starts."""
    return HEADER_SIZE + slot * capacity


def frame_size(width: int, height: int) -> int:
    """Bytes of a ``width`` x ``height`` frame in a slot."""
    return width * height * CHANNELS


def write_preamble(buf: _Buffer) -> None:
    """Writer, once at creation: magic and version."""
    PREAMBLE.pack_into(buf, 0, MAGIC, VERSION)


def read_preamble(buf: bytes | _Buffer) -> tuple[bytes, int]:
    """``(magic, version)``: a reader checks them against ``MAGIC`` and ``VERSION``."""
    magic, version = PREAMBLE.unpack_from(buf, 0)
    return bytes(magic), int(version)


def read_sequence(buf: bytes | _Buffer) -> int:
    """The seqlock counter (odd: the writer is updating the header)."""
    value: int = SEQUENCE.unpack_from(buf, SEQUENCE_OFFSET)[0]
    return value


def write_sequence(buf: _Buffer, value: int) -> None:
    SEQUENCE.pack_into(buf, SEQUENCE_OFFSET, value)


def read_header(buf: bytes | _Buffer) -> Header:
    """The fields after the sequence, in ``HEADER_FIELDS`` order."""
    frame, width, height, channels, slot, capacity, publishes = BODY.unpack_from(buf, BODY_OFFSET)
    return frame, width, height, channels, slot, capacity, publishes


def write_header(buf: _Buffer, header: Header) -> None:
    """Writer, between the two sequence increments."""
    BODY.pack_into(buf, BODY_OFFSET, *header)


def frame_span(header: Header, segment: int) -> tuple[int, int] | None:
    """``(offset, size)`` of the published frame in a segment of ``segment`` bytes, or
    ``None`` when the header cannot describe one (read mid-update, or not a frame)."""
    _, width, height, channels, slot, capacity, _ = header
    size = frame_size(width, height)
    if channels != CHANNELS or slot > 1 or size > capacity or segment_size(capacity) > segment:
        return None
    return slot_offset(slot, capacity), size
