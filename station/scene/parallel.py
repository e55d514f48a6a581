"""Row blocks split between two threads: the scene passes over a whole grid.

NumPy releases the GIL in its loops, so a pass over a large grid's row blocks (Horn's
normals, a coding's ranges and codes) takes about half the time in two threads on two idle
cores. Each block is computed as in one thread, whichever thread does it, so the results
are the same bit for bit; only the order in which blocks finish differs.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Iterator, Sequence

import numpy as np

__all__ = ["THREADS", "THREAD_CELLS", "in_threads", "ordered_strips"]

#: Threads a large grid's passes are split between.
THREADS = max(1, min(2, os.cpu_count() or 1))
#: Grids below this many cells are done in one thread (a thread costs ~0.1 ms to start).
THREAD_CELLS = 1 << 20


def in_threads(work: Callable[[tuple[int, int]], None], count: int, cells: int) -> None:
    """``work(span)`` for the spans ``(start, end)`` that split ``range(count)`` between
    :data:`THREADS` threads, this one among them (all of it here when ``cells``, the size
    of the work, is below :data:`THREAD_CELLS`). An exception in any is raised here, once
    every thread has finished.
    """
    parts = THREADS if cells >= THREAD_CELLS and count >= THREADS else 1
    bounds = [count * k // parts for k in range(parts + 1)]
    spans = list(zip(bounds[:-1], bounds[1:], strict=True))
    if parts == 1:
        work(spans[0])
        return
    errors: list[BaseException] = []

    def run(span: tuple[int, int]) -> None:
        try:
            work(span)
        except BaseException as exc:  # noqa: BLE001 (re-raised in the calling thread)
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(span,), daemon=True) for span in spans[1:]]
    for t in threads:
        t.start()
    try:
        run(spans[0])
    finally:
        for t in threads:
            t.join()
    if errors:
        raise errors[0]


#: Makes a filler for its strips (a list, in order): ``fill(r0, r1, out)`` writes strip
#: ``[r0, r1)`` into ``out`` and is called for each of them in turn (it owns its scratch).
StripFiller = Callable[[Sequence[tuple[int, int]]], Callable[[int, int, np.ndarray], None]]


def ordered_strips(
    strips: Sequence[tuple[int, int]],
    shape: tuple[int, ...],
    dtype: type[np.floating],
    make_fill: StripFiller,
    cells: int,
) -> Iterator[tuple[int, int, np.ndarray]]:
    """Yield ``(r0, r1, rows)`` for each strip in order, the strips filled by two threads.

    This thread fills the even strips as they are asked for; a helper fills the odd ones
    ahead, into two buffers of ``shape`` (the largest strip) that it reuses once they have
    been handed out. ``rows`` is valid until the next strip is asked for. With one
    :data:`THREADS`, or ``cells`` below :data:`THREAD_CELLS`, it is all done here. The
    helper is stopped and joined however the caller leaves the loop.
    """
    own = np.empty(shape, dtype=dtype)
    if THREADS < 2 or cells < THREAD_CELLS or len(strips) < 2:
        fill = make_fill(strips)
        for r0, r1 in strips:
            fill(r0, r1, own[: r1 - r0])
            yield r0, r1, own[: r1 - r0]
        return
    mine, theirs = list(strips[0::2]), list(strips[1::2])
    free: queue.Queue[np.ndarray | None] = queue.Queue()
    done: queue.Queue[np.ndarray | BaseException] = queue.Queue()
    for _ in range(2):
        free.put(np.empty(shape, dtype=dtype))
    stop = threading.Event()

    def helper() -> None:
        try:
            fill = make_fill(theirs)
            for r0, r1 in theirs:
                buf = free.get()
                if buf is None or stop.is_set():
                    return
                fill(r0, r1, buf[: r1 - r0])
                done.put(buf)
        except BaseException as exc:  # noqa: BLE001 (raised in the calling thread)
            done.put(exc)

    thread = threading.Thread(target=helper, daemon=True)
    thread.start()
    try:
        fill = make_fill(mine)
        for i, (r0, r1) in enumerate(strips):
            if i % 2 == 0:
                fill(r0, r1, own[: r1 - r0])
                yield r0, r1, own[: r1 - r0]
                continue
            got = done.get()
            if isinstance(got, BaseException):
                raise got
            yield r0, r1, got[: r1 - r0]
            free.put(got)
    finally:
        stop.set()
        free.put(None)
        thread.join()
