"""GeoTIFF files as GDAL and the DEM providers write them, read without trusting them.

Reads the full-resolution image of a (Big)TIFF, striped or tiled, uncompressed or
compressed as GDAL writes it (LZW, DEFLATE, ZSTD, LERC..., with the integer and the
floating-point predictor; a cloud-optimised GeoTIFF's overviews are skipped), and its
georeferencing tags. The codecs beyond zlib come from ``imagecodecs`` (a dependency).
tifffile logs what it finds damaged instead of raising; those records are captured here
and become one clean error, or the file's warnings, never a stray line on stderr.
"""

from __future__ import annotations

import logging
import math
import re
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["GeoTiff", "TiffReadError", "read_geotiff", "captured_tiff_log"]

#: Largest expansion accepted from a compressed image's strips or tiles (deflate's is
#: about 1032; LZW's a few thousand): more is a file that declares data it does not hold.
MAX_RATIO = 4096
_COMPRESSION_NAMES = {5: "LZW", 8: "DEFLATE", 32946: "DEFLATE", 50000: "ZSTD", 34887: "LERC"}
_LOG_LOCK = threading.Lock()
_capturing = 0  # readers capturing tifffile's log now (threads may read at once)
_propagate = True  # tifffile's own setting, restored when the last one ends


class TiffReadError(ValueError):
    """A TIFF file is not one, is truncated or corrupt, or needs a codec that is missing."""


@dataclass(frozen=True)
class GeoTiff:
    """The first full-resolution image of a TIFF and its georeferencing, as stored.

    Attributes
    ----------
    data : ndarray
        The image in the file's own dtype and row order, 2-D (a single band).
    pixel_scale, tiepoint, transform : tuple of float or None
        ModelPixelScaleTag, ModelTiepointTag and ModelTransformationTag.
    geokeys : dict
        The inline (short-valued) entries of the GeoKeyDirectoryTag, key to value.
    nodata : str or None
        The GDAL_NODATA tag's text.
    compression : str
        ``NONE``, ``LZW``, ``DEFLATE``, ``ZSTD``...
    tiled, bigtiff : bool
        How the image is laid out.
    overviews : int
        Reduced-resolution images after it (a COG's), not read.
    warnings : tuple of str
        What tifffile found damaged but read past (e.g. a tag pointing off the file).
    """

    data: np.ndarray
    pixel_scale: tuple[float, ...] | None
    tiepoint: tuple[float, ...] | None
    transform: tuple[float, ...] | None
    geokeys: dict[int, int]
    nodata: str | None
    compression: str
    tiled: bool
    bigtiff: bool
    overviews: int
    warnings: tuple[str, ...]

    @property
    def pixel_is_point(self) -> bool:
        """GTRasterTypeGeoKey says the tiepoint is a cell's centre, not its corner."""
        return self.geokeys.get(1025) == 2


class _Records(logging.Handler):
    """Collects the messages of the records it is handed."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@contextmanager
def captured_tiff_log() -> Iterator[list[str]]:
    """While open, tifffile's log records are collected in the list yielded, not printed."""
    global _capturing, _propagate
    log = logging.getLogger("tifffile")
    handler = _Records()
    with _LOG_LOCK:
        if _capturing == 0:
            _propagate, log.propagate = log.propagate, False
        _capturing += 1
        log.addHandler(handler)
    try:
        yield handler.messages
    finally:
        with _LOG_LOCK:
            log.removeHandler(handler)
            _capturing -= 1
            if _capturing == 0:
                log.propagate = _propagate


def _first_line(messages: list[str]) -> str:
    """The first message, with the number of others: one line for an error or warning
    (less the ``<tifffile.TiffTag 33922 @166>`` that names tifffile's object)."""
    more = f" (and {len(messages) - 1} more)" if len(messages) > 1 else ""
    text = re.sub(r"<tifffile\.[^>]*>\s*", "", messages[0].splitlines()[0] if messages[0] else "")
    return f"{text or 'unreadable'}{more}"


def read_geotiff(
    path: Path, check: Callable[[tuple[int, ...], np.dtype[Any]], None] | None = None
) -> GeoTiff:
    """Read ``path``'s first full-resolution image and its georeferencing tags.

    ``check(shape, dtype)`` is called with the image's size and type before any image data
    is read, so a caller can refuse an absurd file (raising its own error) first.

    Raises
    ------
    TiffReadError
        Not a TIFF, no image, truncated, corrupt compressed data, several bands, or a
        compression or predictor that needs a missing codec.
    """
    # tifffile is imported here for start-up speed (not a cycle).
    import tifffile

    with captured_tiff_log() as messages:
        try:
            return _read(tifffile, path, check, messages)
        except TiffReadError:
            raise
        except tifffile.TiffFileError as exc:
            raise TiffReadError(
                f"not a readable TIFF: {_first_line([str(exc), *messages])}"
            ) from None
        except (OSError, EOFError, KeyError, ValueError, RuntimeError, MemoryError) as exc:
            raise TiffReadError(f"corrupt TIFF ({_describe(exc)})") from None


def _read(
    tifffile: Any,
    path: Path,
    check: Callable[[tuple[int, ...], np.dtype[Any]], None] | None,
    messages: list[str],
) -> GeoTiff:
    with tifffile.TiffFile(path) as tif:
        pages = list(tif.pages)  # a COG has a handful: the image, its overviews, masks
        full = [p for p in pages if not (int(p.subfiletype) & 0b101)]  # not reduced, not mask
        if not full:
            detail = f": {_first_line(messages)}" if messages else ""
            raise TiffReadError(f"not a readable TIFF: no image{detail}")
        page = full[0]
        overviews = sum(1 for p in pages if int(p.subfiletype) & 0b001)
        shape = tuple(int(s) for s in page.shape)
        if len(shape) == 3 and shape.count(1) == 1 and 1 in (shape[0], shape[-1]):
            shape = tuple(s for s in shape if s != 1)
        if page.dtype is None:
            raise TiffReadError(f"an image of {page.bitspersample}-bit samples is not a grid")
        dtype = np.dtype(page.dtype)
        if check is not None:
            check(shape, dtype)
        if len(shape) != 2:
            raise TiffReadError(
                f"{shape} samples: a DEM has one band (make one: gdal_translate -b 1)"
            )
        compression = int(page.compression)
        name = _COMPRESSION_NAMES.get(compression, tifffile.COMPRESSION(compression).name)
        if compression != 1 and compression not in tifffile.TIFF.DECOMPRESSORS:
            raise TiffReadError(f"its {name} compression needs {_codecs()}")
        if int(page.predictor) != 1 and int(page.predictor) not in tifffile.TIFF.UNPREDICTORS:
            raise TiffReadError(
                f"its predictor {tifffile.PREDICTOR(int(page.predictor)).name} needs {_codecs()}"
            )
        _check_extent(page, path, math.prod(shape) * dtype.itemsize, compression)
        tags = page.tags

        def tag(key: str) -> Any:  # tifffile is untyped: a tag's value is any TIFF type
            t = tags.get(key)
            return None if t is None else t.value

        try:
            data = np.asarray(page.asarray()).reshape(shape)
        except (KeyError, ValueError, RuntimeError, EOFError, OSError) as exc:  # a codec's
            raise TiffReadError(f"corrupt {name} image data ({_describe(exc)})") from None
        nodata = tag("GDAL_NODATA")
        return GeoTiff(
            data=data,
            pixel_scale=_floats(tag("ModelPixelScaleTag")),
            tiepoint=_floats(tag("ModelTiepointTag")),
            transform=_floats(tag("ModelTransformationTag")),
            geokeys=_geokeys(tag("GeoKeyDirectoryTag")),
            nodata=None if nodata is None else str(nodata).strip().strip("\x00"),
            compression=name,
            tiled=bool(page.is_tiled),
            bigtiff=bool(tif.is_bigtiff),
            overviews=overviews,
            warnings=(f"damaged TIFF tags ignored: {_first_line(messages)}",) if messages else (),
        )


def _codecs() -> str:
    """What a missing decoder needs: the imagecodecs package, or one it does not have."""
    try:
        import imagecodecs  # noqa: F401  (only whether it is there)
    except ImportError:
        return "the imagecodecs package, which is not installed (pip install imagecodecs)"
    return "a codec that neither tifffile nor imagecodecs has (convert it: gdal_translate)"


def _describe(exc: BaseException) -> str:
    """``DeflateError: bad data``: an exception as one line."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _check_extent(page: Any, path: Path, declared: int, compression: int) -> None:
    """Refuse a page whose strips or tiles cannot hold the data its header declares."""
    size = path.stat().st_size
    offsets = [int(v) for v in page.dataoffsets]
    counts = [int(v) for v in page.databytecounts]
    if any(o + c > size for o, c in zip(offsets, counts, strict=False)):
        raise TiffReadError("truncated (image data past the end of the file)")
    stored = sum(counts)
    ratio = 1 if compression == 1 else MAX_RATIO
    if declared > stored * ratio + 1024:
        raise TiffReadError(f"truncated: declares {declared} bytes of data, holds {stored}")


def _floats(value: Any) -> tuple[float, ...] | None:
    if value is None:
        return None
    return tuple(float(v) for v in np.asarray(value, dtype=np.float64).ravel())


def _geokeys(raw: Any) -> dict[int, int]:
    """Parse a GeoKeyDirectoryTag (header + 4-short entries); inline values only."""
    if raw is None:
        return {}
    values = [int(v) for v in np.asarray(raw).ravel()]
    if len(values) < 4:
        return {}
    keys: dict[int, int] = {}
    for i in range(values[3]):
        entry = values[4 + 4 * i : 8 + 4 * i]
        if len(entry) < 4:
            break
        key, location, _n, value = entry
        if location == 0:
            keys[key] = value
    return keys
