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
"""

from __future__ import annotations

import errno
import os
import select
import termios
import tty

__all__ = ["PtyLink", "process_id"]

#: Largest block asked for in one system call.
READ_BLOCK = 1 << 20
#: Bytes gathered from consecutive reads before they are handed on.
READ_BATCH = 1 << 18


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
        fd = self.fileno()
        try:
            if writable:
                _, ready, _ = select.select([], [fd], [], timeout)
            else:
                ready, _, _ = select.select([fd], [], [], timeout)
        except InterruptedError:  # pragma: no cover - PEP 475 retries unless a handler raises
            return False
        return bool(ready)

    def read(self, batch: int = READ_BATCH) -> bytes:
        """Whatever bytes are waiting, ``batch`` or a little more; ``b""`` if none (never
        blocks).

        A pty hands over at most one line-discipline buffer (4 KiB on Linux) per read, so
        this reads on until the line is empty or ``batch`` bytes are in: the caller then
        decodes one block instead of many small ones, and waits in ``select`` only when
        there is really nothing left.  The cap keeps replies flowing back to a host that
        pipelines while it is still sending.
        """
        fd = self.fileno()
        parts: list[bytes] = []
        total = 0
        while total < batch:
            try:
                part = os.read(fd, READ_BLOCK)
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
