"""Reading ``.npy`` and ``.npz`` files without trusting what they declare.

A NumPy file states its array's shape and dtype in a short header, and a zip archive
states each member's sizes; ``np.load`` believes both and allocates what they say before
it finds out whether the data are there. Here every read happens in two steps: the header
alone is read (:func:`read_npy_header`, :meth:`NpzArchive.header`), so the caller can
check the shape and dtype against what it expects and against its limits, then
:meth:`NpzArchive.read` / :func:`read_npy` allocate the array only after checking that

- the caller's byte limit holds (``max_bytes``, a required argument),
- the data can be there: a ``.npy`` file is long enough, a zip member declares enough
  uncompressed bytes, and those are no more than its compressed bytes can inflate to
  (deflate expands at most :data:`MAX_DEFLATE_RATIO`-fold; only stored and deflated
  members, which is what ``np.savez`` writes, are accepted),

and then read exactly the declared bytes, so a member that inflates to more is never
decompressed beyond them. Object arrays are refused (no pickles). Problems are
:class:`ArrayFileError` (a ``ValueError``) naming the file and the member.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

__all__ = [
    "MAX_DEFLATE_RATIO",
    "ArrayFileError",
    "ArrayHeader",
    "NpzArchive",
    "read_npy",
    "read_npy_header",
]

#: Deflate's largest expansion (RFC 1951: 258 bytes per 2 bits, about 1032:1).
MAX_DEFLATE_RATIO = 1032
_SLACK = 1024  # bytes: headers and block overhead on a tiny member
_CHUNK = 1 << 20
_COMPRESSIONS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
#: Longest ``.npy`` header accepted, bytes (NumPy's own parsing limit is 10000 characters).
MAX_HEADER = 10000
_LENGTH_FIELD = {(1, 0): 2, (2, 0): 4}  # version -> bytes of the header length


class ArrayFileError(ValueError):
    """A ``.npy``/``.npz`` file is malformed, truncated, or declares more than it may."""


@dataclass(frozen=True)
class ArrayHeader:
    """What a ``.npy`` header declares: shape, dtype, layout and where the data start."""

    shape: tuple[int, ...]
    dtype: np.dtype[Any]
    fortran_order: bool
    offset: int  # bytes from the start of the .npy stream to the first data byte

    @property
    def size(self) -> int:
        """Number of elements."""
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        """Bytes of data the header announces."""
        return self.size * self.dtype.itemsize


def read_npy_header(f: IO[bytes], where: str = "array") -> ArrayHeader:
    """Read the magic and header of a ``.npy`` stream (and nothing more).

    The header's own length is checked before it is read (at most :data:`MAX_HEADER`
    bytes; NumPy writes about a hundred), so a stream cannot make it read gigabytes.

    Raises
    ------
    ArrayFileError
        Not a ``.npy`` stream, a header NumPy refuses, or an object dtype.
    """
    start = f.read(8)
    if len(start) != 8 or start[:6] != np.lib.format.MAGIC_PREFIX:
        raise ArrayFileError(f"{where}: not a .npy array (bad magic)")
    version = (start[6], start[7])
    if version not in _LENGTH_FIELD:
        raise ArrayFileError(f"{where}: unsupported .npy version {version}")
    width = _LENGTH_FIELD[version]
    length_field = f.read(width)
    if len(length_field) != width:
        raise ArrayFileError(f"{where}: truncated .npy header")
    length = int.from_bytes(length_field, "little")
    if length > MAX_HEADER:
        raise ArrayFileError(f"{where}: .npy header of {length} bytes (at most {MAX_HEADER})")
    text = f.read(length)
    if len(text) != length:
        raise ArrayFileError(f"{where}: truncated .npy header")
    bounded = io.BytesIO(length_field + text)
    try:
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(bounded)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(bounded)
    except (ValueError, SyntaxError, TypeError) as exc:
        raise ArrayFileError(f"{where}: not a valid .npy header ({exc})") from None
    if dtype.hasobject or dtype.itemsize == 0:
        raise ArrayFileError(f"{where}: {dtype} arrays are not accepted")
    dims = tuple(int(s) for s in shape)
    if any(s < 0 for s in dims):
        raise ArrayFileError(f"{where}: negative dimension in {dims}")
    return ArrayHeader(
        shape=dims, dtype=dtype, fortran_order=bool(fortran), offset=8 + width + length
    )


def _check_limit(header: ArrayHeader, max_bytes: int, where: str) -> None:
    if header.nbytes > max_bytes:
        raise ArrayFileError(
            f"{where}: declares {header.shape} {header.dtype} "
            f"({header.nbytes} bytes), more than the limit of {max_bytes}"
        )


def _read_data(f: IO[bytes], header: ArrayHeader, where: str) -> np.ndarray:
    """Exactly ``header.nbytes`` from ``f`` into a new array (the caller checked the size)."""
    buf = np.empty(header.nbytes, dtype=np.uint8)
    done = 0
    while done < header.nbytes:
        chunk = f.read(min(_CHUNK, header.nbytes - done))
        if not chunk:
            raise ArrayFileError(f"{where}: truncated: {done} of {header.nbytes} data bytes")
        buf[done : done + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
        done += len(chunk)
    out: np.ndarray = buf.view(header.dtype).reshape(
        header.shape, order="F" if header.fortran_order else "C"
    )
    return out


def read_npy(
    path: str | os.PathLike[str], *, max_bytes: int, header: ArrayHeader | None = None
) -> np.ndarray:
    """A ``.npy`` file's array, allocated only once the file is known to hold it all.

    ``header`` (from :func:`read_npy_header`, already checked by the caller) saves reading
    it twice; the file is re-checked either way.
    """
    p = Path(path)
    where = str(p)
    with p.open("rb") as f:
        found = read_npy_header(f, where)
        if header is not None and found != header:
            raise ArrayFileError(f"{where}: changed while being read")
        _check_limit(found, max_bytes, where)
        available = os.fstat(f.fileno()).st_size - found.offset
        if available < found.nbytes:
            raise ArrayFileError(
                f"{where}: truncated: declares {found.nbytes} data bytes, holds {available}"
            )
        return _read_data(f, found, where)


class NpzArchive:
    """An ``.npz`` archive opened for checked reading (use as a context manager).

    Examples
    --------
    >>> import io, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.npz"
    >>> np.savez_compressed(path, x=np.arange(6).reshape(2, 3))
    >>> with NpzArchive(path) as npz:
    ...     npz.header("x").shape, npz.read("x", max_bytes=1024).sum()
    ((2, 3), np.int64(15))
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._size = os.stat(self.path).st_size
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise ArrayFileError(f"{self.path}: not a readable .npz archive ({exc})") from None
        self._members = {
            info.filename[:-4]: info
            for info in self._zip.infolist()
            if info.filename.endswith(".npy")
        }

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._zip.close()

    @property
    def names(self) -> list[str]:
        """The arrays in the archive (member names without ``.npy``), in archive order."""
        return list(self._members)

    def __contains__(self, name: object) -> bool:
        return name in self._members

    def _info(self, name: str) -> zipfile.ZipInfo:
        try:
            info = self._members[name]
        except KeyError:
            raise ArrayFileError(f"{self.path}: no array {name!r}") from None
        where = f"{self.path}: {name!r}"
        if info.compress_type not in _COMPRESSIONS:
            raise ArrayFileError(f"{where}: unsupported compression {info.compress_type}")
        if info.compress_size > self._size:
            raise ArrayFileError(
                f"{where}: declares {info.compress_size} compressed bytes "
                f"in a file of {self._size} (truncated?)"
            )
        ratio = 1 if info.compress_type == zipfile.ZIP_STORED else MAX_DEFLATE_RATIO
        if info.file_size > info.compress_size * ratio + _SLACK:
            raise ArrayFileError(
                f"{where}: declares {info.file_size} bytes, more than its "
                f"{info.compress_size} compressed bytes can hold"
            )
        return info

    def header(self, name: str) -> ArrayHeader:
        """The header of array ``name`` (only the header is decompressed)."""
        info = self._info(name)
        where = f"{self.path}: {name!r}"
        try:
            with self._zip.open(info) as member:
                header = read_npy_header(member, where)
        except ArrayFileError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise ArrayFileError(f"{where}: unreadable ({exc})") from None
        if header.offset + header.nbytes > info.file_size:
            raise ArrayFileError(
                f"{where}: truncated: declares {header.shape} "
                f"{header.dtype} ({header.nbytes} bytes) in a member of "
                f"{info.file_size}"
            )
        return header

    def read(self, name: str, *, max_bytes: int) -> np.ndarray:
        """Array ``name``, if it declares at most ``max_bytes`` and can hold them."""
        header = self.header(name)
        where = f"{self.path}: {name!r}"
        _check_limit(header, max_bytes, where)
        try:
            with self._zip.open(self._members[name]) as member:
                member.read(header.offset)  # the header, a few hundred bytes at most
                return _read_data(member, header, where)
        except ArrayFileError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise ArrayFileError(f"{where}: unreadable or corrupt ({exc})") from None
