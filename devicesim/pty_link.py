"""The device's end of the serial line: a pseudo-terminal pair, and nothing else.

This is the one module of the simulator that touches ``os``, ``pty``, ``termios`` and
``select``, so the emulation core and the endpoint stay pure and testable without a clock
or a file descriptor.

The server keeps the master side; the host opens the slave path (``port``) like any serial
port.  The slave is put in raw mode (no echo, no line discipline, 8 bits clean) because the
protocol is binary, and made readable and writable by its owner only (mode 0600) because
whoever can open it can drive the device.  The server also keeps its own descriptor of the
slave open: without it, reads on the master fail with ``EIO`` whenever no host is attached,
and a host that closes and reopens the port would find the line hung up.

Both directions are non-blocking and bounded: ``read`` takes at most the bytes it is asked
for and ``write_some`` only what the line accepts now, so the server decides how much it
holds.  Bytes the server does not read stay in the pty, whose buffer is small (some tens of
KiB on Linux); once it is full the host's writes block, which is the back-pressure a real
serial line with flow control gives.
"""

from __future__ import annotations

import errno
import os
import select
import termios
import tty

__all__ = ["PtyLink", "process_id"]

#: Bytes gathered from consecutive reads before they are handed on, unless asked otherwise.
READ_BATCH = 1 << 16


def process_id() -> int:
    """This process's id (kept here so that this stays the only module importing ``os``)."""
    return os.getpid()


class PtyLink:
    """A raw pseudo-terminal pair whose master end is non-blocking.

    ``port`` is the slave's path for the host.  ``read`` and ``write`` move bytes through
    the master; ``wait`` blocks until the master is readable or a timeout passes.
    """

    def __init__(self) -> None:
        master, slave = os.openpty()
        try:
            tty.setraw(slave, termios.TCSANOW)
            self.port = os.ttyname(slave)
            os.chmod(self.port, 0o600)
            os.set_blocking(master, False)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self._master: int | None = master
        self._slave: int | None = slave

    def fileno(self) -> int:
        """The master's descriptor (for ``select``)."""
        if self._master is None:
            raise ValueError("pty link is closed")
        return self._master

    @property
    def closed(self) -> bool:
        return self._master is None

    def wait(self, timeout: float | None, writable: bool = False) -> bool:
        """Wait until the master is readable (or writable); ``True`` if it is.

        ``timeout`` is in seconds (``None`` waits forever, ``0`` polls).  A signal that
        arrives while waiting ends the wait early (returning ``False``), so the server
        can react to SIGTERM at once.
        """
        readable, can_write = self.poll(timeout, read=not writable, write=writable)
        return can_write if writable else readable

    def poll(self, timeout: float | None, *, read: bool, write: bool) -> tuple[bool, bool]:
        """Wait until the master is readable (if ``read``) or writable (if ``write``), or
        ``timeout`` seconds pass; ``(readable, writable)``.

        With neither asked for this just sleeps, which is how the server waits for the next
        vertical blank while it holds all it may.  A signal ends the wait early.
        """
        fd = self.fileno()
        try:
            readable, writable, _ = select.select(
                [fd] if read else [], [fd] if write else [], [], timeout
            )
        except InterruptedError:  # pragma: no cover - PEP 475 retries unless a handler raises
            return False, False
        return bool(readable), bool(writable)

    def read(self, limit: int = READ_BATCH) -> bytes:
        """Whatever bytes are waiting, at most ``limit``; ``b""`` if none (never blocks).

        A pty hands over at most one line-discipline buffer (4 KiB on Linux) per read, so
        this reads on until the line is empty or ``limit`` bytes are in: the caller then
        decodes one block instead of many small ones, and waits in ``select`` only when
        there is really nothing left.  The limit is strict, so the caller bounds what it
        holds; what is not read stays in the pty and, once that is full, holds the host.
        """
        fd = self.fileno()
        parts: list[bytes] = []
        total = 0
        while total < limit:
            try:
                part = os.read(fd, limit - total)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EIO:  # no slave open: nothing to read
                    break
                raise
            if not part:
                break
            parts.append(part)
            total += len(part)
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def write_some(self, data: bytes | bytearray | memoryview) -> int:
        """Write what the line takes now (never blocks); the number of bytes written, 0 when
        the host is not reading and the pty's buffer is full."""
        try:
            return os.write(self.fileno(), data)
        except BlockingIOError:
            return 0

    def write(self, data: bytes | bytearray | memoryview, timeout: float | None = None) -> None:
        """Write all of ``data``, waiting while the line's buffer is full.

        Raises
        ------
        TimeoutError
            The host stopped reading and ``timeout`` seconds passed without progress.
        """
        view = memoryview(data)
        fd = self.fileno()
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                if not self.wait(timeout, writable=True):
                    raise TimeoutError("the host is not reading the line") from None
                continue
            view = view[n:]

    def close(self) -> None:
        """Close both ends; the slave path disappears once no host holds it open."""
        for attr in ("_master", "_slave"):
            fd = getattr(self, attr)
            if fd is not None:
                setattr(self, attr, None)
                os.close(fd)

    def __enter__(self) -> PtyLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
