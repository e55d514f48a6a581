"""Frames and tables to and from files: PNG (lossless, for people) and ``.npy`` (for programs).

PNG goes through Pillow, which matplotlib already requires; the pixel bytes are written and
read unchanged, so a snapshot's CRC-32 equals the device's frame CRC.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
from PIL import Image

from station.files.arrays import read_npy
from station.files.atomic import atomic_write

__all__ = ["save_image", "load_image", "load_table", "frame_crc"]

MAX_IMAGE_BYTES = 1 << 30  # a .npy image larger than this is refused before it is read
MAX_TABLE_BYTES = 1 << 24


def frame_crc(frame: np.ndarray) -> int:
    """CRC-32 of a frame's bytes, row-major RGB interleaved (the device's ``frame_crc``)."""
    return zlib.crc32(np.ascontiguousarray(frame, dtype=np.uint8).tobytes()) & 0xFFFFFFFF


def save_image(path: str | Path, image: np.ndarray) -> Path:
    """Write an (H, W) or (H, W, 3) uint8 image as ``.png`` or ``.npy`` (by the suffix).

    The file is written whole or not at all (:func:`station.files.atomic.atomic_write`).
    """
    path = Path(path)
    image = np.ascontiguousarray(image, dtype=np.uint8)
    with atomic_write(path) as f:
        if path.suffix.lower() == ".npy":
            np.save(f, image)
        else:
            Image.fromarray(image).save(f, format="PNG")
    return path


def load_image(path: str | Path) -> np.ndarray:
    """An image file as uint8: ``.npy`` as stored, PNG/others through Pillow."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        data = read_npy(path, max_bytes=MAX_IMAGE_BYTES)
        if data.dtype != np.uint8:
            if data.size and (data.min() < 0 or data.max() > 255):
                raise ValueError(f"{path}: values outside 0..255")
            data = data.astype(np.uint8)
        return data
    with Image.open(path) as img:
        image: np.ndarray = np.asarray(img)
    return image


def load_table(path: str | Path) -> np.ndarray:
    """LUT values from ``.npy`` or text (integers separated by blanks or commas, ``#`` comments)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        data = read_npy(path, max_bytes=MAX_TABLE_BYTES)
        return np.asarray(data).reshape(-1).astype(np.int64)
    numbers: list[int] = []
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].replace(",", " ")
        try:
            numbers.extend(int(tok, 0) for tok in line.split())
        except ValueError as exc:
            raise ValueError(f"{path}: not a table of integers ({exc})") from None
    return np.asarray(numbers, dtype=np.int64)
