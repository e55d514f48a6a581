"""The fast engine's caches and threads: what is reused, what is recomputed, same bytes."""

from __future__ import annotations

import threading
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devicesim.core import Device
from devicesim.core.device import rgb_from_rgbx
from protocol.commands import AluOp, DisplayMode, Route, Source

from .helpers import go_live, in_lut, load, out_lut, small


def _program(dev: Device, seed: int = 0) -> None:
    """Processor 0 reads banks 0 and 1; processor 1 cascades and adds bank 2."""
    rng = np.random.default_rng(seed)
    pixels = dev.profile.width * dev.profile.height
    for b in range(3):
        load(dev, b, rng.integers(0, 256, pixels))
    dev.set_selector(0, 1, Source.BANK, 1)
    dev.set_selector(1, 0, Source.PREVIOUS, 2)
    dev.set_selector(1, 1, Source.BANK, 2)
    for p in range(2):
        for path in range(2):
            in_lut(dev, p, path, rng.integers(-5000, 5000, 256).tolist())
        for c in range(3):
            out_lut(dev, p, c, rng.integers(0, 256, 8192))
    go_live(dev)


def test_unchanged_inputs_reuse_the_frame() -> None:
    dev = small(width=8, height=8)
    _program(dev)
    first = dev.frame()
    assert not first.flags.writeable
    assert dev.frame() is first
    go_live(dev)  # an identical commit changes no input
    assert dev.frame() is first
    dev.load_bank(5, 0, b"\1")  # a bank the display does not read
    assert dev.frame() is first
    out_lut(dev, 1, 0, [1] * 8192)  # processor 1 is not displayed
    go_live(dev)
    assert dev.frame() is first
    dev.load_bank(1, 3, b"\7")
    second = dev.frame()
    assert second is not first
    reference = small(width=8, height=8, engine="staged")
    _program(reference)
    out_lut(reference, 1, 0, [1] * 8192)
    go_live(reference)
    reference.load_bank(1, 3, b"\7")
    assert second.tobytes() == reference.frame().tobytes()


@pytest.mark.parametrize("wide", [0, 1])
@pytest.mark.parametrize("display", [0, 1])
def test_chunked_loads_between_frames(display: int, wide: int) -> None:
    """Many partial writes (more than the write log keeps) with frames in between, the
    displayed key kept widened too or not."""
    options = {"wide_pixels": 1} if wide else {}
    devices = [small("extended", 32, 16, "fast", **options), small("extended", 32, 16, "staged")]
    rng = np.random.default_rng(7)
    for dev in devices:
        _program(dev)
        dev.set_display(DisplayMode.LIVE, display)
        go_live(dev)
    for step in range(420):  # no frame from 100 to 410: the write log overflows
        bank = step % 3
        offset = int(rng.integers(0, 512))
        data = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        data = data[: 512 - offset]
        frames = []
        for dev in devices:
            dev.load_bank(bank, offset, data)
            if step % 7 == 0 and step < 100 or step > 410:
                frames.append(dev.frame().tobytes())
        assert len(set(frames)) <= 1, step


def test_threads_give_the_same_bytes_and_stop_on_close() -> None:
    before = threading.active_count()
    threaded = small("extended", 64, 33, threads=2, thread_pixels=1)
    single = small("extended", 64, 33, threads=1)
    for dev in (threaded, single):
        _program(dev, seed=3)
    for processor in (0, 1):
        for dev in (threaded, single):
            dev.set_display(DisplayMode.LIVE, processor)
            go_live(dev)
        assert threaded.frame().tobytes() == single.frame().tobytes()
    assert threading.active_count() > before
    threaded.close()
    assert threading.active_count() == before


@pytest.mark.parametrize("engine", ["fast", "staged"])
@pytest.mark.parametrize("display", [DisplayMode.LIVE, DisplayMode.BANKS])
def test_frame_is_rgbx_inside_and_rgb_outside(engine: str, display: DisplayMode) -> None:
    dev = small("extended", 5, 3, engine)
    _program(dev)
    dev.set_display(display, 1, (2, 0, 1))
    go_live(dev)
    rgbx = dev.frame_rgbx()
    assert rgbx.shape == (3, 5, 4) and rgbx.flags.c_contiguous and not rgbx.flags.writeable
    assert not rgbx[..., 3].any()  # X = 0
    frame = dev.frame()
    assert frame.shape == (3, 5, 3) and not frame.flags.writeable
    assert np.array_equal(frame, rgbx[..., :3])
    rgb = dev.frame_rgb()
    assert rgb.flags.c_contiguous and not rgb.flags.writeable
    assert rgb.tobytes() == frame.tobytes() and len(rgb.tobytes()) == 45
    assert dev.frame_crc() == zlib.crc32(frame.tobytes())


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1))
def test_rgb_from_rgbx_drops_every_fourth_byte(height: int, width: int, seed: int) -> None:
    """Whatever the X bytes hold (the trick writes them over the next pixel's R first)."""
    rgbx = np.random.default_rng(seed).integers(0, 256, (height, width, 4), dtype=np.uint8)
    rgb = rgb_from_rgbx(rgbx)
    assert rgb.shape == (height, width, 3) and rgb.flags.c_contiguous
    assert rgb.tobytes() == rgbx[..., :3].tobytes()


@pytest.mark.parametrize(("width", "height"), [(1, 1), (2, 1), (3, 1)])
def test_tiny_frames_split_across_threads(width: int, height: int) -> None:
    fast = small("extended", width, height, threads=4, thread_pixels=1)
    staged = small("extended", width, height, engine="staged")
    for dev in (fast, staged):
        _program(dev, seed=5)
    assert fast.frame().tobytes() == staged.frame().tobytes()
    fast.close()


def test_a_frame_held_never_changes_while_new_frames_reuse_buffers() -> None:
    """Frame buffers are recycled only when no one holds them: a kept frame stays as it
    was through later frames, and each new frame still equals the reference."""
    dev = small("extended", width=16, height=8)
    reference = small("extended", width=16, height=8, engine="staged")
    for d in (dev, reference):
        _program(d)
    kept = dev.frame_rgbx()
    kept_bytes = kept.tobytes()
    for i in range(6):
        for d in (dev, reference):
            d.load_bank(0, i, bytes([i * 40]))
        new = dev.frame_rgbx()
        assert new is not kept
        assert new.tobytes() == reference.frame_rgbx().tobytes()
    assert kept.tobytes() == kept_bytes
    dev.close()


def test_a_write_back_pass_may_read_the_bank_it_writes() -> None:
    """Written in place block by block, a pass into one of its own input banks still stores
    the output of the inputs as they were before it."""
    for bank in (0, 2):
        fast = small("extended", width=13, height=7, threads=2, thread_pixels=1, block_pixels=4)
        staged = small("extended", width=13, height=7, engine="staged")
        for d in (fast, staged):
            _program(d, seed=bank)
            d.set_routing(1, Route.WRITEBACK, 0, bank)  # processor 1's R into an input bank
            go_live(d)
            d.trigger_pass(1)
            d.trigger_pass(1)
        np.testing.assert_array_equal(fast.bank(bank), staged.bank(bank))
        np.testing.assert_array_equal(fast.frame(), staged.frame())
        fast.close()


def _plan_kind(dev: Device, processor: int) -> str:
    """Which chain the fast engine builds for ``processor`` (white box)."""
    from dpmodel import fast

    engine = dev._engine
    assert isinstance(engine, fast.FastEngine)
    node = engine._plan(dev._state, processor)
    if isinstance(node, fast._Sum):
        return f"sum {node.a.table.dtype}"
    if isinstance(node, fast._Bytes):
        return "ranked" if node.ranked else "bytes"
    return "keyed"


@pytest.mark.parametrize(
    ("values", "scale", "byte_scale", "kind"),
    [
        (1, 100, 100, "ranked"),
        (256, 3000, 3000, "ranked"),
        (257, 3000, 3000, "sum uint16"),
        (3000, 30000, 30000, "sum int32"),
        (1500, 30000, 100, "ranked"),  # all but ~200 values saturate the ALU: 2 classes
    ],
)
def test_a_pair_beside_a_bank_goes_through_ranks_when_its_lut_has_few_values(
    values: int, scale: int, byte_scale: int, kind: str
) -> None:
    """Ranks (two gathers) while the pair's LUT takes at most 256 values where they matter,
    sums otherwise; the same bytes either way, in processor 0 and cascaded into 1."""
    devices = [
        small("extended", 16, 9, engine, threads=2, thread_pixels=1, block_pixels=11)
        for engine in ("fast", "staged")
    ]
    rng = np.random.default_rng(values)
    banks = [rng.integers(0, 256, 16 * 9) for _ in range(4)]
    levels = rng.choice(np.arange(-scale, scale), values, replace=False)
    pair_lut = rng.choice(levels, 65536)
    pair_lut[:values] = levels  # every level present
    luts = [rng.integers(-byte_scale, byte_scale, 256)] + [
        rng.integers(-2000, 2000, 256) for _ in "ab"
    ]
    outs = rng.integers(0, 256, (2, 3, 8192))
    for dev in devices:
        for b, data in enumerate(banks):
            load(dev, b, data)
        dev.set_selector(0, 0, Source.BANK_PAIR, 0, 1)
        dev.set_selector(0, 1, Source.BANK, 2)
        in_lut(dev, 0, 0, pair_lut.tolist())
        in_lut(dev, 0, 1, luts[0].tolist())
        dev.set_alu(0, AluOp.SUB, 0)
        dev.set_selector(1, 0, Source.PREVIOUS, 1)
        dev.set_selector(1, 1, Source.BANK, 3)
        in_lut(dev, 1, 0, luts[1].tolist())
        in_lut(dev, 1, 1, luts[2].tolist())
        for p in range(2):
            for c in range(3):
                out_lut(dev, p, c, outs[p, c])
        go_live(dev)
    fast, staged = devices
    try:
        assert _plan_kind(fast, 0) == kind
        assert _plan_kind(fast, 1) == "bytes"
        for display in (0, 1):
            for dev in devices:
                dev.set_display(DisplayMode.LIVE, display)
                go_live(dev)
            assert fast.frame_rgbx().tobytes() == staged.frame_rgbx().tobytes()
    finally:
        fast.close()
