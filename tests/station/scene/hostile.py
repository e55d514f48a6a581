"""Hand-made archives for the loader tests: members whose declared sizes are chosen freely.

``zip_archive`` writes a zip with members given as raw deflate streams, so a test can make
an honest 1 GiB member (a deflate block of zeros repeated: 16 MiB of zeros compress to
about 70 kB at level 1, and blocks ended by a full flush can be concatenated) or one whose
directory entry lies about its size, without ever holding 1 GiB in memory.
"""

from __future__ import annotations

import io
import struct
import tracemalloc
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ZEROS_CHUNK = 1 << 24
SMALL_PEAK = 32 << 20  # bytes: what refusing a hostile file may allocate at most
_FINAL = zlib.compressobj(1, zlib.DEFLATED, -15).flush()  # an empty final block


@dataclass(frozen=True)
class Member:
    """A zip member: its raw deflate stream, CRC-32 and the uncompressed size it declares."""

    name: str
    raw: bytes
    crc: int
    size: int


def _flushed(data: bytes) -> bytes:
    c = zlib.compressobj(1, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush(zlib.Z_FULL_FLUSH)


def deflated(name: str, data: bytes, *, declared_size: int | None = None) -> Member:
    """``data`` compressed whole; ``declared_size`` overrides the size the directory states."""
    return Member(
        name,
        _flushed(data) + _FINAL,
        zlib.crc32(data),
        len(data) if declared_size is None else declared_size,
    )


def npy_header(shape: tuple[int, ...], descr: str) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def npy_member(name: str, array: np.ndarray) -> Member:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=False)
    return deflated(name, buf.getvalue())


def zeros_member(name: str, shape: tuple[int, ...], descr: str = "|u1") -> Member:
    """An honest ``.npy`` member of zeros with ``shape``, of any size (a multiple of 16 MiB
    of data), compressed to about 1/230 of it."""
    header = npy_header(shape, descr)
    nbytes = int(np.prod(shape)) * np.dtype(descr).itemsize
    assert nbytes % ZEROS_CHUNK == 0
    zeros = bytes(ZEROS_CHUNK)
    chunk = _flushed(zeros)
    crc = zlib.crc32(header)
    for _ in range(nbytes // ZEROS_CHUNK):
        crc = zlib.crc32(zeros, crc)
    raw = _flushed(header) + chunk * (nbytes // ZEROS_CHUNK) + _FINAL
    return Member(name, raw, crc, len(header) + nbytes)


def zip_archive(path: Path, members: list[Member]) -> Path:
    """Write ``members`` (deflated) as a zip file at ``path``."""
    local = bytearray()
    central = bytearray()
    for m in members:
        name = m.name.encode()
        offset = len(local)
        local += (
            struct.pack(
                "<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, m.crc, len(m.raw), m.size, len(name), 0
            )
            + name
            + m.raw
        )
        central += (
            struct.pack(
                "<IHHHHHHIIIHHHHHII",
                0x02014B50,
                20,
                20,
                0,
                8,
                0,
                0,
                m.crc,
                len(m.raw),
                m.size,
                len(name),
                0,
                0,
                0,
                0,
                0,
                offset,
            )
            + name
        )
    end = struct.pack(
        "<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(local), 0
    )
    path.write_bytes(bytes(local + central + end))
    return path


def peak_of(fn: Callable[[], object]) -> tuple[BaseException | None, int]:
    """Run ``fn``; the exception it raised (if any) and the peak of traced allocations
    (NumPy reports its array buffers to ``tracemalloc``)."""
    tracemalloc.start()
    try:
        fn()
    except BaseException as exc:  # noqa: BLE001 - handed back to the test
        return exc, tracemalloc.get_traced_memory()[1]
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return None, peak
