"""Writing an output file safely: all of it or none of it, and never through a planted link.

Every file the station writes goes through :func:`atomic_write`. The data go to a new,
private temporary file in the target's own folder (``tempfile.mkstemp``: a random name
opened with ``O_CREAT | O_EXCL | O_NOFOLLOW``, mode 0600), which then replaces the target
in one ``os.replace``. So a reader sees either the old file or the complete new one, a
failed write leaves the target untouched and no temporary file behind, and a name fixed in
advance (``OUT.tmp``) that somebody could plant as a symbolic link to another file is
never opened. If the target itself is a symbolic link, the link is replaced by the new
file; what it pointed to is not written.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO, TextIO

__all__ = ["atomic_write", "atomic_write_text", "write_bytes", "write_text"]

_DEFAULT_UMASK = 0o022


def _umask() -> int:
    """The process umask without changing it (``os.umask`` can only set it; Linux shows it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return _DEFAULT_UMASK


def _final_mode(target: Path) -> int:
    """The permissions the new file gets: the old file's, else what ``open`` would give."""
    try:
        st = os.stat(target, follow_symlinks=False)
    except FileNotFoundError:
        return 0o666 & ~_umask()
    if os.path.islink(target):
        return 0o666 & ~_umask()
    return st.st_mode & 0o7777


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, fsync: bool = False) -> Iterator[BinaryIO]:
    """Open a binary file that becomes ``path`` when the block ends without an error.

    Parameters
    ----------
    path : str or path
        The target. Its folder is created if missing.
    fsync : bool
        Flush the data to the disk before the rename (survives a power cut; slower).

    Yields
    ------
    BinaryIO
        The temporary file, open for writing.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "table.bin"
    >>> with atomic_write(out) as f:
    ...     _ = f.write(b"\\x00\\x01")
    >>> out.read_bytes()
    b'\\x00\\x01'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # A hidden name beside the target (cut short so it stays within NAME_MAX).
    prefix = f".{target.name[:200]}."
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=prefix, suffix=".part")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, _final_mode(target))
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_write_text(
    path: str | os.PathLike[str], *, encoding: str = "utf-8", fsync: bool = False
) -> Iterator[TextIO]:
    """:func:`atomic_write` for text (``newline`` as written, no translation)."""
    with (
        atomic_write(path, fsync=fsync) as raw,
        open(raw.fileno(), "w", encoding=encoding, newline="", closefd=False) as f,
    ):
        yield f
        f.flush()


def write_bytes(path: str | os.PathLike[str], data: bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` as the whole of ``path``, atomically; returns the path."""
    with atomic_write(path, fsync=fsync) as f:
        f.write(data)
    return Path(path)


def write_text(
    path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8", fsync: bool = False
) -> Path:
    """Write ``text`` as the whole of ``path``, atomically; returns the path."""
    return write_bytes(path, text.encode(encoding), fsync=fsync)
