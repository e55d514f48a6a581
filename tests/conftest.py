"""Suite-wide checks: a test that leaks a thread, a child process, a pty or a shared-memory
block fails, so leaks are found where they happen instead of as flaky neighbours.

The check compares cheap snapshots taken before and after each test (the thread list and a
few entries of ``/proc``); resources of fixtures with a wider scope exist on both sides and
are not counted.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

_PROC_SELF = Path("/proc/self")
_SHM_DIR = Path("/dev/shm")
_VIDEO_PREFIX = "gmrv_"  # the device server's video segments (devicesim/video.py)
_GRACE_S = 1.0  # time given to threads and children that are already on their way out


@dataclass(frozen=True)
class _Snapshot:
    threads: frozenset[threading.Thread]
    children: frozenset[int]
    pty_fds: frozenset[tuple[int, str]]
    mapped_shm: frozenset[str]
    orphan_shm: frozenset[str]


def _children() -> frozenset[int]:
    pids: set[int] = set()
    try:
        for task in (_PROC_SELF / "task").iterdir():
            pids.update(int(p) for p in (task / "children").read_text().split())
    except OSError:  # no /proc children lists here: skip the check
        return frozenset()
    return frozenset(p for p in pids if not _is_helper(p))


def _is_helper(pid: int) -> bool:
    """multiprocessing's resource tracker: one per process, lives as long as it does."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"resource_tracker" in cmdline


def _pty_fds() -> frozenset[tuple[int, str]]:
    found: set[tuple[int, str]] = set()
    try:
        entries = os.listdir(_PROC_SELF / "fd")
    except OSError:
        return frozenset()
    for name in entries:
        try:
            target = os.readlink(_PROC_SELF / "fd" / name)
        except OSError:
            continue
        if target == "/dev/ptmx" or target.startswith("/dev/pts/"):
            found.add((int(name), target))
    return frozenset(found)


def _mapped_shm() -> frozenset[str]:
    try:
        maps = (_PROC_SELF / "maps").read_text()
    except OSError:
        return frozenset()
    return frozenset(
        line.split("/dev/shm/", 1)[1].split(" ")[0]
        for line in maps.splitlines()
        if "/dev/shm/" in line
    )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _orphan_shm() -> frozenset[str]:
    """Video segments still named although their owner (the pid in the name) is gone, or
    is this process (which must remove its own segments within the test)."""
    try:
        names = [n for n in os.listdir(_SHM_DIR) if n.startswith(_VIDEO_PREFIX)]
    except OSError:
        return frozenset()
    orphans = set()
    own = os.getpid()
    for name in names:
        pid = name[len(_VIDEO_PREFIX) :].split("_", 1)[0]
        if pid.isdigit() and (int(pid) == own or not _alive(int(pid))):
            orphans.add(name)
    return frozenset(orphans)


def _snapshot() -> _Snapshot:
    return _Snapshot(
        threads=frozenset(t for t in threading.enumerate() if t.is_alive()),
        children=_children(),
        pty_fds=_pty_fds(),
        mapped_shm=_mapped_shm(),
        orphan_shm=_orphan_shm(),
    )


def _leaks(before: _Snapshot) -> list[str]:
    deadline = time.monotonic() + _GRACE_S
    while True:
        after = _snapshot()
        threads = [t for t in after.threads - before.threads if t.is_alive()]
        children = sorted(after.children - before.children)
        problems = []
        if threads:
            problems.append("threads " + ", ".join(t.name for t in threads))
        if children:
            problems.append(f"child processes {children}")
        if after.pty_fds - before.pty_fds:
            problems.append(f"pty descriptors {sorted(after.pty_fds - before.pty_fds)}")
        if after.mapped_shm - before.mapped_shm:
            problems.append(f"mapped shared memory {sorted(after.mapped_shm - before.mapped_shm)}")
        if after.orphan_shm - before.orphan_shm:
            problems.append(
                f"shared memory not unlinked {sorted(after.orphan_shm - before.orphan_shm)}"
            )
        if not problems or time.monotonic() > deadline:
            return problems
        time.sleep(0.02)  # a thread or a child may be on its way out: look again


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fail the test if it leaves a thread, a child, a pty fd or a shm block behind."""
    before = _snapshot()
    yield
    problems = _leaks(before)
    if problems:
        pytest.fail("test leaked " + "; ".join(problems), pytrace=False)
