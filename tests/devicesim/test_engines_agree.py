"""Property: over random programs the fast engine's frames and banks equal the reference's."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devicesim.core import Device
from devicesim.errors import DeviceFault
from protocol.commands import AluOp, DisplayMode, LutKind, Route, Source
from protocol.profile import Profile, get_profile

#: A 16-bit ALU in front of the same 8192-entry output LUTs: the index is the result's top 13
#: bits (SPEC section 1).
ALU16 = dataclasses.replace(get_profile("gmr270"), name="alu16", alu_bits=16)

BANKS = st.integers(0, 3)  # few banks, so paths often share one
SCALES = st.sampled_from([1, 3, 64, 2048, 4096, 32768])


def _op() -> st.SearchStrategy[tuple[Any, ...]]:
    seed = st.integers(0, 2**32 - 1)
    proc = st.integers(0, 1)
    return st.one_of(
        st.tuples(st.just("bank"), BANKS, seed, st.booleans()),
        st.tuples(st.just("in_lut"), proc, st.integers(0, 1), seed, SCALES, st.booleans()),
        st.tuples(st.just("out_lut"), proc, st.integers(0, 2), seed, st.booleans()),
        st.tuples(
            st.just("selector"),
            proc,
            st.integers(0, 1),
            st.sampled_from(list(Source)),
            BANKS,
            BANKS,
        ),
        st.tuples(st.just("alu"), proc, st.sampled_from(list(AluOp)), st.integers(0, 15)),
        st.tuples(st.just("routing"), proc, st.sampled_from(list(Route)), st.integers(0, 2), BANKS),
        st.tuples(
            st.just("display"),
            st.sampled_from(list(DisplayMode)),
            proc,
            st.tuples(BANKS, BANKS, BANKS),
        ),
        st.tuples(st.just("commit")),
        st.tuples(st.just("vblank")),
        st.tuples(st.just("go_live")),
        st.tuples(st.just("pass"), proc),
        st.tuples(st.just("frame")),
    )


def _setup() -> st.SearchStrategy[list[tuple[Any, ...]]]:
    """A complete random configuration made live: every bank, LUT, selector and ALU."""
    seed = st.integers(0, 2**32 - 1)
    banks = st.tuples(
        *[st.tuples(st.just("bank"), st.just(b), seed, st.just(False)) for b in range(4)]
    )
    paths = st.tuples(
        *[
            st.tuples(
                st.tuples(
                    st.just("in_lut"), st.just(p), st.just(path), seed, SCALES, st.just(False)
                ),
                st.tuples(
                    st.just("selector"),
                    st.just(p),
                    st.just(path),
                    st.sampled_from(list(Source)[p == 0 :]),
                    BANKS,
                    BANKS,
                ),
            )
            for p in range(2)
            for path in range(2)
        ]
    )
    per_processor = st.tuples(
        *[
            st.tuples(
                st.tuples(
                    st.just("alu"), st.just(p), st.sampled_from(list(AluOp)), st.integers(0, 15)
                ),
                st.tuples(
                    st.just("routing"),
                    st.just(p),
                    st.sampled_from(list(Route)),
                    st.integers(0, 2),
                    BANKS,
                ),
                *[
                    st.tuples(st.just("out_lut"), st.just(p), st.just(c), seed, st.booleans())
                    for c in range(3)
                ],
            )
            for p in range(2)
        ]
    )
    display = st.tuples(
        st.just("display"),
        st.sampled_from(list(DisplayMode)),
        st.integers(0, 1),
        st.tuples(BANKS, BANKS, BANKS),
    )
    return st.tuples(banks, paths, per_processor, display).map(
        lambda parts: [
            *parts[0],
            *[op for pair in parts[1] for op in pair],
            *[op for group in parts[2] for op in group],
            parts[3],
            ("go_live",),
            ("frame",),
        ]
    )


def _apply(dev: Device, op: tuple[Any, ...]) -> object:
    """Run one operation; returns what is observable (a fault code or None)."""
    kind, *args = op
    pixels = dev.profile.width * dev.profile.height
    try:
        if kind == "bank":
            bank, seed, partial = args
            rng = np.random.default_rng(seed)
            offset = int(rng.integers(0, pixels)) if partial else 0
            data = rng.integers(0, 256, pixels - offset, dtype=np.uint8)
            dev.load_bank(bank, offset, data.tobytes())
        elif kind == "in_lut":
            p, path, seed, scale, partial = args
            rng = np.random.default_rng(seed)
            size = max(dev.profile.input_lut_entries, dev.profile.pair_lut_entries)
            offset = int(rng.integers(0, size)) if partial else 0
            values = rng.integers(-scale, scale, size - offset)
            values = np.clip(values, -32768, 32767).astype("<i2")
            dev.load_lut(LutKind.INPUT, p, path, offset, values.tobytes())
        elif kind == "levels":  # an input LUT of ``levels`` distinct values at most
            p, path, seed, levels, scale = args
            rng = np.random.default_rng(seed)
            size = max(dev.profile.input_lut_entries, dev.profile.pair_lut_entries)
            span = np.arange(-scale, min(scale, 32768))
            choices = rng.choice(span, min(levels, len(span)), replace=False)
            dev.load_lut(
                LutKind.INPUT, p, path, 0, rng.choice(choices, size).astype("<i2").tobytes()
            )
        elif kind == "out_lut":
            p, c, seed, ramp = args
            rng = np.random.default_rng(seed)
            n = dev.profile.output_lut_entries
            values = (
                np.arange(n) * int(rng.integers(1, 7)) // 32 % 256
                if ramp
                else rng.integers(0, 256, n)
            )
            dev.load_lut(LutKind.OUTPUT, p, c, 0, values.astype(np.uint8).tobytes())
        elif kind == "selector":
            dev.set_selector(*args)
        elif kind == "alu":
            dev.set_alu(*args)
        elif kind == "routing":
            dev.set_routing(*args)
        elif kind == "display":
            dev.set_display(*args)
        elif kind == "commit":
            dev.commit()
        elif kind == "vblank":
            return dev.vblank()
        elif kind == "go_live":
            dev.commit()
            return dev.vblank()
        elif kind == "pass":
            dev.trigger_pass(*args)
        else:
            return dev.frame_rgbx().tobytes()  # R, G, B and X (X = 0 in both engines)
    except DeviceFault as fault:
        return fault.code
    return None


def _observe(dev: Device) -> tuple[object, ...]:
    pixels = dev.profile.width * dev.profile.height
    banks = tuple(dev.read_bank(b, 0, pixels) for b in range(4))
    return (
        dev.frame_rgbx().tobytes(),
        dev.frame_rgb().tobytes(),
        dev.frame().tobytes(),
        dev.frame_crc(),
        banks,
        dev.frame_number,
        dev.pending,
        dev.committing,
    )


def _check(
    profile: str | Profile, size: tuple[int, int], ops: list[tuple[Any, ...]], **fast_options: int
) -> None:
    prof = (get_profile(profile) if isinstance(profile, str) else profile).with_size(*size)
    with Device(prof, "fast", **fast_options) as fast:
        staged = Device(prof, "staged")
        for op in ops:
            assert _apply(fast, op) == _apply(staged, op), op
        assert _observe(fast) == _observe(staged)


PROGRAMS = st.tuples(_setup(), st.lists(_op(), max_size=20)).map(lambda p: p[0] + p[1])


@settings(max_examples=80, deadline=None)
@given(PROGRAMS)
def test_fast_equals_staged_extended(ops: list[tuple[Any, ...]]) -> None:
    _check("extended", (16, 8), ops)


@settings(max_examples=40, deadline=None)
@given(PROGRAMS)
def test_fast_equals_staged_gmr270(ops: list[tuple[Any, ...]]) -> None:
    _check("gmr270", (7, 5), ops)


@settings(max_examples=30, deadline=None)
@given(PROGRAMS)
def test_fast_equals_staged_with_threads(ops: list[tuple[Any, ...]]) -> None:
    # Splitting a 33-pixel frame across two threads exercises the span boundaries.
    _check("extended", (11, 3), ops, threads=2, thread_pixels=1)


@settings(max_examples=40, deadline=None)
@given(PROGRAMS)
def test_fast_equals_staged_alu16(ops: list[tuple[Any, ...]]) -> None:
    _check(ALU16, (7, 5), ops)


@pytest.mark.parametrize("engine", ["fast", "staged"])
@pytest.mark.parametrize(
    ("a", "shift", "entry"),
    [
        (0, 0, 4096),
        (7, 0, 4096),
        (8, 0, 4097),
        (-1, 0, 4095),
        (-8, 0, 4095),
        (-9, 0, 4094),
        (32767, 0, 8191),
        (-32768, 0, 0),
        (40000, 0, 8191),
        (-40000, 0, 0),
        (16, 1, 4097),
    ],
)
def test_alu16_output_index_is_the_top_bits(engine: str, a: int, shift: int, entry: int) -> None:
    """index = (sat16((A + B) >> shift) + 32768) >> 3: saturate first, then drop 3 bits."""
    with Device(ALU16.with_size(1, 1), engine) as dev:
        half = a // 2
        dev.load_lut(LutKind.INPUT, 0, 0, 0, np.array([half], "<i2").tobytes())
        dev.load_lut(LutKind.INPUT, 0, 1, 0, np.array([a - half], "<i2").tobytes())
        dev.set_alu(0, AluOp.ADD, shift)
        marker = np.zeros(8192, np.uint8)
        marker[entry] = 255
        dev.load_lut(LutKind.OUTPUT, 0, 0, 0, marker.tobytes())
        dev.commit()
        dev.vblank()
        assert int(dev.frame()[0, 0, 0]) == 255


def test_command_objects_drive_the_model_as_the_methods_do() -> None:
    """The host's shadow feeds ``Device.execute`` the commands it sent: same frame, same
    banks as the method calls the endpoint makes, and only written banks hold memory."""
    from protocol import commands as c

    prof = get_profile("extended").with_size(32, 16)
    rng = np.random.default_rng(5)
    data = rng.integers(0, 256, 32 * 16, dtype=np.uint8).tobytes()
    lut = rng.integers(0, 256, prof.output_lut_entries, dtype=np.uint8).tobytes()
    ident = np.arange(256, dtype="<i2").tobytes()
    commands: list[c.Command] = [
        c.LoadBank(3, 0, data),
        c.LoadLut(LutKind.INPUT, 0, 0, 0, ident),
        c.LoadLut(LutKind.OUTPUT, 0, 1, 0, lut),
        c.SetSelector(0, 0, Source.BANK, 3),
        c.SetRouting(0, Route.WRITEBACK, 1, 9),
        c.Commit(),
        c.TriggerPass(0),
        c.SetDisplay(DisplayMode.BANKS, 0, (3, 9, 3)),
        c.Commit(),
    ]
    by_command = Device(prof)
    for command in commands:
        by_command.execute(command)
    by_method = Device(prof, engine="staged")
    by_method.load_bank(3, 0, data)
    by_method.load_lut(LutKind.INPUT, 0, 0, 0, ident)
    by_method.load_lut(LutKind.OUTPUT, 0, 1, 0, lut)
    by_method.set_selector(0, 0, Source.BANK, 3)
    by_method.set_routing(0, Route.WRITEBACK, 1, 9)
    by_method.commit()
    by_method.vblank()
    by_method.trigger_pass(0)
    by_method.set_display(DisplayMode.BANKS, 0, (3, 9, 3))
    by_method.commit()
    by_method.vblank()
    assert by_command.frame_crc() == by_method.frame_crc()
    np.testing.assert_array_equal(by_command.frame(), by_method.frame())
    assert by_command.banks_held == (3, 9)  # 2 of 16 banks allocated
    assert not by_command.bank(0).any()
    by_command.close()
    by_method.close()


@settings(max_examples=40, deadline=None)
@given(PROGRAMS)
def test_fast_equals_staged_in_small_blocks(ops: list[tuple[Any, ...]]) -> None:
    # Blocks of 5 pixels over a 16 x 8 frame split across two threads: every chain of
    # gathers and every in-place key rebuild crosses block and span boundaries; every pair
    # key a single gather reads is kept widened too (as on large frames).
    _check("extended", (16, 8), ops, threads=2, thread_pixels=1, block_pixels=5, wide_pixels=1)


def _wide_program() -> st.SearchStrategy[list[tuple[Any, ...]]]:
    """Programs of three or four banks through every chain the fast engine builds: a bank
    pair beside a byte (its LUT of few distinct values or of many, around the 256 the ranks
    allow), cascades into a byte, a pair or a previous channel, any ALU, a pass back into
    an input bank, then partial writes and a LUT change between frames."""
    seed = st.integers(0, 2**32 - 1)
    levels = st.sampled_from([1, 17, 256, 257, 4000, 65536])
    scale = st.sampled_from([3, 4096, 32768])
    lut = st.tuples(seed, levels, scale)
    sources = st.sampled_from([(Source.BANK_PAIR, Source.BANK), (Source.BANK, Source.BANK_PAIR)])
    later = st.sampled_from(
        [
            (Source.PREVIOUS, Source.BANK),
            (Source.BANK, Source.PREVIOUS),
            (Source.PREVIOUS, Source.BANK_PAIR),
            (Source.BANK_PAIR, Source.BANK),
            (Source.PREVIOUS, Source.PREVIOUS),
        ]
    )
    pair_banks = st.tuples(BANKS, BANKS)
    alu = st.tuples(st.sampled_from(list(AluOp)), st.integers(0, 15))

    def build(parts: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        banks, srcs, luts, picks, alus, display, writes, relut = parts
        ops: list[tuple[Any, ...]] = [("bank", b, s, False) for b, s in enumerate(banks)]
        for p in range(2):
            for path in range(2):
                ops.append(("levels", p, path, *luts[2 * p + path]))
                high, low = picks[2 * p + path]
                ops.append(("selector", p, path, srcs[p][path], high, low))
            ops.append(("alu", p, *alus[p]))
            ops += [("out_lut", p, c, s, False) for c, s in enumerate(banks[:3])]
        ops += [("routing", 1, Route.WRITEBACK, 1, picks[0][0]), ("display", *display)]
        ops += [("go_live",), ("frame",), ("pass", 1), ("frame",)]
        ops += [("bank", b, s, True) for b, s in writes] + [("frame",)]
        ops += [("levels", *relut), ("go_live",), ("frame",)]
        return ops

    return st.tuples(
        st.tuples(*[seed] * 4),
        st.tuples(sources, later),
        st.tuples(*[lut] * 4),
        st.tuples(*[pair_banks] * 4),
        st.tuples(alu, alu),
        st.tuples(st.just(DisplayMode.LIVE), st.integers(0, 1), st.just((0, 0, 0))),
        st.lists(st.tuples(BANKS, seed), max_size=3),
        st.tuples(
            st.integers(0, 1), st.integers(0, 1), *[st.integers(0, 2**32 - 1)], levels, scale
        ),
    ).map(build)


@settings(max_examples=60, deadline=None)
@given(_wide_program())
def test_fast_equals_staged_for_wide_programs(ops: list[tuple[Any, ...]]) -> None:
    # Blocks of 7 pixels over a 16 x 8 frame split across two threads.
    _check("extended", (16, 8), ops, threads=2, thread_pixels=1, block_pixels=7)
