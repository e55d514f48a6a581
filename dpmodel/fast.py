"""The fast engine: composed tables, cached 16-bit keys, chains of two-key gathers, threads.

A processor whose output depends on at most two 8-bit banks (its *key banks*, followed
through the PREVIOUS cascade) is a pure function of ``256 * bank_k0 + bank_k1``: one table
of 65,536 packed RGBX words composes its input LUTs, ALU, saturation and the three output
LUTs (and those of the processors it cascades from).  A frame is then one gather of RGBX
words (4 bytes a pixel, X = 0, like an XRGB8888 framebuffer) through the cached 16-bit key
of its two banks (or one bank's own bytes), a block of pixels at a time.

Anything wider is a *chain* of such gathers, evaluated in the same blocks so that every
intermediate stays in the core's cache:

- two 8-bit addresses (a bank, or the previous processor's channel): the key
  ``256 * A + B`` is built in a uint16 block (the previous processor's channel gathered
  straight from its own composed table, already shifted), then one gather through the
  processor's 65,536-entry table: a cascade of three banks costs two gathers;
- a bank pair next to an 8-bit address, when the pair's input LUT takes at most 256
  distinct values (after clipping those that saturate the ALU whatever the other operand):
  the pair's key is gathered into the *rank* of its value, shifted, and the rank and the
  other byte key a 65,536-entry table, so this is two gathers as well;
- any other bank pair: both input-LUT values are gathered (a previous channel's table
  composed with the LUT) less their smallest values, summed (in uint16 when the sums fit),
  and one gather through a post-sum table over just the sums the two LUTs can make does
  the shift, saturation and output LUTs.

Every table is built from 65,536 entries at most, once per configuration of the processors
involved (a sun move rebuilds tables, never per-pixel state).  The cached 16-bit key of a
bank pair is updated where the state's write log says bytes changed; a whole-bank rewrite
rebuilds it in place inside the block loop of the next gather that reads it (one pass:
the block's key is still in cache when it is gathered through), threaded like the gather.
On large frames (``WIDE_PIXELS``) the key a single gather reads is also kept widened to
``intp``, written by the first frame after a rewrite that has no rebuild of its own.
Frames are gathered into a buffer recycled from the frame before last when nobody holds it
any more (a fresh 64 MB array costs its page faults: about 10 ms on top of a 16 ms gather
at 4096^2).  A write-back pass gathers straight into its bank.  A change of output LUTs
alone (a haze move, a tone curve) reuses the output-LUT entry of every key and rebuilds a
composed table with one small gather.

Every result equals ``reference.ReferenceEngine`` byte for byte; the property tests check it.

Facts this design rests on (DESIGN section 8): ``np.take`` is fastest with ``mode='wrap'``
where every index is known to be in range, and with an ``intp`` index, which a block's key
is widened into (in cache) just before its gather (``ndarray.take``: ``np.take`` adds ~1 us
a call); a 2-byte key writes a quarter of the memory of a cached ``intp`` one, which on a
whole-bank rewrite at 4096^2 was 30 ms against 48 ms (the frame: 18 ms); one packed table
gathers colour in one pass; ``take`` releases the GIL, so two threads pay on large frames
(about 1.9x from 2048^2; at 1024^2 a loss with a busy second core, so not by default; a
dispatch costs ~50 us).  The engine is not thread-safe: its caller serialises.
"""

from __future__ import annotations

import sys
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Source
from protocol.profile import Profile

from .state import Alu, Config, DeviceState, Selector

__all__ = ["FastEngine", "closure", "RANKS"]

U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
U32 = npt.NDArray[np.uint32]
I32 = npt.NDArray[np.int32]
IDX = npt.NDArray[np.intp]
AnyInt = npt.NDArray[np.integer[Any]]
AnyArray = npt.NDArray[Any]
Key = U8 | U16  #: a per-pixel key: a bank's own bytes, or the cached key of a bank pair

_INDEX_CACHE = 4
_TABLE_CACHE = 96
_ENTRIES_CACHE = 8
#: pixels per block of a chain: a uint16 key, its intp widening and their inputs stay in L2
BLOCK_PIXELS = 1 << 15
#: distinct (clipped) values of a pair's input LUT up to which the pair goes through ranks
RANKS = 256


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


def _unsaturated(values: I32, shift: int, other: I32, prof: Profile) -> I32:
    """``values`` clipped to where their sum with some value of ``other`` can still escape
    the ALU's saturation: a value beyond gives ``alu_max`` (or ``alu_min``) after
    ``sat((v + o) >> shift)`` for every ``o`` in ``other``, as the clipped value does."""
    top = (prof.alu_max << shift) - int(other.min())
    bottom = ((prof.alu_min + 1) << shift) - 1 - int(other.max())
    out: I32 = np.clip(values, bottom, top)
    return out


def _ranks(values: I32, limit: int) -> tuple[I32, I32] | None:
    """``(rank of every value, the distinct values ascending)``, or None beyond ``limit``
    distinct values (a histogram over the values' span: no sort)."""
    low = int(values.min())
    present = np.bincount(values - low) > 0
    distinct = np.flatnonzero(present)
    if len(distinct) > limit:
        return None
    rank = (np.cumsum(present, dtype=np.int32) - 1)[values - low]
    return rank.astype(np.int32), (distinct + low).astype(np.int32)


# --------------------------------------------------------------------- evaluation plans
#
# A plan says how to compute, for pixels lo:hi, the index into a processor's final table;
# every table is built when the plan is made, so running a block is NumPy calls only.


class _Scratch:
    """One thread's block buffers, handed out per (node, slot) for one frame and kept for
    the next: a fresh buffer costs its page faults on every frame (~100 us at 512^2)."""

    def __init__(self) -> None:
        self._pool: dict[np.dtype[Any], list[AnyArray]] = {}
        self._given: dict[tuple[int, str], AnyArray] = {}
        self._used: dict[np.dtype[Any], int] = {}

    def reset(self) -> None:
        """A new frame: every buffer may be handed out again."""
        self._given.clear()
        self._used.clear()

    def get(self, owner: object, slot: str, dtype: type[np.generic], n: int) -> AnyArray:
        key = (id(owner), slot)
        buf = self._given.get(key)
        if buf is None or buf.dtype != dtype or len(buf) < n:
            kind = np.dtype(dtype)
            pool = self._pool.setdefault(kind, [])
            used = self._used.get(kind, 0)
            if used == len(pool):
                pool.append(np.empty(n, dtype=kind))
            elif len(pool[used]) < n:  # as large as the blocks asked for, no larger
                pool[used] = np.empty(n, dtype=kind)
            buf = self._given[key] = pool[used]
            self._used[kind] = used + 1
        return buf[:n]


def _wide(index: AnyInt, scratch: _Scratch, owner: object) -> IDX:
    """``index`` as intp, through a block buffer: ``take`` converts any other index type
    itself, but into a new array on every call, which made a chain half as fast again."""
    if index.dtype == np.intp:
        return cast(IDX, index)
    out: IDX = scratch.get(owner, "wide", np.intp, len(index))
    np.copyto(out, index)
    return out


@dataclass(eq=False)
class _Source:
    """A per-pixel key read as it is: a bank's bytes or the cached key of a bank pair."""

    key: Key

    def index(self, lo: int, hi: int, scratch: _Scratch) -> AnyInt:
        return self.key[lo:hi]


@dataclass(eq=False)
class _Keyed(_Source):
    """A processor of at most two key banks: one gather through their key."""

    table: U32


@dataclass(eq=False)
class _Gathered:
    """An 8-bit, rank or LUT value per pixel: ``table[node's index]`` (a derived table)."""

    node: _Node | _Source
    table: AnyArray

    def into(self, lo: int, hi: int, scratch: _Scratch, out: AnyArray) -> AnyArray:
        index = _wide(self.node.index(lo, hi, scratch), scratch, self)
        self.table.take(index, out=out, mode="wrap")  # (np.take adds ~1 us a call)
        return out


@dataclass(eq=False)
class _Bytes:
    """Two 8-bit addresses: ``key = 256 * high + low`` into the 65,536-entry table."""

    table: U32
    high: U8 | _Gathered  #: a bank row, or a channel or rank gathered shifted (<< 8)
    low: U8 | _Gathered
    ranked: bool = False  #: high is a pair's rank (for keying derived tables)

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
    table (both terms and the sum in uint16 when the sums fit, else int32)."""

    table: U32
    a: _Gathered
    b: _Gathered

    def index(self, lo: int, hi: int, scratch: _Scratch) -> AnyInt:
        n = hi - lo
        dtype = self.a.table.dtype.type
        key = self.a.into(lo, hi, scratch, scratch.get(self, "a", dtype, n))
        b = self.b.into(lo, hi, scratch, scratch.get(self, "b", dtype, n))
        np.add(key, b, out=key)
        return key


_Node = _Keyed | _Bytes | _Sum


@dataclass
class _Rebuild:
    """A cached pair key to rebuild block by block inside the loop of the gather that reads
    it: ``256 * high + low`` written in place, where the gather reads it next."""

    key: U16
    high: U8
    low: U8
    done: bool = field(default=False)

    def block(self, lo: int, hi: int) -> None:
        key = self.key[lo:hi]
        np.left_shift(self.high[lo:hi], 8, out=key, dtype=np.uint16)
        np.bitwise_or(key, self.low[lo:hi], out=key)


@dataclass(eq=False)
class _KeyEntry:
    """A cached pair key: the bank versions it holds, and on large frames its ``intp``
    widening for a single gather (valid once a frame widened it after its last rebuild)."""

    versions: tuple[int, ...]
    key: U16
    wide: IDX | None = None
    wide_valid: bool = False


class FastEngine:
    """Evaluates the live state through composed tables, caching what did not change.

    Parameters
    ----------
    threads : int
        Threads for the gathers of one frame (1 disables the worker pool).
    thread_pixels : int
        Frames of at least this many pixels are split across the threads.
    block_pixels : int
        Pixels per block of a gather, a chain of gathers or a key rebuild.
    """

    name = "fast"
    #: default frame size from which two threads pay: above 1024^2, where the one-pass RGBX
    #: gather gained at most ~0.5 ms from a second thread with an idle core and lost more
    #: when another process had it (a two-core machine, shared)
    THREAD_PIXELS = 1024 * 1024 + 1
    #: default frame size from which a displayed pair key is kept widened to ``intp`` too:
    #: a single gather through it beat widening block by block by 10-15% at 4096^2 (the
    #: same at 2048^2), for 8 bytes a pixel more memory and one frame that writes them
    WIDE_PIXELS = 2048 * 2048 + 1

    def __init__(
        self,
        threads: int = 2,
        thread_pixels: int = THREAD_PIXELS,
        block_pixels: int = BLOCK_PIXELS,
        wide_pixels: int = WIDE_PIXELS,
    ) -> None:
        self.threads = max(1, threads)
        self.wide_pixels = wide_pixels
        self.thread_pixels = thread_pixels
        self.block_pixels = max(1, block_pixels)
        self._pool: ThreadPoolExecutor | None = None
        self._keys: OrderedDict[tuple[int, ...], _KeyEntry] = OrderedDict()
        self._tables: dict[tuple[object, ...], tuple[tuple[int, ...], npt.NDArray[np.generic]]] = {}
        self._rebuilds: list[_Rebuild] = []
        self._entries: dict[
            tuple[int, tuple[int, ...]], tuple[tuple[Selector, ...], Alu, AnyArray, IDX]
        ] = {}
        self._frame_key: tuple[object, ...] | None = None
        self._frame: U8 | None = None
        self._spare: list[U32] = []  # frame buffers that may be reused when nobody holds them
        self._scratch: list[_Scratch] = []  # block buffers, one set per span of a frame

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

    def _run(self, n: int, work: Callable[[int, int, _Scratch], None]) -> None:
        """Run ``work(lo, hi, scratch)`` over row spans of ``n`` pixels, in parallel when
        large, each span with its own block buffers."""
        spans = self._spans(n)
        while len(self._scratch) < len(spans):
            self._scratch.append(_Scratch())
        for scratch in self._scratch:
            scratch.reset()
        if len(spans) == 1:
            work(0, n, self._scratch[0])
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="devicesim")
        futures = [
            self._pool.submit(work, lo, hi, scratch)
            for (lo, hi), scratch in zip(spans[1:], self._scratch[1:], strict=False)
        ]
        try:
            work(*spans[0], self._scratch[0])
        finally:
            for future in futures:
                future.result()

    def _execute(self, node: _Node, table: AnyArray, out: AnyArray) -> None:
        """``out[i] = table[node's index at i]`` for every pixel, block by block, pending
        key rebuilds first in each block.

        A single gather through a pair key on a large frame goes through the key's ``intp``
        widening: in one call per span where it is valid, else widening it block by block
        (unless the key is being rebuilt: a frame after each whole-bank rewrite never
        writes the 8 bytes a pixel).
        """
        rebuilds = [r for r in self._rebuilds if not r.done]
        block = self.block_pixels
        entry = self._wide_entry(node, len(out)) if not rebuilds else None
        wide = None if entry is None else entry.wide
        valid = entry is not None and entry.wide_valid

        def keyed(lo: int, hi: int, scratch: _Scratch) -> None:
            # one gather holds no chain's buffers: blocks twice as long cost less dispatch
            assert isinstance(node, _Keyed)
            key, step = node.key, 2 * block
            if valid:
                assert wide is not None
                table.take(wide[lo:hi], out=out[lo:hi], mode="wrap")
                return
            # widened into the key's own buffer (kept), or into a block buffer
            size = min(step, hi - lo)
            buffer = scratch.get(node, "wide", np.intp, size) if wide is None else None
            for start in range(lo, hi, step):
                end = min(hi, start + step)
                if buffer is not None:
                    index = buffer[: end - start]
                else:
                    assert wide is not None
                    index = wide[start:end]
                np.copyto(index, key[start:end])
                table.take(index, out=out[start:end], mode="wrap")

        def work(lo: int, hi: int, scratch: _Scratch) -> None:
            for start in range(lo, hi, block):
                end = min(hi, start + block)
                for rebuild in rebuilds:
                    rebuild.block(start, end)
                index = _wide(node.index(start, end, scratch), scratch, node)
                table.take(index, out=out[start:end], mode="wrap")

        self._run(len(out), keyed if isinstance(node, _Keyed) and not rebuilds else work)
        if entry is not None:
            entry.wide_valid = True
        for rebuild in rebuilds:
            rebuild.done = True
        self._rebuilds = [r for r in self._rebuilds if not r.done]

    def _wide_entry(self, node: _Node, n: int) -> _KeyEntry | None:
        """The cache entry of a single gather's pair key, with room for its widening, when
        the frame is large enough for one."""
        if not isinstance(node, _Keyed) or n < self.wide_pixels or node.key.dtype != np.uint16:
            return None
        for entry in self._keys.values():
            if entry.key is node.key:
                if entry.wide is None or len(entry.wide) != n:
                    entry.wide, entry.wide_valid = np.empty(n, dtype=np.intp), False
                return entry
        return None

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

    def _key(self, state: DeviceState, banks: tuple[int, ...]) -> Key:
        """The per-pixel key of one bank (its own bytes) or of two: ``256 * bank_k0 +
        bank_k1``, cached as uint16.

        The cached key is updated where the state's write log says bytes changed, when that
        is less than half of it; else it is rebuilt in place, block by block inside the next
        gather that reads it.
        """
        if len(banks) == 1:
            return state.banks[banks[0]]
        versions = tuple(state.bank_versions[b] for b in banks)
        hit = self._keys.get(banks)
        if hit is not None:
            self._keys.move_to_end(banks)
            if hit.versions == versions:
                return hit.key
        n = state.pixels
        spans: list[tuple[int, int]] | None = None
        if hit is not None and len(hit.key) == n:
            entry = hit
            spans = []
            for bank, old in zip(banks, hit.versions, strict=True):
                changed = state.changes_since(bank, old)
                if changed is None:
                    spans = None
                    break
                spans += changed
            if spans is not None and sum(hi - lo for lo, hi in spans) > n // 2:
                spans = None
        else:
            entry = _KeyEntry(versions, np.empty(n, dtype=np.uint16))
        key = entry.key
        rebuild = _Rebuild(key, state.banks[banks[0]], state.banks[banks[1]])
        self._rebuilds = [r for r in self._rebuilds if r.key is not key]
        if spans is None:
            self._rebuilds.append(rebuild)
            entry.wide_valid = False
        else:
            for lo, hi in spans:
                rebuild.block(lo, hi)
                if entry.wide is not None and entry.wide_valid:
                    np.copyto(entry.wide[lo:hi], key[lo:hi])
        entry.versions = versions
        self._keys[banks] = entry
        while len(self._keys) > _INDEX_CACHE:
            self._keys.popitem(last=False)  # a pending rebuild of it still runs: harmless
        return key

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
        return cast(U32, table)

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
        return cast(U32, table)

    def _byte_pair_table(self, state: DeviceState, p: int, swapped: bool) -> U32:
        """Output of ``p`` over ``256 * address_A + address_B`` (``256 * B + A`` swapped)."""

        def build() -> U32:
            grid = _open_grid((0, 1))
            table = self._alu_table(state, p, grid[0], grid[1])
            return np.ascontiguousarray(table.T if swapped else table).ravel()

        table = self._cached(state, p, ("bytes", swapped), build)
        return cast(U32, table)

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
        return cast(U32, table)

    def _derived(
        self,
        state: DeviceState,
        owner: int,
        name: tuple[object, ...],
        build: Callable[[], AnyArray],
    ) -> AnyArray:
        return self._cached(state, owner, ("derived", *name), build)

    def _signed_lut(self, state: DeviceState, p: int, path: int) -> I32:
        """A path's input LUT as int32, negated on B for SUB: the term added to A."""
        cfg = state.live
        sign = -1 if path == 1 and cfg.alus[p].op == AluOp.SUB else 1
        values: I32 = cfg.input_luts[p, path].astype(np.int32) * np.int32(sign)
        return values

    # ----------------------------------------------------------------- plans

    def _plan(self, state: DeviceState, p: int) -> _Node:
        """How processor ``p``'s final-table index is computed (tables built here)."""
        cfg = state.live
        deps = closure(cfg, p)
        if len(deps) <= 2:
            keys = tuple(sorted(deps))
            return _Keyed(self._key(state, keys), self._key_table(state, p, keys))
        sels = cfg.selectors[p]
        pairs = [path for path, sel in enumerate(sels) if sel.source == Source.BANK_PAIR]
        if not pairs:
            high = self._byte_source(state, p, 0, shifted=True)
            low = self._byte_source(state, p, 1, shifted=False)
            swapped = not isinstance(high, _Gathered) and isinstance(low, _Gathered)
            if swapped:  # a gathered channel goes high: it lands shifted, the bank is OR-ed
                high = self._byte_source(state, p, 1, shifted=True)
                low = self._byte_source(state, p, 0, shifted=False)
            return _Bytes(self._byte_pair_table(state, p, swapped), high, low)
        if len(pairs) == 1:
            ranked = self._ranked(state, p, pairs[0])
            if ranked is not None:
                return ranked
        a, low_a, span_a = self._lut_term(state, p, 0)
        b, low_b, span_b = self._lut_term(state, p, 1)
        if span_a + span_b <= 0xFFFF:  # the sums fit in uint16: half the bytes to move
            a = _Gathered(a.node, self._narrow(state, p, a.table, ("a", span_a)))
            b = _Gathered(b.node, self._narrow(state, p, b.table, ("b", span_b)))
        return _Sum(self._post_table(state, p, low_a + low_b, span_a + span_b), a, b)

    def _narrow(self, state: DeviceState, p: int, table: AnyArray, name: tuple[object, ...]) -> U16:
        """A term table (values from 0) as uint16, cached beside it."""
        narrow: U16 = self._derived(state, p, ("u16", *name), lambda: table.astype(np.uint16))
        return narrow

    def _ranked(self, state: DeviceState, p: int, pair: int) -> _Bytes | None:
        """Processor ``p`` with one bank pair (path ``pair``) and one 8-bit address, as the
        rank of the pair's LUT value and the byte: or None if the LUT takes more than
        ``RANKS`` distinct values where they matter."""
        cfg = state.live
        prof = state.profile
        other = 1 - pair
        shift = cfg.alus[p].shift

        def build() -> AnyArray:
            own = self._signed_lut(state, p, pair)[: prof.pair_lut_entries]
            byte_terms = self._signed_lut(state, p, other)[: prof.input_lut_entries]
            ranked = _ranks(_unsaturated(own, shift, byte_terms, prof), RANKS)
            if ranked is None:
                return np.zeros(0, np.uint16)
            rank, values = ranked
            table = np.zeros((256, 256), dtype=np.uint32)
            s = values[:, np.newaxis] + byte_terms[np.newaxis, :]
            table[: len(values)] = _saturate_lookup(prof, self._out_lut(state, p), s, shift)
            # one array: the 65,536 shifted ranks, then the table's words as uint16 halves
            return np.concatenate(((rank << 8).astype(np.uint16), table.ravel().view(np.uint16)))

        both = self._derived(state, p, ("rank", pair), build)
        if len(both) == 0:
            return None
        entries = prof.pair_lut_entries
        shifted_rank: U16 = both[:entries]
        table: U32 = both[entries:].view(np.uint32)
        sel = cfg.selectors[p][pair]
        source = _Source(self._key(state, (sel.index, sel.index2)))
        low = self._byte_source(state, p, other, shifted=False)
        return _Bytes(table, _Gathered(source, shifted_rank), low, ranked=True)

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

    def _lut_term(self, state: DeviceState, p: int, path: int) -> tuple[_Gathered, int, int]:
        """A path's input-LUT value (negated on B for SUB) as int32, less its smallest value:
        ``(term, smallest, largest - smallest)``.

        The table is cached with the two figures in front of it (``[low, span, values...]``)
        and gathered through a view that skips them.
        """
        cfg = state.live
        sel = cfg.selectors[p][path]
        lut = self._signed_lut(state, p, path)

        def as_values(addresses: AnyInt) -> I32:
            values: I32 = lut[addresses]
            low = int(values.min())
            values = values - np.int32(low)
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
            key = self._key(state, (sel.index,))
            size = state.profile.input_lut_entries
        else:
            key = self._key(state, (sel.index, sel.index2))
            size = state.profile.pair_lut_entries
        values, low, span = split(
            self._derived(state, p, ("lutdirect", path, size), lambda: as_values(np.arange(size)))
        )
        return _Gathered(_Source(key), values), low, span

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
        swapped = isinstance(node.high, _Gathered) and not isinstance(node.low, _Gathered)
        return ("bytes", swapped, node.ranked)
    return ("sum",)
