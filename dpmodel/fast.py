"""The fast engine: composed tables, cached indices, chains of two-key gathers, threads.

A processor whose output depends on at most two 8-bit banks (its *key banks*, followed
through the PREVIOUS cascade) is a pure function of ``256 * bank_k0 + bank_k1``: one table
of 65,536 packed RGBX words composes its input LUTs, ALU, saturation and the three output
LUTs (and those of the processors it cascades from).  A frame is then one gather through a
cached ``intp`` index straight into the frame, which is kept as RGBX words (4 bytes a pixel,
X = 0, like an XRGB8888 framebuffer).

Anything wider is a *chain* of such gathers, evaluated a block of pixels at a time so that
every intermediate stays in the core's cache:

- two 8-bit addresses (a bank, or the previous processor's channel): the key
  ``256 * A + B`` is built in a uint16 block (the previous processor's channel gathered
  straight from its own composed table, already shifted), then one gather through the
  processor's 65,536-entry table: a cascade of three banks costs two gathers;
- a bank pair next to anything: both input-LUT values are gathered (a previous channel's
  table composed with the LUT), less their smallest values, summed, and one gather through
  a post-sum table over just the sums the two LUTs can make does the shift, saturation
  and output LUTs.

A whole-bank rewrite rebuilds a cached index in the same block loop as the frame's gather
(the block's index is still in cache when it is read), in place and threaded.  Frames are
gathered into a buffer recycled from the frame before last when nobody holds it any more
(a fresh 64 MB array costs its page faults: about 10 ms on top of a 16 ms gather at
4096^2, measured here).  A write-back pass gathers straight into its bank.  A change of
output LUTs alone (a haze move, a tone curve) reuses the output-LUT entry of every key
and rebuilds a composed table with one small gather.

Every result equals ``reference.ReferenceEngine`` byte for byte; the property tests check it.

Facts this design rests on (DESIGN section 8): ``np.take`` is fastest with ``mode='wrap'``
where every index is known to be in range, and with an ``intp`` index (a uint16 index is
converted inside the call: cheap on a cached block, a whole extra pass on a frame); one
packed table gathers colour in one pass; ``take`` releases the GIL, so two threads pay on
large frames (about 1.9x from 2048^2; at 1024^2 a loss with a busy second core, so not by
default; a dispatch costs ~50 us).  The engine is not thread-safe: its caller serialises.
"""

from __future__ import annotations

import sys
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Source
from protocol.profile import Profile

from .state import Alu, Config, DeviceState, Selector

__all__ = ["FastEngine", "closure"]

U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
U32 = npt.NDArray[np.uint32]
I32 = npt.NDArray[np.int32]
IDX = npt.NDArray[np.intp]
AnyInt = npt.NDArray[np.integer[Any]]
AnyArray = npt.NDArray[Any]

_INDEX_CACHE = 4
_TABLE_CACHE = 96
_ENTRIES_CACHE = 8
#: pixels per block of a chain: a uint16 key, an intp sum and their inputs stay in L2
BLOCK_PIXELS = 1 << 15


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


def _open_grid(keys: tuple[int, ...]) -> dict[int, IDX]:
    """Every value 0..255 of key bank ``keys[i]`` along axis ``i`` (an open mesh)."""
    values = np.arange(256, dtype=np.intp)
    return {
        bank: values.reshape([256 if j == i else 1 for j in range(len(keys))])
        for i, bank in enumerate(keys)
    }


# --------------------------------------------------------------------- evaluation plans
#
# A plan says how to compute, for pixels lo:hi, the index into a processor's final table;
# every table is built when the plan is made, so running a block is NumPy calls only.


class _Scratch:
    """Per-thread block buffers, one set per (node, slot)."""

    def __init__(self, block: int) -> None:
        self.block = block
        self._buffers: dict[tuple[int, str], AnyArray] = {}

    def get(self, owner: object, slot: str, dtype: type[np.generic], n: int) -> AnyArray:
        key = (id(owner), slot)
        buf = self._buffers.get(key)
        if buf is None or buf.dtype != dtype:
            buf = self._buffers[key] = np.empty(self.block, dtype=dtype)
        return buf[:n]


def _wide(index: AnyInt, scratch: _Scratch, owner: object) -> AnyInt:
    """``index`` as intp, through a block buffer: ``take`` converts any other index type
    itself, but into a new array on every call, which made a chain half as fast again."""
    if index.dtype == np.intp:
        return index
    out = scratch.get(owner, "wide", np.intp, len(index))
    np.copyto(out, index)
    return out


@dataclass(eq=False)
class _Keyed:
    """A processor of at most two key banks: one gather through their cached index."""

    table: U32
    source: IDX  #: the cached intp index of its key banks

    def index(self, lo: int, hi: int, scratch: _Scratch) -> AnyInt:
        return self.source[lo:hi]


@dataclass(eq=False)
class _Gathered:
    """An 8-bit or LUT value per pixel: ``table[node's index]`` (a derived table)."""

    node: _Node
    table: AnyArray

    def into(self, lo: int, hi: int, scratch: _Scratch, out: AnyArray) -> AnyArray:
        index = _wide(self.node.index(lo, hi, scratch), scratch, self)
        np.take(self.table, index, out=out, mode="wrap")
        return out


@dataclass(eq=False)
class _Bytes:
    """Two 8-bit addresses: ``key = 256 * high + low`` into the 65,536-entry table."""

    table: U32
    high: U8 | _Gathered  #: a bank row, or a previous channel gathered shifted (<< 8)
    low: U8 | _Gathered

    def index(self, lo: int, hi: int, scratch: _Scratch) -> AnyInt:
        n = hi - lo
        key: U16 = scratch.get(self, "key", np.uint16, n)
        if isinstance(self.high, _Gathered):
            self.high.into(lo, hi, scratch, key)
        else:
            np.left_shift(self.high[lo:hi], 8, out=key, dtype=np.uint16)
        if isinstance(self.low, _Gathered):
            low = self.low.into(lo, hi, scratch, scratch.get(self, "low", np.uint16, n))
            np.bitwise_or(key, low, out=key)
        else:
            np.bitwise_or(key, self.low[lo:hi], out=key)
        return key


@dataclass(eq=False)
class _Sum:
    """A bank pair involved: ``(lut_A[a] - low_A) + (+-lut_B[b] - low_B)`` into the post-sum
    table."""

    table: U32
    a: _Gathered | tuple[AnyArray, AnyInt]  #: (LUT values as int32, address row or index)
    b: _Gathered | tuple[AnyArray, AnyInt]

    @staticmethod
    def _value(
        term: _Gathered | tuple[AnyArray, AnyInt],
        lo: int,
        hi: int,
        scratch: _Scratch,
        out: I32,
    ) -> I32:
        if isinstance(term, _Gathered):
            term.into(lo, hi, scratch, out)
        else:
            index = _wide(term[1][lo:hi], scratch, term)
            np.take(term[0], index, out=out, mode="wrap")
        return out

    def index(self, lo: int, hi: int, scratch: _Scratch) -> AnyInt:
        n = hi - lo
        key = self._value(self.a, lo, hi, scratch, scratch.get(self, "a", np.int32, n))
        b = self._value(self.b, lo, hi, scratch, scratch.get(self, "b", np.int32, n))
        np.add(key, b, out=key)
        return key


_Node = _Keyed | _Bytes | _Sum


@dataclass
class _Rebuild:
    """A cached index to rebuild block by block inside the loop of the gather that reads it."""

    index: IDX
    high: U8
    low: U8 | None  #: None: a one-bank index, the bank's bytes widened
    done: bool = field(default=False)

    def block(self, lo: int, hi: int, scratch: _Scratch) -> None:
        if self.low is None:
            np.copyto(self.index[lo:hi], self.high[lo:hi])
            return
        wide: U16 = scratch.get(self, "wide", np.uint16, hi - lo)
        np.left_shift(self.high[lo:hi], 8, out=wide, dtype=np.uint16)
        np.bitwise_or(wide, self.low[lo:hi], out=wide)
        np.copyto(self.index[lo:hi], wide)


class FastEngine:
    """Evaluates the live state through composed tables, caching what did not change.

    Parameters
    ----------
    threads : int
        Threads for the gathers of one frame (1 disables the worker pool).
    thread_pixels : int
        Frames of at least this many pixels are split across the threads.
    block_pixels : int
        Pixels per block of a chain of gathers or an index rebuild.
    """

    name = "fast"
    #: default frame size from which two threads pay: above 1024^2, where the one-pass RGBX
    #: gather gained at most ~0.5 ms from a second thread with an idle core and lost more
    #: when another process had it (a two-core machine, shared)
    THREAD_PIXELS = 1024 * 1024 + 1

    def __init__(
        self,
        threads: int = 2,
        thread_pixels: int = THREAD_PIXELS,
        block_pixels: int = BLOCK_PIXELS,
    ) -> None:
        self.threads = max(1, threads)
        self.thread_pixels = thread_pixels
        self.block_pixels = max(1, block_pixels)
        self._pool: ThreadPoolExecutor | None = None
        self._indices: OrderedDict[tuple[int, ...], tuple[tuple[int, ...], IDX]] = OrderedDict()
        self._tables: dict[tuple[object, ...], tuple[tuple[int, ...], npt.NDArray[np.generic]]] = {}
        self._rebuilds: list[_Rebuild] = []
        self._entries: dict[
            tuple[int, tuple[int, ...]], tuple[tuple[Selector, ...], Alu, AnyArray, IDX]
        ] = {}
        self._frame_key: tuple[object, ...] | None = None
        self._frame: U8 | None = None
        self._spare: list[U32] = []  # frame buffers that may be reused when nobody holds them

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

    def _run(self, n: int, work: Callable[[int, int], None]) -> None:
        """Run ``work(lo, hi)`` over row spans of ``n`` pixels, in parallel when large."""
        spans = self._spans(n)
        if len(spans) == 1:
            work(0, n)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="devicesim")
        futures = [self._pool.submit(work, lo, hi) for lo, hi in spans[1:]]
        try:
            work(*spans[0])
        finally:
            for future in futures:
                future.result()

    def _execute(self, node: _Node, table: AnyArray, out: AnyArray) -> None:
        """``out[i] = table[node's index at i]`` for every pixel, pending rebuilds first.

        A cached index that is already valid and has no chain behind it is gathered a whole
        span at a time; anything else goes block by block.
        """
        rebuilds = [r for r in self._rebuilds if not r.done]
        n = len(out)
        block = self.block_pixels
        whole: AnyInt | None = None
        if isinstance(node, _Keyed) and not rebuilds:
            whole = node.source

        def work(lo: int, hi: int) -> None:
            if whole is not None:
                np.take(table, whole[lo:hi], out=out[lo:hi], mode="wrap")
                return
            scratch = _Scratch(min(block, hi - lo))
            for start in range(lo, hi, block):
                end = min(hi, start + block)
                for rebuild in rebuilds:
                    rebuild.block(start, end, scratch)
                index = _wide(node.index(start, end, scratch), scratch, node)
                np.take(table, index, out=out[start:end], mode="wrap")

        self._run(n, work)
        for rebuild in rebuilds:
            rebuild.done = True
        self._rebuilds = [r for r in self._rebuilds if not r.done]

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
        """The cached ``intp`` key-bank address of every pixel: ``256 * bank_k0 + bank_k1``
        (or ``bank_k0``), the fastest index to gather through.

        The index is updated where
        the state's write log says bytes changed, when that is less than half of it; else it
        is rebuilt in place, block by block inside the next gather that reads it.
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
        rebuild = _Rebuild(index, rows[0], rows[-1] if len(rows) == 2 else None)
        self._rebuilds = [r for r in self._rebuilds if r.index is not index]
        if spans is None:
            self._rebuilds.append(rebuild)
        else:
            scratch = _Scratch(self.block_pixels)
            for lo, hi in spans:
                for start in range(lo, hi, self.block_pixels):
                    rebuild.block(start, min(hi, start + self.block_pixels), scratch)
        self._indices[banks] = (versions, index)
        while len(self._indices) > _INDEX_CACHE:
            self._indices.popitem(last=False)  # a pending rebuild of it still runs: harmless
        return index

    # ----------------------------------------------------------------- composed tables

    def _key_table(self, state: DeviceState, p: int, keys: tuple[int, ...]) -> U32:
        """Packed RGBX output of ``p`` for every value of its key banks, flattened."""

        def build() -> U32:
            full = (256,) * len(keys)
            if all(sel.source != Source.PREVIOUS for sel in state.live.selectors[p]):
                entries: U32 = np.take(self._out_lut(state, p), self._alu_entries(state, p, keys))
                return entries
            table = self._compose(state, p, _open_grid(keys), {})
            return np.ascontiguousarray(np.broadcast_to(table, full)).ravel()

        table = self._cached(state, p, ("key", keys), build)
        return table  # type: ignore[return-value]

    def _alu_entries(self, state: DeviceState, p: int, keys: tuple[int, ...]) -> IDX:
        """The output-LUT entry for every value of the key banks of a processor reading
        banks only, kept while its input LUTs, selectors and ALU stay the same: a change of
        its output LUTs alone (a haze change, a tone curve) is then one small gather."""
        cfg = state.live
        sels, alu = tuple(cfg.selectors[p]), cfg.alus[p]
        hit = self._entries.get((p, keys))
        if hit is not None:
            old_sels, old_alu, old_luts, entries = hit
            if old_sels == sels and old_alu == alu and np.array_equal(old_luts, cfg.input_luts[p]):
                return entries
        grid = _open_grid(keys)
        addresses: list[IDX] = []
        for sel in sels:
            if sel.source == Source.BANK:
                addresses.append(grid[sel.index])
            else:
                addresses.append(grid[sel.index] * 256 + grid[sel.index2])
        a = cfg.input_luts[p, 0][addresses[0]].astype(np.int32)
        b = cfg.input_luts[p, 1][addresses[1]].astype(np.int32)
        s = a + b if alu.op == AluOp.ADD else a - b
        prof = state.profile
        drop = prof.output_shift
        np.right_shift(s, alu.shift + drop, out=s)  # as in _saturate_lookup, then the clip
        s -= prof.alu_min >> drop
        np.clip(s, 0, prof.output_lut_entries - 1, out=s)
        entries = np.ascontiguousarray(np.broadcast_to(s, (256,) * len(keys))).ravel()
        entries = entries.astype(np.intp)
        if len(self._entries) >= _ENTRIES_CACHE:
            self._entries.clear()
        self._entries[(p, keys)] = (sels, alu, cfg.input_luts[p].copy(), entries)
        return entries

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

    def _byte_pair_table(self, state: DeviceState, p: int, swapped: bool) -> U32:
        """Output of ``p`` over ``256 * address_A + address_B`` (``256 * B + A`` swapped)."""

        def build() -> U32:
            grid = _open_grid((0, 1))
            table = self._alu_table(state, p, grid[0], grid[1])
            return np.ascontiguousarray(table.T if swapped else table).ravel()

        table = self._cached(state, p, ("bytes", swapped), build)
        return table  # type: ignore[return-value]

    def _post_table(self, state: DeviceState, p: int, low: int, span: int) -> U32:
        """Output of ``p`` over ``s - low`` for every sum ``s`` in ``low .. low + span``.

        Only the sums the two LUTs can make are covered (their value ranges, not the whole
        16-bit range), so the table is as small as the LUTs allow and stays in cache.
        """

        def build() -> U32:
            s = np.arange(span + 1, dtype=np.int32) + np.int32(low)
            shift = state.live.alus[p].shift
            return _saturate_lookup(state.profile, self._out_lut(state, p), s, shift)

        table = self._cached(state, p, ("post", low, span), build)
        return table  # type: ignore[return-value]

    def _derived(
        self,
        state: DeviceState,
        owner: int,
        name: tuple[object, ...],
        build: Callable[[], AnyArray],
    ) -> AnyArray:
        return self._cached(state, owner, ("derived", *name), build)

    # ----------------------------------------------------------------- plans

    def _plan(self, state: DeviceState, p: int) -> _Node:
        """How processor ``p``'s final-table index is computed (tables built here)."""
        cfg = state.live
        deps = closure(cfg, p)
        if len(deps) <= 2:
            keys = tuple(sorted(deps))
            return _Keyed(self._key_table(state, p, keys), self._index(state, keys))
        sels = cfg.selectors[p]
        if all(sel.source != Source.BANK_PAIR for sel in sels):
            high = self._byte_source(state, p, 0, shifted=True)
            low = self._byte_source(state, p, 1, shifted=False)
            swapped = not isinstance(high, _Gathered) and isinstance(low, _Gathered)
            if swapped:  # a gathered channel goes high: it lands shifted, the bank is OR-ed
                high = self._byte_source(state, p, 1, shifted=True)
                low = self._byte_source(state, p, 0, shifted=False)
            return _Bytes(self._byte_pair_table(state, p, swapped), high, low)
        a, low_a, span_a = self._lut_term(state, p, 0)
        b, low_b, span_b = self._lut_term(state, p, 1)
        return _Sum(self._post_table(state, p, low_a + low_b, span_a + span_b), a, b)

    def _byte_source(self, state: DeviceState, p: int, path: int, shifted: bool) -> U8 | _Gathered:
        """The 8-bit address of a BANK or PREVIOUS path: the row, or the channel gathered."""
        sel = state.live.selectors[p][path]
        if sel.source == Source.BANK:
            row: U8 = state.banks[sel.index]
            return row
        node = self._plan(state, p - 1)
        channel = sel.index

        def build() -> AnyArray:
            values = _channels(node.table)[:, channel].astype(np.uint16)
            return values << 8 if shifted else values

        return _Gathered(node, self._derived(state, p, (_kind(node), channel, shifted), build))

    def _lut_term(
        self, state: DeviceState, p: int, path: int
    ) -> tuple[_Gathered | tuple[AnyArray, AnyInt], int, int]:
        """A path's input-LUT value (negated on B for SUB) as int32, less its smallest value:
        ``(term, smallest, largest - smallest)``.

        The table is cached with the two figures in front of it (``[low, span, values...]``)
        and gathered through a view that skips them.
        """
        cfg = state.live
        sel = cfg.selectors[p][path]
        sign = -1 if path == 1 and cfg.alus[p].op == AluOp.SUB else 1
        lut = cfg.input_luts[p, path]

        def as_values(addresses: AnyInt) -> I32:
            values: I32 = lut[addresses].astype(np.int32) * np.int32(sign)
            low = int(values.min())
            values -= np.int32(low)
            packed: I32 = np.concatenate((np.array([low, int(values.max())], np.int32), values))
            return packed

        def split(packed: AnyArray) -> tuple[AnyArray, int, int]:
            return packed[2:], int(packed[0]), int(packed[1])

        if sel.source == Source.PREVIOUS:
            node = self._plan(state, p - 1)
            channel = sel.index

            def build() -> AnyArray:
                return as_values(_channels(node.table)[:, channel])

            table, low, span = split(
                self._derived(state, p, ("lut", _kind(node), path, channel), build)
            )
            return _Gathered(node, table), low, span
        if sel.source == Source.BANK:
            addresses: AnyInt = state.banks[sel.index]
            size = state.profile.input_lut_entries
        else:
            addresses = self._index(state, (sel.index, sel.index2))
            size = state.profile.pair_lut_entries
        values, low, span = split(
            self._derived(state, p, ("lutdirect", path, size), lambda: as_values(np.arange(size)))
        )
        return (values, addresses), low, span

    # ----------------------------------------------------------------- outputs

    def _new_words(self, n: int) -> U32:
        """A frame buffer: the frame before last's when no one holds it, else a new one."""
        for i in range(len(self._spare)):  # (enumerate's reused tuple would hold one more)
            buf = self._spare[i]
            # references: the list, ``buf`` and getrefcount's argument; any view adds one
            if len(buf) == n and sys.getrefcount(buf) <= 3:
                del self._spare[i]
                return buf
        return np.empty(n, dtype=np.uint32)

    def _keep_words(self, words: U32) -> None:
        self._spare = [b for b in self._spare if len(b) == len(words)][-1:] + [words]

    def channel(self, state: DeviceState, processor: int, channel: int) -> U8:
        """Output channel ``channel`` of ``processor`` (what a write-back pass stores)."""
        out = np.empty(state.pixels, dtype=np.uint8)
        self._channel_into(state, processor, channel, out)
        return out

    def _channel_into(self, state: DeviceState, p: int, channel: int, out: U8) -> None:
        node = self._plan(state, p)

        def build() -> AnyArray:
            return np.ascontiguousarray(_channels(node.table)[:, channel])

        table = self._derived(state, p, ("channel", _kind(node), channel), build)
        self._execute(node, table, out)

    def write_back(self, state: DeviceState, processor: int, channel: int, bank: int) -> None:
        """A write-back pass: channel ``channel`` of ``processor`` gathered into ``bank``.

        Every output pixel depends on its own input pixels only, and each block is read
        before it is written, so the pass may read the bank it writes.
        """
        self._channel_into(state, processor, channel, state.banks.writable(bank))
        state.bank_written(bank)

    def frame_rgbx(self, state: DeviceState) -> U8:
        """The displayed frame as (height, width, 4) RGBX bytes (X = 0), read-only.

        Recomputed only if its configuration or banks changed; a new frame is a new array
        (or a recycled one no one holds), so a frame handed out never changes under its
        holder.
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
        self._frame = None  # the old frame's buffer may be recycled below if no one else has it
        words = self._new_words(state.pixels)
        if display.mode == DisplayMode.LIVE:
            node = self._plan(state, display.processor)
            self._execute(node, node.table, words)
        else:
            words.fill(0)
            planes = _channels(words)
            for c, b in enumerate(display.banks):
                planes[:, c] = state.banks[b]
        self._keep_words(words)
        prof = state.profile
        frame = _channels(words).reshape(prof.height, prof.width, 4)
        frame.flags.writeable = False
        self._frame_key, self._frame = key, frame
        return frame


def _kind(node: _Node) -> tuple[object, ...]:
    """What a node's index means, for keying the tables derived from its final table."""
    if isinstance(node, _Keyed):
        return ("key", len(node.table))
    if isinstance(node, _Bytes):
        return ("bytes", isinstance(node.high, _Gathered) and not isinstance(node.low, _Gathered))
    return ("sum",)
