"""CRC-32 of frames and banks: the IEEE 802.3 polynomial, as computed by ``zlib.crc32``.

One definition for both ends, so "the CRC" in SPEC.md means exactly one function.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

__all__ = ["crc32", "crc32_parts"]


def crc32(data: bytes | bytearray | memoryview, value: int = 0) -> int:
    """CRC-32 (IEEE, reflected, initial and final XOR 0xFFFFFFFF) of ``data``.

    ``value`` continues a CRC over earlier bytes, so a long buffer can be checked in parts.
    """
    return zlib.crc32(data, value)


def crc32_parts(parts: Iterable[bytes | bytearray | memoryview]) -> int:
    """CRC-32 of the concatenation of ``parts`` without concatenating them."""
    value = 0
    for part in parts:
        value = zlib.crc32(part, value)
    return value
