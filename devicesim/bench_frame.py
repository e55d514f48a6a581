"""Frame benchmark of the device core: fast path against its baselines, measured in one run.

For each frame size the workload is the real one: processor 0, paths A and B reading two
different 8-bit banks of random content, all three output LUTs, LIVE display.  Reported
(milliseconds, median of several repeats):

``fast_ms``
    the fast engine after a one-byte write into one of the two input banks: the frame is
    recomputed in full (one gather of RGBX words into the frame); the cached key is
    updated where written; default threads (one thread up to 1024^2);
``fast_bank_ms``
    the same after rewriting a whole input bank (on a device of its own, rewritten before
    each frame): the cached 16-bit key of the two banks is rebuilt too, in the gather's own
    blocks;
``fast_settle_ms``
    the first frame after a rewrite that is not itself after one (a rewrite, its frame and
    a one-byte write come first): from ``FastEngine.WIDE_PIXELS`` (4096^2 here) the key's
    ``intp`` widening for the single gather is written then, once;
``fast_lut_ms``
    the fast engine after a committed output-LUT change (a sun or haze move): composed table
    rebuilt, cached key reused;
``pass_ms``
    a write-back pass of the same processor into a third bank, after a one-byte input write;
``fast_ms_1thread`` / ``fast_ms_2threads``
    ``fast_ms`` with one thread, and with the rows always split across two;
``cached_ms``
    ``frame()`` when nothing changed (a cache hit);
``rgb_ms``
    the packed RGB copy of a new frame (``Device.frame_rgb``), made on demand once per frame
    for READ_FRAME and the STATUS CRC; the video output and ``frame()`` do without it;
``cascade_ms``
    a three-bank cascade (processor 1 reads processor 0's output and a third bank,
    LIVE 1), after a one-byte write into the third bank: the general path;
``staged_ms``
    the stage-by-stage reference engine;
``float32_ms``
    the same kind of frame computed directly in float32 NumPy from float attributes,
    equations (3) and (4): ``I = R max(0, S.N)``, then ``I00 + (I - I00) exp(-Z D)`` per
    channel, scaled to 8 bits;
``copy_ms``
    ``np.copyto`` of the bytes the frame must read and write: 2 input bytes and 4 output
    bytes a pixel, since the device's frame is RGBX (6 bytes a pixel);
``copy_rgb_ms``
    the same for a packed RGB frame (2 + 3 = 5 bytes a pixel), the baseline before the
    frame was kept as RGBX: the stricter one, for comparison;
``copy_hot_ms``
    ``copy_ms``'s copy repeated back to back on its own (its buffers stay hot in the caches,
    unlike a frame's inputs after other work: the strictest baseline).

The copies count the logical bytes the frame must move, which is what the fast path moves
too: a cached 2-byte key a pixel in place of the two bank bytes, and 4 bytes out (its
widening to ``intp`` for the gather happens a cached block at a time).

The cases take turns within each round of repeats, and every ratio is the median over
rounds of the ratio within one round (``speedup_vs_float32`` = float32 / fast,
``fast_over_copy`` = fast / copy, the DESIGN target's ratio, ``fast_over_copy_rgb`` =
fast / copy_rgb, ``lut_over_copy`` for the LUT case), so load from other processes on a
shared machine hits both sides alike; ``fast_over_copy_best`` compares the fastest rounds,
``fast_over_copy_hot`` compares with ``copy_hot_ms``.

Every program shape the station's compiler emits (``SHAPES``: ``two_bank``, ``cascade``,
``pair``, ``three_bank``, ``general``, and ``write_back``, a pass into a bank; and
``pair_ranked``, ``pair`` with a pair LUT of 256 levels, the engine's two-gather path for
it) is also timed after a one-byte write into the last bank it reads, each taking turns
with the two-bank frame and the copy: ``frame[size][shape]`` holds ``ms``, ``over_copy``
and ``over_two_bank`` (paired ratios), and ``best_over_two_bank`` (the fastest rounds: on a
loaded machine a time slice lost to another process lands more often in a longer frame,
which inflates the paired ratio); ``bank_over_frame`` is the whole-bank rewrite against
the frame itself (``bank_over_frame_best`` the fastest rounds).

Run as ``python -m devicesim.bench_frame --sizes 512 1024 [--quick] [--json FILE]``;
``--endpoint`` instead times the device's own share of a LUT round trip and of a commit
(JSON key ``endpoint``), which ``station bench device`` sets beside the link's figures.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # idle BLAS threads would spin on a core

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from protocol import commands as c  # noqa: E402
from protocol.commands import DisplayMode, LutKind, Route, Source  # noqa: E402
from protocol.profile import get_profile  # noqa: E402

from .core import Device  # noqa: E402

__all__ = ["run", "main"]

F32 = npt.NDArray[np.float32]


Case = tuple[Callable[[], object], Callable[[], object] | None]


def _interleaved(cases: dict[str, Case], repeats: int) -> dict[str, list[float]]:
    """Times in ms of every case, the cases taking turns within each round.

    Taking turns exposes every case to the same load from other processes, so the ratios
    of one round compare like with like on a shared machine.
    """
    for fn, before in cases.values():  # warm-up
        if before is not None:
            before()
        fn()
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (fn, before) in cases.items():
            if before is not None:
                before()
            t0 = time.perf_counter()
            fn()
            times[name].append(1e3 * (time.perf_counter() - t0))
    return times


def _device(size: int, engine: str, rng: np.random.Generator, **options: int) -> Device:
    """The benchmark program: two random banks through processor 0, LIVE display."""
    dev = Device(get_profile("extended").with_size(size, size), engine, **options)
    for bank in (0, 1):
        dev.load_bank(bank, 0, rng.integers(0, 256, size * size, dtype=np.uint8).tobytes())
    dev.set_selector(0, 0, Source.BANK, 0)
    dev.set_selector(0, 1, Source.BANK, 1)
    _random_luts(dev, 0, rng)
    dev.commit()
    dev.vblank()
    return dev


def _random_luts(dev: Device, processor: int, rng: np.random.Generator, pair: bool = False) -> None:
    """Random input LUTs (well inside the ALU's range) and output LUTs for ``processor``
    (``pair``: input LUTs of 65,536 entries, for a bank-pair path)."""
    for path in (0, 1):
        values = rng.integers(-3000, 3000, 65536 if pair else 256).astype("<i2")
        dev.load_lut(LutKind.INPUT, processor, path, 0, values.tobytes())
    for channel in range(3):
        dev.load_lut(
            LutKind.OUTPUT,
            processor,
            channel,
            0,
            rng.integers(0, 256, 8192, dtype=np.uint8).tobytes(),
        )


def _touch_bank(dev: Device, counter: list[int]) -> None:
    """Change one byte of input bank 0 (invalidates the frame and the cached key)."""
    counter[0] += 1
    dev.load_bank(0, 0, bytes([counter[0] % 256]))


def _rewrite_bank(dev: Device, counter: list[int]) -> None:
    """Rewrite the whole of input bank 0 (the cached key must be rebuilt)."""
    counter[0] += 1
    data = dev.read_bank(0, 0, dev.profile.width * dev.profile.height)
    dev.load_bank(0, 0, bytes([counter[0] % 256]) + data[1:])


def _settle(dev: Device, counter: list[int]) -> None:
    """A whole-bank rewrite and its frame, then a one-byte write: the next frame is the
    first one after the rewrite that has no rebuild of its own."""
    _rewrite_bank(dev, counter)
    dev.frame()
    _touch_bank(dev, counter)


def _new_frame(dev: Device, counter: list[int]) -> None:
    """A one-byte write, then the new frame computed (so only its RGB copy is left)."""
    _touch_bank(dev, counter)
    dev.frame()


def _touch_lut(dev: Device, counter: list[int]) -> None:
    """Commit a changed output LUT (what a sun or haze move does)."""
    counter[0] += 1
    dev.load_lut(LutKind.OUTPUT, 0, 0, 4096, bytes([counter[0] % 256]))
    dev.commit()
    dev.vblank()


class _Float32Frame:
    """Equations (3) and (4) straight in float32 NumPy, in place where NumPy allows."""

    def __init__(self, size: int, rng: np.random.Generator) -> None:
        shape = (size, size)
        n = rng.normal(size=(3,) + shape).astype(np.float32)
        n[2] = np.abs(n[2]) + 0.5
        n /= np.sqrt((n * n).sum(axis=0))
        self.normals = n
        self.albedo = rng.uniform(0, 1, (3,) + shape).astype(np.float32)
        self.depth = rng.uniform(100, 20000, shape).astype(np.float32)
        self.sun = np.array([0.3, 0.5, 0.81], dtype=np.float32)
        self.scatter = np.array([2e-4, 1.5e-4, 1e-4], dtype=np.float32)
        self.horizon = np.array([0.8, 0.85, 0.9], dtype=np.float32)
        self.cos = np.empty(shape, np.float32)
        self.tmp = np.empty(shape, np.float32)
        self.trans = np.empty(shape, np.float32)
        self.out = np.empty(shape + (3,), np.uint8)

    def __call__(self) -> npt.NDArray[np.uint8]:
        n, s, cos, tmp, t = self.normals, self.sun, self.cos, self.tmp, self.trans
        np.multiply(n[0], s[0], out=cos)  # (3): max(0, S.N)
        np.multiply(n[1], s[1], out=tmp)
        cos += tmp
        np.multiply(n[2], s[2], out=tmp)
        cos += tmp
        np.maximum(cos, 0, out=cos)
        for k in range(3):
            np.multiply(self.depth, -self.scatter[k], out=t)  # (4): exp(-Z_k D)
            np.exp(t, out=t)
            np.multiply(self.albedo[k], cos, out=tmp)  # I'_k = R_k max(0, S.N)
            tmp -= self.horizon[k]
            tmp *= t
            tmp += self.horizon[k]  # I''_k = I00 + (I' - I00) exp(-Z D)
            tmp *= 255.0
            np.clip(tmp, 0, 255, out=tmp)
            self.out[..., k] = tmp
        return self.out


def _cascade_device(size: int, rng: np.random.Generator) -> Device:
    """Processor 1 reads processor 0's G output and a third bank; LIVE 1."""
    dev = _device(size, "fast", np.random.default_rng(size))
    dev.load_bank(2, 0, rng.integers(0, 256, size * size, dtype=np.uint8).tobytes())
    dev.set_selector(1, 0, Source.PREVIOUS, 1)
    dev.set_selector(1, 1, Source.BANK, 2)
    _random_luts(dev, 1, rng)
    dev.set_display(DisplayMode.LIVE, 1)
    dev.commit()
    dev.vblank()
    return dev


#: Every program shape the station's compiler emits, as (selectors per processor, display):
#: a selector is ("bank", b, 0), ("pair", high, low) or ("prev", channel, 0).
Path = tuple[str, int, int]
SHAPES: dict[str, tuple[tuple[tuple[Path, Path], ...], int]] = {
    # paper44 / palette shading, a mult or a haze: one processor, two banks
    "two_bank": (((("bank", 0, 0), ("bank", 1, 0)),), 0),
    # linear3 (partial -> final), or a shading cascaded into a mult or haze: three banks
    "cascade": (((("bank", 0, 0), ("bank", 1, 0)), (("prev", 1, 0), ("bank", 2, 0))), 1),
    # pair88 x albedo (or the haze of a pair88 shading): a pair next to a bank
    "pair": (((("pair", 0, 1), ("bank", 2, 0)),), 0),
    # pair88 shading cascaded into a haze: a pair producer, then one more bank
    "three_bank": (((("pair", 0, 1), ("bank", 0, 0)), (("prev", 1, 0), ("bank", 2, 0))), 1),
    # pair88 x albedo cascaded into a haze: the widest chain, four banks
    "general": (((("pair", 0, 1), ("bank", 2, 0)), (("prev", 1, 0), ("bank", 3, 0))), 1),
    # ``pair`` with a pair LUT of 256 levels (a coarse shading table): ranks, two gathers
    "pair_ranked": (((("pair", 0, 1), ("bank", 2, 0)),), 0),
}
#: shapes of the ``frame[size][shape]`` report: the programs above, and a write-back pass
SHAPE_NAMES = (*SHAPES, "write_back")
_SOURCES = {"bank": Source.BANK, "pair": Source.BANK_PAIR, "prev": Source.PREVIOUS}


def shape_device(
    shape: str, size: int, engine: str = "fast", seed: int = 0, **options: int
) -> Device:
    """A device running program shape ``shape`` (``SHAPE_NAMES``) on random banks and LUTs.

    ``write_back`` is the two-bank program routed to write its G channel into bank 4;
    ``pair_ranked``'s pair LUT takes 256 distinct values (the others' random LUTs take
    about 6,000, so a pair goes through sums).
    """
    rng = np.random.default_rng(seed)
    dev = Device(get_profile("extended").with_size(size, size), engine, **options)
    for bank in range(4):
        dev.load_bank(bank, 0, rng.integers(0, 256, size * size, dtype=np.uint8).tobytes())
    processors, display = SHAPES["two_bank" if shape == "write_back" else shape]
    for p, paths in enumerate(processors):
        for path, (kind, index, index2) in enumerate(paths):
            dev.set_selector(p, path, _SOURCES[kind], index, index2)
        _random_luts(dev, p, rng, pair=any(s[0] == "pair" for s in paths))
    if shape == "pair_ranked":
        levels = rng.integers(-3000, 3000, 256).astype("<i2")
        dev.load_lut(LutKind.INPUT, 0, 0, 0, rng.choice(levels, 65536).tobytes())
    if shape == "write_back":
        dev.set_routing(0, Route.WRITEBACK, 1, 4)
    dev.set_display(DisplayMode.LIVE, display)
    dev.commit()
    dev.vblank()
    return dev


def _shape_step(dev: Device, shape: str, counter: list[int]) -> Callable[[], object]:
    """What a shape's case times: a new frame (or pass) after a one-byte write.

    The byte goes into the last bank the program reads, so the whole chain is evaluated
    again while the cached indices of the earlier banks stay valid (as after a sun move,
    which changes LUTs and keeps every bank).
    """
    bank = {"cascade": 2, "pair": 2, "three_bank": 2, "general": 3, "pair_ranked": 2}.get(shape, 0)

    def touch() -> None:
        counter[0] += 1
        dev.load_bank(bank, 0, bytes([counter[0] % 256]))

    return touch


def _measure_shapes(size: int, repeats: int) -> dict[str, dict[str, float]]:
    """``{shape: {ms, over_copy, over_two_bank}}``, each shape taking turns with the
    two-bank frame and the copy (only three devices alive at a time)."""
    src = np.ones(6 * size * size, np.uint8)
    dst = np.empty_like(src)
    counter = [0]
    out: dict[str, dict[str, float]] = {}
    base = shape_device("two_bank", size, seed=size)
    try:
        for shape in SHAPE_NAMES:
            dev = base if shape == "two_bank" else shape_device(shape, size, seed=size)
            try:
                run = (lambda d=dev: d.trigger_pass(0)) if shape == "write_back" else dev.frame
                cases: dict[str, Case] = {
                    "shape": (run, _shape_step(dev, shape, counter)),
                    "two_bank": (base.frame, _shape_step(base, "two_bank", counter)),
                    "copy": (lambda: np.copyto(dst, src), None),
                }
                times = _interleaved(cases, repeats)
            finally:
                if dev is not base:
                    dev.close()
            out[shape] = {
                "ms": statistics.median(times["shape"]),
                "over_copy": _paired(times["shape"], times["copy"]),
                "over_two_bank": _paired(times["shape"], times["two_bank"]),
                "best_over_two_bank": min(times["shape"]) / min(times["two_bank"]),
            }
    finally:
        base.close()
    return out


def _paired(num: list[float], den: list[float]) -> float:
    """Median over rounds of the ratio within a round."""
    return statistics.median(a / b for a, b in zip(num, den, strict=True))


def _measure(size: int, quick: bool) -> dict[str, object]:
    repeats = 3 if quick else (15 if size <= 1024 else 7)
    rng = np.random.default_rng(size)
    counter = [0]
    main = _device(size, "fast", rng)
    lut = _device(size, "fast", np.random.default_rng(size))
    passes = _device(size, "fast", np.random.default_rng(size))
    passes.set_routing(0, Route.WRITEBACK, 1, 3)
    passes.commit()
    passes.vblank()
    cascade = _cascade_device(size, rng)
    one = _device(size, "fast", np.random.default_rng(size), threads=1)
    two = _device(size, "fast", np.random.default_rng(size), threads=2, thread_pixels=0)
    float_frame = _Float32Frame(size, rng)
    src = np.ones(6 * size * size, np.uint8)  # 2 banks in, RGBX out
    dst = np.empty_like(src)
    src_rgb = np.ones(5 * size * size, np.uint8)  # 2 banks in, RGB out
    dst_rgb = np.empty_like(src_rgb)
    fresh = _device(size, "fast", np.random.default_rng(size))
    bank = _device(size, "fast", np.random.default_rng(size))
    settle = _device(size, "fast", np.random.default_rng(size))
    cases: dict[str, Case] = {
        "fast_ms": (main.frame, lambda: _touch_bank(main, counter)),
        "float32_ms": (float_frame, None),
        "copy_ms": (lambda: np.copyto(dst, src), None),
        "copy_rgb_ms": (lambda: np.copyto(dst_rgb, src_rgb), None),
        "fast_bank_ms": (bank.frame, lambda: _rewrite_bank(bank, counter)),
        "fast_settle_ms": (settle.frame, lambda: _settle(settle, counter)),
        "fast_lut_ms": (lut.frame, lambda: _touch_lut(lut, counter)),
        "cached_ms": (main.frame, None),
        "rgb_ms": (fresh.frame_rgb, lambda: _new_frame(fresh, counter)),
        "pass_ms": (lambda: passes.trigger_pass(0), lambda: _touch_bank(passes, counter)),
        "cascade_ms": (cascade.frame, lambda: cascade.load_bank(2, 0, bytes([counter[0] % 256]))),
        "fast_ms_1thread": (one.frame, lambda: _touch_bank(one, counter)),
        "fast_ms_2threads": (two.frame, lambda: _touch_bank(two, counter)),
    }
    try:
        times = _interleaved(cases, repeats)
    finally:
        for dev in (main, lut, passes, cascade, one, two, fresh, bank, settle):
            dev.close()
    staged = _device(size, "staged", np.random.default_rng(size))
    times["staged_ms"] = _interleaved(
        {"s": (staged.frame, None)}, max(1, repeats // 3 if size > 1024 else repeats)
    )["s"]
    # The copy again on its own, back to back: its buffers stay hot in the caches.
    times["copy_hot_ms"] = _interleaved({"c": (lambda: np.copyto(dst, src), None)}, repeats)["c"]
    result: dict[str, object] = {"pixels": float(size * size)}
    result.update({name: statistics.median(t) for name, t in times.items()})

    def ratio(num: str, den: str) -> float:
        """Median over rounds of the ratio within a round."""
        return statistics.median(a / b for a, b in zip(times[num], times[den], strict=True))

    result["speedup_vs_float32"] = ratio("float32_ms", "fast_ms")
    result["fast_over_copy"] = ratio("fast_ms", "copy_ms")
    result["fast_over_copy_rgb"] = ratio("fast_ms", "copy_rgb_ms")
    result["fast_over_copy_best"] = min(times["fast_ms"]) / min(times["copy_ms"])
    result["fast_over_copy_hot"] = statistics.median(times["fast_ms"]) / statistics.median(
        times["copy_hot_ms"]
    )
    result["lut_speedup_vs_float32"] = ratio("float32_ms", "fast_lut_ms")
    result["lut_over_copy"] = ratio("fast_lut_ms", "copy_ms")
    result["bank_over_frame"] = ratio("fast_bank_ms", "fast_ms")
    result["bank_over_frame_best"] = min(times["fast_bank_ms"]) / min(times["fast_ms"])
    result["settle_over_frame"] = ratio("fast_settle_ms", "fast_ms")
    result["cascade_over_two_bank"] = ratio("cascade_ms", "fast_ms")
    result["fast_2threads_over_copy"] = ratio("fast_ms_2threads", "copy_ms")
    # more rounds for the shapes: their fastest rounds are the figure a loaded machine
    # leaves least disturbed
    result.update(_measure_shapes(size, repeats if quick else 2 * repeats - 1))
    return result


Results = dict[str, dict[str, dict[str, Any]]]


def run(sizes: Sequence[int], quick: bool = False) -> Results:
    """Measure every size; ``{"frame": {"512": {..., "cascade": {"ms": ...}}, ...}}``."""
    return {"frame": {str(size): _measure(size, quick) for size in sizes}}


COLUMNS = [
    "fast_ms",
    "fast_bank_ms",
    "fast_settle_ms",
    "fast_lut_ms",
    "cached_ms",
    "rgb_ms",
    "cascade_ms",
    "pass_ms",
    "fast_ms_1thread",
    "fast_ms_2threads",
    "staged_ms",
    "float32_ms",
    "copy_ms",
    "copy_rgb_ms",
    "copy_hot_ms",
    "speedup_vs_float32",
    "fast_over_copy",
    "fast_over_copy_rgb",
    "fast_over_copy_best",
    "fast_over_copy_hot",
    "lut_over_copy",
    "bank_over_frame",
    "bank_over_frame_best",
    "settle_over_frame",
    "cascade_over_two_bank",
    "fast_2threads_over_copy",
]


def format_table(results: Results) -> str:
    """A readable table, one row per frame size, then the shapes' table."""
    header = ["size"] + COLUMNS
    rows = [
        [f"{size}^2"] + [f"{r[c]:.3f}" if c.endswith("_ms") else f"{r[c]:.2f}" for c in COLUMNS]
        for size, r in results["frame"].items()
    ]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    lines += ["", "program shapes: ms (x copy, x two-bank frame; fastest rounds x two-bank)"]
    sizes = list(results["frame"])
    lines.append("".join(["shape".ljust(12), *(f"{s}^2".rjust(32) for s in sizes)]))
    for shape in SHAPE_NAMES:
        cells = []
        for size in sizes:
            f = results["frame"][size][shape]
            cell = f"{f['ms']:.3f} ({f['over_copy']:.2f}, {f['over_two_bank']:.2f}; "
            cells.append(f"{cell}{f['best_over_two_bank']:.2f})".rjust(32))
        lines.append("".join([shape.ljust(12), *cells]))
    return "\n".join(lines)


def _median_us(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(1e6 * (time.perf_counter() - t0))
    return statistics.median(times)


def endpoint_figures(repeats: int = 400) -> dict[str, float]:
    """The device's own share of a round trip, in process (microseconds, medians).

    ``lut_handling_us``: ``Endpoint.receive`` of a LOAD_LUT frame of 256 input entries
    (decode, CRC, execute, encode the ACK), what the server does between its ``select``
    waking and its write; ``host_codec_us``: the host's encoding of that frame and decoding
    of its reply (the same protocol package the station uses); ``commit_us``: receiving a
    COMMIT after an output-LUT change (fast timing: the blank at once), ``frame_us``: the new
    512^2 frame computed, ``publish_us``: its one copy into a video slot.
    """
    from protocol.connection import Connection, NeedData

    from .endpoint import Endpoint

    profile = get_profile("gmr270")
    dev = Device(profile)
    endpoint = Endpoint(dev, "fast")
    host = Connection("host")
    seq = [0]
    lut = np.arange(256, dtype="<i2").tobytes()

    def frame(command: c.Command) -> bytes:
        seq[0] = (seq[0] + 1) & 0xFFFF
        return host.send(seq[0], command)

    def decode(data: bytes) -> None:
        host.receive_data(data)
        while not isinstance(host.next_event(), NeedData):
            pass

    decode(endpoint.receive(frame(c.Identify())))
    rng = np.random.default_rng(5)
    dev.load_bank(0, 0, rng.integers(0, 256, profile.width * profile.height, np.uint8).tobytes())
    frames = [frame(c.LoadLut(LutKind.INPUT, 0, 0, 0, lut)) for _ in range(repeats)]
    replies: list[bytes] = []
    handling = _median_us(lambda: replies.append(endpoint.receive(frames[len(replies)])), repeats)
    command = c.LoadLut(LutKind.INPUT, 0, 0, 0, lut)
    encode = _median_us(lambda: frame(command), repeats)
    decoding = _median_us(lambda: decode(replies.pop()), repeats)
    slot = np.empty((profile.height, profile.width, 4), np.uint8)
    commit_t: list[float] = []
    frame_t: list[float] = []
    publish_t: list[float] = []
    for i in range(max(10, repeats // 10)):
        table = bytes((j * (i + 3) // 7) % 256 for j in range(profile.output_lut_entries))
        decode(endpoint.receive(frame(c.LoadLut(LutKind.OUTPUT, 0, 0, 0, table))))
        commit = frame(c.Commit())
        t0 = time.perf_counter()
        decode(endpoint.receive(commit))
        t1 = time.perf_counter()
        rgbx = endpoint.frame_rgbx()
        t2 = time.perf_counter()
        np.copyto(slot, rgbx)
        t3 = time.perf_counter()
        commit_t.append(1e6 * (t1 - t0))
        frame_t.append(1e6 * (t2 - t1))
        publish_t.append(1e6 * (t3 - t2))
    dev.close()
    return {
        "lut_handling_us": handling,
        "host_codec_us": encode + decoding,
        "commit_us": statistics.median(commit_t),
        "frame_us": statistics.median(frame_t),
        "publish_us": statistics.median(publish_t),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument(
        "--endpoint",
        action="store_true",
        help="only the device's own share of a round trip (JSON key 'endpoint')",
    )
    args = parser.parse_args(argv)
    if args.endpoint:
        figures = {"endpoint": endpoint_figures(100 if args.quick else 400)}
        print(json.dumps(figures, indent=2))
        if args.json:
            with open(args.json, "w") as f:
                json.dump(figures, f, indent=2)
        return 0
    if any(not 1 <= s <= 4096 for s in args.sizes):
        parser.error("sizes must lie in 1..4096")
    results = run(args.sizes, args.quick)
    print(format_table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
