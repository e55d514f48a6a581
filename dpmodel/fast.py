"""The fast engine: composed tables, cached indices, cached frames, two threads on big frames.

A processor whose output depends on at most two 8-bit banks (its *key banks*, followed
through the PREVIOUS cascade) is a pure function of ``256 * bank_k0 + bank_k1``: one table
of 65,536 packed RGBX words composes its input LUTs, ALU, saturation and the three output
LUTs (and those of the processors it cascades from).  A frame is then one gather through a
cached ``intp`` index straight into the frame, which is kept as RGBX words (4 bytes a pixel,
X = 0, like an XRGB8888 framebuffer): no pass over the frame turns it into RGB (the facade
makes RGB bytes only when asked, for READ_FRAME and the CRC).  Anything wider (three or
more banks, a bank pair next to another bank) is evaluated per path with the same tables
where it can be.  Every result equals ``reference.ReferenceEngine`` byte for byte; the
property tests check it.

Facts this design rests on (DESIGN section 8): ``np.take(..., mode='clip')`` is faster than
the default, and ``mode='wrap'`` faster still where every index is known to be in range (the
frame gathers; ``'clip'`` stays where it saturates); an ``intp`` index avoids a conversion
inside every call; one packed table gathers colour in one pass; ``take`` releases the GIL,
so two threads pay on large frames (measured here: about 1.9x from 2048^2; at 1024^2 a
little with an idle second core, a loss with a busy one, so not by default; a dispatch
costs ~50 us).  The engine is not thread-safe: its caller serialises calls.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Source
from protocol.profile import Profile

from .state import Config, DeviceState

__all__ = ["FastEngine", "closure"]

U8 = npt.NDArray[np.uint8]
U32 = npt.NDArray[np.uint32]
I32 = npt.NDArray[np.int32]
IDX = npt.NDArray[np.intp]
AnyInt = npt.NDArray[np.integer[Any]]
AnyArray = npt.NDArray[Any]

_INDEX_CACHE = 4
_TABLE_CACHE = 64
_CHUNK = 1 << 16  #: pixels per step of an index rebuild (the uint16 temporary stays cached)


def closure(cfg: Config, processor: int) -> frozenset[int]:
    """The banks processor ``processor``'s output depends on (through the cascade)."""
    banks: set[int] = set()
    for sel in cfg.selectors[processor]:
        if sel.source == Source.BANK:
            banks.add(sel.index)
        elif sel.source == Source.BANK_PAIR:
            banks.update((sel.index, sel.index2))
        else:
            banks |= closure(cfg, processor - 1)
    return frozenset(banks)


def _chain_versions(state: DeviceState, processor: int) -> tuple[int, ...]:
    """Configuration versions of ``processor`` and of the processors it cascades from."""
    versions = [state.processor_versions[processor]]
    p = processor
    while p > 0 and any(sel.source == Source.PREVIOUS for sel in state.live.selectors[p]):
        p -= 1
        versions.append(state.processor_versions[p])
    return tuple(versions)


Reader = Callable[[int, int], AnyInt]  #: pixels ``lo:hi`` of one 8-bit address


def _pair_key(high: Reader, low: Reader, out: IDX, lo: int, hi: int) -> None:
    """``out[lo:hi] = 256 * high + low``, through a small uint16 temporary per chunk."""
    for start in range(lo, hi, _CHUNK):
        end = min(hi, start + _CHUNK)
        wide = np.left_shift(high(start, end), 8, dtype=np.uint16)
        np.bitwise_or(wide, low(start, end), out=wide)
        np.copyto(out[start:end], wide)


def _channels(packed: U32) -> U8:
    """The (n, 4) byte view of packed RGBX words: column c is output channel c."""
    return packed.view(np.uint8).reshape(-1, 4)


def _packed_output_lut(cfg: Config, processor: int) -> U32:
    """The three output LUTs of a processor as one table of RGBX words."""
    luts = cfg.output_luts[processor]
    rgbx = np.zeros((luts.shape[1], 4), dtype=np.uint8)
    rgbx[:, : luts.shape[0]] = luts.T
    return rgbx.view(np.uint32).ravel()


def _saturate_lookup(prof: Profile, table: U32, s: I32, shift: int) -> U32:
    """``table[(sat(s >> shift) - alu_min) >> output_shift]`` (``s`` is overwritten).

    Saturating the ALU result to ``[alu_min, alu_max]`` and adding ``-alu_min`` is the same
    as clipping the offset index to the table, which ``take(mode='clip')`` does for free.
    Dropping the ``output_shift`` low bits commutes with that clip (floor division is
    monotonic and ``alu_min`` is a multiple of ``2 ** output_shift``), so both shifts are one:
    ``(s >> (shift + output_shift)) - (alu_min >> output_shift)``, clipped.
    """
    drop = prof.output_shift
    np.right_shift(s, shift + drop, out=s)
    s -= prof.alu_min >> drop
    out: U32 = np.take(table, s, mode="clip")
    return out


def _sum_offset(prof: Profile) -> int:
    """Offset that makes every sum or difference of two input-LUT values non-negative."""
    return 1 << prof.input_lut_bits


def _open_grid(keys: tuple[int, ...]) -> dict[int, IDX]:
    """Every value 0..255 of key bank ``keys[i]`` along axis ``i`` (an open mesh)."""
    values = np.arange(256, dtype=np.intp)
    return {
        bank: values.reshape([256 if j == i else 1 for j in range(len(keys))])
        for i, bank in enumerate(keys)
    }


class FastEngine:
    """Evaluates the live state through composed tables, caching what did not change.

    Parameters
    ----------
    threads : int
        Threads for the gathers of one frame (1 disables the worker pool).
    thread_pixels : int
        Frames of at least this many pixels are split across the threads.
    """

    name = "fast"
    #: default frame size from which two threads pay: above 1024^2, where the one-pass RGBX
    #: gather gained at most ~0.5 ms from a second thread with an idle core and lost more
    #: when another process had it (a two-core machine, shared)
    THREAD_PIXELS = 1024 * 1024 + 1

    def __init__(self, threads: int = 2, thread_pixels: int = THREAD_PIXELS) -> None:
        self.threads = max(1, threads)
        self.thread_pixels = thread_pixels
        self._pool: ThreadPoolExecutor | None = None
        self._indices: OrderedDict[tuple[int, ...], tuple[tuple[int, ...], IDX]] = OrderedDict()
        self._tables: dict[tuple[object, ...], tuple[tuple[int, ...], npt.NDArray[np.generic]]] = {}
        self._frame_key: tuple[object, ...] | None = None
        self._frame: U8 | None = None

    def close(self) -> None:
        """Stop the worker threads; a later frame starts them again if needed."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    # ----------------------------------------------------------------- threads

    def _spans(self, n: int) -> list[tuple[int, int]]:
        """Non-empty pixel spans, one per thread when the frame is large enough."""
        parts = min(self.threads, n) if n >= self.thread_pixels else 1
        bounds = [n * i // parts for i in range(parts + 1)]
        return [(bounds[i], bounds[i + 1]) for i in range(parts)]

    def _run(self, n: int, work: Callable[[int, int], None]) -> list[tuple[int, int]]:
        """Run ``work(lo, hi)`` over row spans of ``n`` pixels, in parallel when large."""
        spans = self._spans(n)
        if len(spans) == 1:
            work(0, n)
            return spans
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="devicesim")
        futures = [self._pool.submit(work, lo, hi) for lo, hi in spans[1:]]
        work(*spans[0])
        for future in futures:
            future.result()
        return spans

    # ----------------------------------------------------------------- caches

    def _cached(
        self,
        state: DeviceState,
        p: int,
        key: tuple[object, ...],
        build: Callable[[], npt.NDArray[np.generic]],
    ) -> npt.NDArray[np.generic]:
        """A table of processor ``p``, rebuilt when its cascade's configuration changed."""
        version = _chain_versions(state, p)
        key = (p, *key)
        hit = self._tables.get(key)
        if hit is not None and hit[0] == version:
            return hit[1]
        if len(self._tables) > _TABLE_CACHE:
            self._tables.clear()
        table = build()
        self._tables[key] = (version, table)
        return table

    def _index(self, state: DeviceState, banks: tuple[int, ...]) -> IDX:
        """The cached ``intp`` index ``256 * bank_k0 + bank_k1`` (or ``bank_k0``).

        After bank writes only the bytes written are recomputed, when the state's write log
        still covers them (chunked bank loads between frames stay cheap).
        """
        versions = tuple(state.bank_versions[b] for b in banks)
        hit = self._indices.get(banks)
        if hit is not None:
            self._indices.move_to_end(banks)
            if hit[0] == versions:
                return hit[1]
        n = state.pixels
        spans: list[tuple[int, int]] | None = None
        if hit is not None and len(hit[1]) == n:
            index = hit[1]
            spans = []
            for bank, old in zip(banks, hit[0], strict=True):
                changed = state.changes_since(bank, old)
                if changed is None:
                    spans = None
                    break
                spans += changed
            if spans is not None and sum(hi - lo for lo, hi in spans) > n // 2:
                spans = None
        else:
            index = np.empty(n, dtype=np.intp)
        rows = [state.banks[b] for b in banks]

        def work(lo: int, hi: int) -> None:
            if len(rows) == 1:
                np.copyto(index[lo:hi], rows[0][lo:hi])
            else:
                _pair_key(lambda a, b: rows[0][a:b], lambda a, b: rows[1][a:b], index, lo, hi)

        if spans is None:
            self._run(n, work)
        else:
            for lo, hi in spans:
                work(lo, hi)
        self._indices[banks] = (versions, index)
        while len(self._indices) > _INDEX_CACHE:
            self._indices.popitem(last=False)
        return index

    # ----------------------------------------------------------------- composed tables

    def _key_table(self, state: DeviceState, p: int, keys: tuple[int, ...]) -> U32:
        """Packed RGBX output of ``p`` for every value of its key banks, flattened."""

        def build() -> U32:
            full = (256,) * len(keys)
            table = self._compose(state, p, _open_grid(keys), {})
            return np.ascontiguousarray(np.broadcast_to(table, full)).ravel()

        table = self._cached(state, p, ("key", keys), build)
        return table  # type: ignore[return-value]

    def _compose(
        self, state: DeviceState, p: int, grid: dict[int, IDX], memo: dict[int, U32]
    ) -> U32:
        """Output of ``p`` over an open grid of key-bank values (broadcast, not expanded)."""
        if p in memo:
            return memo[p]
        cfg = state.live
        addresses: list[IDX] = []
        for sel in cfg.selectors[p]:
            if sel.source == Source.BANK:
                addresses.append(grid[sel.index])
            elif sel.source == Source.BANK_PAIR:
                addresses.append(grid[sel.index] * 256 + grid[sel.index2])
            else:
                previous = self._compose(state, p - 1, grid, memo)
                channel = previous[..., np.newaxis].view(np.uint8)[..., sel.index]
                addresses.append(channel.astype(np.intp))
        table = self._alu_table(state, p, addresses[0], addresses[1])
        memo[p] = table
        return table

    def _alu_table(self, state: DeviceState, p: int, addr_a: IDX, addr_b: IDX) -> U32:
        """Packed output of ``p`` for (broadcastable) input-LUT addresses of A and B."""
        cfg = state.live
        luts = cfg.input_luts[p]
        a = luts[0][addr_a].astype(np.int32)
        b = luts[1][addr_b].astype(np.int32)
        s = a + b if cfg.alus[p].op == AluOp.ADD else a - b
        return _saturate_lookup(state.profile, self._out_lut(state, p), s, cfg.alus[p].shift)

    def _out_lut(self, state: DeviceState, p: int) -> U32:
        table = self._cached(state, p, ("out",), lambda: _packed_output_lut(state.live, p))
        return table  # type: ignore[return-value]

    def _byte_pair_table(self, state: DeviceState, p: int) -> U32:
        """Output of ``p`` over ``256 * address_A + address_B`` for two 8-bit addresses."""

        def build() -> U32:
            grid = _open_grid((0, 1))
            return self._alu_table(state, p, grid[0], grid[1]).ravel()

        table = self._cached(state, p, ("bytes",), build)
        return table  # type: ignore[return-value]

    def _sum_tables(self, state: DeviceState, p: int) -> tuple[I32, I32, U32]:
        """Input LUTs as int32 (A offset to stay non-negative) and the post-sum table."""

        offset = _sum_offset(state.profile)

        def build_a() -> I32:
            lut: I32 = state.live.input_luts[p, 0].astype(np.int32) + offset
            return lut

        def build_b() -> I32:
            lut: I32 = state.live.input_luts[p, 1].astype(np.int32)
            return lut

        def build_post() -> U32:
            s = np.arange(2 * offset, dtype=np.int32) - offset
            shift = state.live.alus[p].shift
            return _saturate_lookup(state.profile, self._out_lut(state, p), s, shift)

        a = self._cached(state, p, ("sumA",), build_a)
        b = self._cached(state, p, ("sumB",), build_b)
        post = self._cached(state, p, ("post",), build_post)
        return a, b, post  # type: ignore[return-value]

    # ----------------------------------------------------------------- evaluation

    def _gather(self, table: AnyArray, index: IDX, out: AnyArray) -> None:
        """``out = table[index]``, split across the threads on large frames.

        Every index given here lies in its table by construction (a key of the table's own
        banks, or an offset sum covered by the post-sum table), so the mode changes no
        result; ``'wrap'`` then checks least: about 1.2x faster than ``'clip'`` on an
        ``intp`` index into uint32 words (NumPy 2.4 here), and ``'raise'`` is far slower.
        """

        def work(lo: int, hi: int) -> None:
            np.take(table, index[lo:hi], out=out[lo:hi], mode="wrap")

        self._run(len(index), work)

    def _packed(self, state: DeviceState, p: int, memo: dict[int, U32]) -> U32:
        """Per-pixel packed RGBX output of processor ``p`` on the live state."""
        if p in memo:
            return memo[p]
        cfg = state.live
        deps = closure(cfg, p)
        out = np.empty(state.pixels, dtype=np.uint32)
        if len(deps) <= 2:
            keys = tuple(sorted(deps))
            self._gather(self._key_table(state, p, keys), self._index(state, keys), out)
        else:
            self._packed_general(state, p, memo, out)
        memo[p] = out
        return out

    def _address(self, state: DeviceState, p: int, path: int, memo: dict[int, U32]) -> U8 | IDX:
        sel = state.live.selectors[p][path]
        if sel.source == Source.BANK:
            row: U8 = state.banks[sel.index]
            return row
        if sel.source == Source.PREVIOUS:
            return _channels(self._packed(state, p - 1, memo))[:, sel.index]
        return self._index(state, (sel.index, sel.index2))

    def _byte_reader(
        self, state: DeviceState, p: int, path: int, memo: dict[int, U32]
    ) -> Callable[[int, int], U8] | None:
        """Reads the 8-bit address of a path pixels ``lo:hi`` at a time; None for a pair.

        A PREVIOUS path whose processor has at most two key banks gathers that processor's
        channel straight from its composed table, so its RGBX output is never built.
        """
        sel = state.live.selectors[p][path]
        if sel.source == Source.BANK:
            row: U8 = state.banks[sel.index]
            return lambda lo, hi: row[lo:hi]
        if sel.source == Source.BANK_PAIR:
            return None
        deps = closure(state.live, p - 1)
        if len(deps) > 2:
            channel: U8 = _channels(self._packed(state, p - 1, memo))[:, sel.index]
            return lambda lo, hi: channel[lo:hi]
        keys = tuple(sorted(deps))
        table = self._channel_table(state, p - 1, keys, sel.index)
        index = self._index(state, keys)
        return lambda lo, hi: np.take(table, index[lo:hi], mode="wrap")  # in range

    def _channel_table(self, state: DeviceState, p: int, keys: tuple[int, ...], channel: int) -> U8:
        def build() -> U8:
            out: U8 = np.ascontiguousarray(_channels(self._key_table(state, p, keys))[:, channel])
            return out

        table = self._cached(state, p, ("channel", keys, channel), build)
        return table  # type: ignore[return-value]

    def _byte_key(self, state: DeviceState, p: int, memo: dict[int, U32]) -> IDX | None:
        """``256 * address_A + address_B`` when both paths have 8-bit addresses."""
        read_a = self._byte_reader(state, p, 0, memo)
        read_b = self._byte_reader(state, p, 1, memo)
        if read_a is None or read_b is None:
            return None
        n = state.pixels
        key = np.empty(n, dtype=np.intp)
        self._run(n, lambda lo, hi: _pair_key(read_a, read_b, key, lo, hi))
        return key

    def _packed_general(self, state: DeviceState, p: int, memo: dict[int, U32], out: U32) -> None:
        """Output of a processor reading three or more banks: per path, then one gather."""
        key = self._byte_key(state, p, memo)
        if key is not None:
            self._gather(self._byte_pair_table(state, p), key, out)
            return
        addr_a = self._address(state, p, 0, memo)
        addr_b = self._address(state, p, 1, memo)
        lut_a, lut_b, post = self._sum_tables(state, p)
        s = np.take(lut_a, addr_a, mode="clip")
        b = np.take(lut_b, addr_b, mode="clip")
        if state.live.alus[p].op == AluOp.ADD:
            np.add(s, b, out=s)
        else:
            np.subtract(s, b, out=s)
        self._gather(post, s.astype(np.intp), out)

    def channel(self, state: DeviceState, processor: int, channel: int) -> U8:
        """Output channel ``channel`` of ``processor`` (what a write-back pass stores)."""
        deps = closure(state.live, processor)
        if len(deps) <= 2:  # one gather from the channel's own 8-bit table
            keys = tuple(sorted(deps))
            out = np.empty(state.pixels, dtype=np.uint8)
            table = self._channel_table(state, processor, keys, channel)
            self._gather(table, self._index(state, keys), out)
            return out
        packed = self._packed(state, processor, {})
        return np.ascontiguousarray(_channels(packed)[:, channel])

    def frame_rgbx(self, state: DeviceState) -> U8:
        """The displayed frame as (height, width, 4) RGBX bytes (X = 0), read-only.

        Recomputed only if its configuration or banks changed; a new frame is a new array,
        so a frame handed out earlier never changes under its holder.
        """
        display = state.live.display
        chain: tuple[int, ...] = ()
        if display.mode == DisplayMode.LIVE:
            deps: tuple[int, ...] = tuple(sorted(closure(state.live, display.processor)))
            chain = _chain_versions(state, display.processor)
        else:
            deps = tuple(sorted(set(display.banks)))
        key = (display, chain, tuple(state.bank_versions[b] for b in deps))
        if self._frame is not None and key == self._frame_key:
            return self._frame
        if display.mode == DisplayMode.LIVE:
            words = self._packed(state, display.processor, {})  # gathered into the frame
        else:
            words = np.zeros(state.pixels, dtype=np.uint32)
            planes = _channels(words)
            for c, b in enumerate(display.banks):
                planes[:, c] = state.banks[b]
        prof = state.profile
        frame = _channels(words).reshape(prof.height, prof.width, 4)
        frame.flags.writeable = False
        self._frame_key, self._frame = key, frame
        return frame
