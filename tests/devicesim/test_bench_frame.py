"""The frame benchmark times what it says it times.

Its figures are speeds, which tests do not judge; what they can judge is the workload: each
case must compute the frame it claims to (a touched bank really forces a recomputation, the
cached case really is a cache hit, the LUT and pass cases really change what they name, the
fast and staged engines compute the same picture, and the float32 baseline computes
equations (3) and (4)), and the report must hold every column for every size.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from devicesim import bench_frame
from devicesim.core import Device
from protocol.commands import DisplayMode, Route, Source

SIZE = 24


def _pair(seed: int = 5) -> tuple[Device, Device]:
    """The benchmark's program on the fast engine and on the staged reference."""
    fast = bench_frame._device(SIZE, "fast", np.random.default_rng(seed))
    staged = bench_frame._device(SIZE, "staged", np.random.default_rng(seed))
    return fast, staged


def test_the_fast_case_recomputes_the_frame_after_a_touched_bank() -> None:
    fast, staged = _pair()
    try:
        np.testing.assert_array_equal(fast.frame(), staged.frame())
        before = fast.frame().copy()
        counters = [[0], [0]]
        changed = False
        for _ in range(3):
            bench_frame._touch_bank(fast, counters[0])
            bench_frame._touch_bank(staged, counters[1])
            assert fast.bank(0)[0, 0] == counters[0][0] % 256  # the byte was written
            np.testing.assert_array_equal(fast.frame(), staged.frame())
            changed |= not np.array_equal(fast.frame(), before)
        assert changed  # the picture follows the bank: the case times a new frame
        bench_frame._rewrite_bank(fast, counters[0])
        bench_frame._rewrite_bank(staged, counters[1])
        np.testing.assert_array_equal(fast.frame(), staged.frame())
    finally:
        fast.close()
        staged.close()


def test_the_cached_case_is_a_cache_hit() -> None:
    fast, staged = _pair()
    try:
        first = fast.frame_rgbx()
        assert fast.frame_rgbx() is first  # nothing changed: the same buffer, not recomputed
        np.testing.assert_array_equal(first[..., :3], staged.frame())
    finally:
        fast.close()
        staged.close()


def test_the_lut_case_commits_a_changed_output_lut() -> None:
    fast, staged = _pair()
    try:
        counter_fast, counter_staged = [0], [0]
        for _ in range(3):
            bench_frame._touch_lut(fast, counter_fast)
            bench_frame._touch_lut(staged, counter_staged)
            np.testing.assert_array_equal(fast.frame(), staged.frame())
            assert not fast.pending  # committed and shown at the blank: a new frame is due
    finally:
        fast.close()
        staged.close()


def test_the_pass_case_writes_a_bank_back() -> None:
    fast, staged = _pair()
    try:
        for dev in (fast, staged):
            dev.set_routing(0, Route.WRITEBACK, 1, 3)
            dev.commit()
            dev.vblank()
            assert not dev.bank(3).any()
            dev.trigger_pass(0)
        assert fast.bank(3).any()  # the green channel of the processor's output
        np.testing.assert_array_equal(fast.bank(3), staged.bank(3))
    finally:
        fast.close()
        staged.close()


def test_the_cascade_case_computes_the_reference_picture() -> None:
    fast = bench_frame._cascade_device(SIZE, np.random.default_rng(7))
    staged = bench_frame._device(SIZE, "staged", np.random.default_rng(SIZE))
    try:
        rng = np.random.default_rng(7)  # the same program on the reference engine
        staged.load_bank(2, 0, rng.integers(0, 256, SIZE * SIZE, dtype=np.uint8).tobytes())
        staged.set_selector(1, 0, Source.PREVIOUS, 1)
        staged.set_selector(1, 1, Source.BANK, 2)
        bench_frame._random_luts(staged, 1, rng)
        staged.set_display(DisplayMode.LIVE, 1)
        staged.commit()
        staged.vblank()
        np.testing.assert_array_equal(fast.frame(), staged.frame())
    finally:
        fast.close()
        staged.close()


def test_the_float32_baseline_computes_equations_3_and_4() -> None:
    frame = bench_frame._Float32Frame(16, np.random.default_rng(3))
    got = frame().astype(np.float64)
    n = frame.normals.astype(np.float64)
    cos = np.maximum(np.einsum("k...,k->...", n, frame.sun.astype(np.float64)), 0.0)
    for k in range(3):
        lit = frame.albedo[k] * cos  # (3)
        t = np.exp(-frame.scatter[k] * frame.depth.astype(np.float64))
        hazed = frame.horizon[k] + (lit - frame.horizon[k]) * t  # (4)
        expected = np.clip(hazed * 255.0, 0, 255)
        assert np.abs(got[..., k] - expected).max() <= 1.0  # truncated to 8 bits


def test_the_report_holds_every_column_for_every_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "frame.json"
    assert bench_frame.main(["--sizes", "8", "16", "--quick", "--json", str(out)]) == 0
    results = json.loads(out.read_text())["frame"]
    assert set(results) == {"8", "16"}
    for size, figures in results.items():
        assert figures["pixels"] == int(size) ** 2
        assert set(figures) >= set(bench_frame.COLUMNS)
        assert all(np.isfinite(figures[c]) and figures[c] > 0 for c in bench_frame.COLUMNS)
    header = capsys.readouterr().out.splitlines()[0].split()
    assert header == ["size", *bench_frame.COLUMNS]
    with pytest.raises(SystemExit):
        bench_frame.main(["--sizes", "0"])


@pytest.mark.parametrize("shape", bench_frame.SHAPE_NAMES)
def test_every_program_shape_computes_the_reference_picture(shape: str) -> None:
    """Each shape's chain (small blocks, two threads) gives the reference's bytes, before
    and after the one-byte write its case times, and its pass writes the same bank."""
    options = {"threads": 2, "thread_pixels": 1, "block_pixels": 37}
    fast = bench_frame.shape_device(shape, SIZE, "fast", seed=3, **options)
    staged = bench_frame.shape_device(shape, SIZE, "staged", seed=3)
    try:
        counters = [[0], [0]]
        for _ in range(2):
            if shape == "write_back":
                fast.trigger_pass(0)
                staged.trigger_pass(0)
                np.testing.assert_array_equal(fast.bank(4), staged.bank(4))
                assert fast.bank(4).any()
            np.testing.assert_array_equal(fast.frame_rgbx(), staged.frame_rgbx())
            bench_frame._shape_step(fast, shape, counters[0])()
            bench_frame._shape_step(staged, shape, counters[1])()
        bench_frame._rewrite_bank(fast, counters[0])  # whole bank: index rebuilt in blocks
        bench_frame._rewrite_bank(staged, counters[1])
        np.testing.assert_array_equal(fast.frame_rgbx(), staged.frame_rgbx())
    finally:
        fast.close()
        staged.close()


def test_the_report_holds_every_shape_with_its_ratios(tmp_path: Path) -> None:
    out = tmp_path / "frame.json"
    assert bench_frame.main(["--sizes", "8", "--quick", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())["frame"]["8"]
    for shape in bench_frame.SHAPE_NAMES:
        assert set(figures[shape]) == {"ms", "over_copy", "over_two_bank", "best_over_two_bank"}
        assert all(np.isfinite(v) and v > 0 for v in figures[shape].values())


def test_the_settle_case_follows_a_rewrite_with_a_one_byte_write() -> None:
    """Its frame is the first after a rewrite with no rebuild of its own (kept widened here
    as a large frame's would be), and it is the reference's picture."""
    fast = bench_frame._device(SIZE, "fast", np.random.default_rng(5), wide_pixels=1)
    staged = bench_frame._device(SIZE, "staged", np.random.default_rng(5))
    try:
        counters = [[0], [0]]
        for _ in range(3):
            bench_frame._settle(fast, counters[0])
            bench_frame._settle(staged, counters[1])
            assert fast.bank(0)[0, 0] == counters[0][0] % 256  # the last write: one byte
            np.testing.assert_array_equal(fast.frame(), staged.frame())
            bench_frame._touch_bank(fast, counters[0])  # a frame through the widened key
            bench_frame._touch_bank(staged, counters[1])
            np.testing.assert_array_equal(fast.frame(), staged.frame())
    finally:
        fast.close()
        staged.close()
