"""Start an emulated device as a separate program and learn where it listens.

The station never imports the simulator: it runs ``python -m devicesim serve`` like any
other program, reads the one JSON line the server prints first (the pty path, the video
segment, the profile) and from then on talks to it only through the serial line and the
video output, exactly as it would to hardware.  ``LineProcess`` runs ``python -m devicesim
line`` the same way: a noisy serial line in front of a device, for fault tests and benchmarks.
``TrackballProcess`` runs ``python -m devicesim trackball``: a simulated serial trackball.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import IO, Any

from station.errors import LinkError

__all__ = ["DeviceProcess", "LineProcess", "TrackballProcess", "DeviceStartError"]

START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 5.0
_LINE_LIMIT = 1 << 16


class DeviceStartError(LinkError):
    """The device server did not start (the message includes what it printed on stderr)."""


class DeviceProcess:
    """A running ``devicesim serve`` process; use ``start`` (or as a context manager)."""

    def __init__(
        self, proc: subprocess.Popen[bytes], stderr: IO[bytes], info: dict[str, Any]
    ) -> None:
        self._proc = proc
        self._stderr = stderr
        self.info = info
        self.port: str = info["port"]
        self.video: str = info["video"]
        self.timing: str = info["timing"]
        self.pid: int = info["pid"]
        self._stderr_final: str | None = None

    @classmethod
    def start(
        cls,
        profile: str = "gmr270",
        timing: str = "fast",
        extra_args: Sequence[str] = (),
        timeout: float = START_TIMEOUT_S,
    ) -> DeviceProcess:
        """Run the server and wait for its start-up line.

        Raises
        ------
        DeviceStartError
            The program exited, printed something else, or said nothing within ``timeout``.
        """
        args = ["serve", "--profile", profile, "--timing", timing, *extra_args]
        proc, stderr, info = _launch(args, {"port", "video", "timing", "pid"}, timeout)
        return cls(proc, stderr, info)

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    @property
    def returncode(self) -> int | None:
        return self._proc.poll()

    def stderr_text(self) -> str:
        """What the server printed on stderr (so far, or in all once stopped)."""
        if self._stderr_final is not None:
            return self._stderr_final
        return _tail(self._stderr, limit=None)

    def kill(self) -> int:
        """SIGKILL: the device dies at once, as a crash or a pulled plug (the exit status)."""
        if self._proc.poll() is None:
            self._proc.kill()
        return self.stop()

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGTERM, wait ``timeout`` seconds, SIGKILL if need be; the exit status."""
        code = _terminate(self._proc, timeout)
        if self._stderr_final is None:
            self._stderr_final = _tail(self._stderr, limit=None)
            self._stderr.close()
        return code

    def __enter__(self) -> DeviceProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.alive else f"exited {self.returncode}"
        return f"DeviceProcess(pid={self.pid}, port={self.port!r}, {state})"


class LineProcess(DeviceProcess):
    """A running ``devicesim line``: a noisy line in front of a device's pty.

    ``port`` is the line's own pty (connect the link there); ``upstream`` the device's.
    """

    def __init__(
        self, proc: subprocess.Popen[bytes], stderr: IO[bytes], info: dict[str, Any]
    ) -> None:
        info = {"video": "", "timing": "", **info}
        super().__init__(proc, stderr, info)
        self.upstream: str = info["upstream"]

    @classmethod
    def start_line(
        cls,
        upstream: str,
        *,
        flip: float = 0.0,
        drop: float = 0.0,
        dup: float = 0.0,
        direction: str = "both",
        seed: int = 0,
        timeout: float = START_TIMEOUT_S,
    ) -> LineProcess:
        """Run a noisy line between ``upstream`` and a new pty (per-byte rates, seeded).

        Raises
        ------
        DeviceStartError
            The program exited, printed something else, or said nothing within ``timeout``.
        """
        args = [
            "line",
            "--upstream",
            upstream,
            "--flip",
            repr(flip),
            "--drop",
            repr(drop),
            "--dup",
            repr(dup),
            "--direction",
            direction,
            "--seed",
            str(seed),
        ]
        proc, stderr, info = _launch(args, {"port", "upstream", "pid"}, timeout)
        return cls(proc, stderr, info)

    def __repr__(self) -> str:
        state = "running" if self.alive else f"exited {self.returncode}"
        return f"LineProcess(pid={self.pid}, port={self.port!r} -> {self.upstream!r}, {state})"


class TrackballProcess(DeviceProcess):
    """A running ``devicesim trackball``: a simulated serial mouse; open ``port`` with
    ``station.transport.trackball.TrackballReader``.  ``protocol`` is its protocol's name."""

    def __init__(
        self, proc: subprocess.Popen[bytes], stderr: IO[bytes], info: dict[str, Any]
    ) -> None:
        info = {"video": "", "timing": "", **info}
        super().__init__(proc, stderr, info)
        self.protocol: str = info["protocol"]

    @classmethod
    def start_trackball(
        cls,
        protocol: str = "ms",
        *,
        pattern: str = "circle",
        script: str | None = None,
        rate: float | None = None,
        fast: bool = False,
        timeout: float = START_TIMEOUT_S,
    ) -> TrackballProcess:
        """Run ``devicesim trackball`` (``protocol``: ms, logitech or mousesystems; a
        ``script`` file instead of the ``pattern``; ``fast``: no 1200-baud pacing).

        Raises
        ------
        DeviceStartError
            The program exited, printed something else, or said nothing within ``timeout``.
        """
        args = ["trackball", "--protocol", protocol, "--pattern", pattern]
        if script is not None:
            args += ["--script", script]
        if rate is not None:
            args += ["--rate", repr(rate)]
        if fast:
            args.append("--fast")
        proc, stderr, info = _launch(args, {"port", "protocol", "pid"}, timeout)
        return cls(proc, stderr, info)

    def __enter__(self) -> TrackballProcess:
        return self

    def __repr__(self) -> str:
        state = "running" if self.alive else f"exited {self.returncode}"
        return f"TrackballProcess(pid={self.pid}, port={self.port!r}, {self.protocol}, {state})"


def _launch(
    command: Sequence[str], keys: set[str], timeout: float
) -> tuple[subprocess.Popen[bytes], IO[bytes], dict[str, Any]]:
    """Run ``python -m devicesim COMMAND ...`` and read its JSON start-up line."""
    args = [sys.executable, "-m", "devicesim", *command]
    stderr = tempfile.TemporaryFile()  # a file, not a pipe: a chatty server never blocks
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, env=env
        )
    except OSError as exc:
        stderr.close()
        raise DeviceStartError(f"cannot run the device server: {exc}") from exc
    try:
        line = _read_line(proc, timeout)
        info = json.loads(line)
        if not isinstance(info, dict) or not keys <= set(info):
            raise ValueError(f"unexpected start-up line {line[:200]!r}")
    except (ValueError, TimeoutError, OSError) as exc:
        _terminate(proc)
        text = _tail(stderr)
        stderr.close()
        raise DeviceStartError(
            f"device server ({' '.join(args[1:])}) did not start: {exc}"
            + (f"; it said: {text}" if text else "")
        ) from None
    return proc, stderr, info


def _read_line(proc: subprocess.Popen[bytes], timeout: float) -> str:
    """The first line of ``proc``'s stdout, within ``timeout`` seconds; closes the pipe."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout
    data = b""
    try:
        while b"\n" not in data:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no start-up line within {timeout:g} s")
            ready, _, _ = select.select([fd], [], [], remaining)
            if not ready:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                code = proc.wait(STOP_TIMEOUT_S)
                raise ValueError(f"exited with status {code} before its start-up line")
            data += chunk
            if len(data) > _LINE_LIMIT:
                raise ValueError("start-up line too long")
    finally:
        proc.stdout.close()
    return data.split(b"\n", 1)[0].decode("utf-8", "replace")


def _terminate(proc: subprocess.Popen[bytes], timeout: float = STOP_TIMEOUT_S) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


def _tail(stream: IO[bytes], limit: int | None = 2000) -> str:
    stream.flush()
    stream.seek(0)
    text = stream.read().decode("utf-8", "replace").strip()
    if limit is not None and len(text) > limit:
        text = "..." + text[-limit:]
    return text
