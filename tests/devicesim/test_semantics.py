"""Hand-computed cases of SPEC section 1, run on both engines."""

from __future__ import annotations

import zlib

import numpy as np

from protocol.commands import AluOp, DisplayMode, Route, Source

from .helpers import alu_result, decoding_out_luts, go_live, in_lut, load, out_lut, small


def test_saturation_at_both_ends(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 0, [0, 1, 2, 3, 4, 5, 6, 7])  # 4 x 2 frame
    # Both paths read bank 0 (the reset selector); A + B per pixel value v:
    in_lut(dev, 0, 0, [4095, 4096, 32767, -32768, -4096, -4097, 0, 32767])
    in_lut(dev, 0, 1, [0, 0, 0, -32768, 0, 0, -4096, 32767])
    decoding_out_luts(dev, 0)
    go_live(dev)
    expected = [4095, 4095, 4095, -4096, -4096, -4096, -4096, 4095]
    assert alu_result(dev.frame()).ravel().tolist() == expected


def test_shift_is_arithmetic_floor(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 0, [0, 1, 2, 3, 4, 5, 6, 7])
    in_lut(dev, 0, 0, [-1, -3, -4, 5, 7, -8191, 8191, -2])
    dev.set_alu(0, AluOp.ADD, 1)
    decoding_out_luts(dev, 0)
    go_live(dev)
    assert alu_result(dev.frame()).ravel().tolist() == [-1, -2, -2, 2, 3, -4096, 4095, -1]
    dev.set_alu(0, AluOp.ADD, 2)
    go_live(dev)
    assert alu_result(dev.frame()).ravel().tolist() == [-1, -1, -1, 1, 1, -2048, 2047, -1]


def test_shift_applies_to_the_exact_sum(engine: str) -> None:
    # 32767 + 32767 = 65534 does not wrap in 16 bits: >> 4 gives 4095 (not negative).
    dev = small(engine=engine)
    in_lut(dev, 0, 0, [32767])
    in_lut(dev, 0, 1, [32767])
    dev.set_alu(0, AluOp.ADD, 4)
    decoding_out_luts(dev, 0)
    go_live(dev)
    assert alu_result(dev.frame()).ravel().tolist() == [4095] * 8


def test_subtract(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 0, [0, 1, 2, 3, 0, 1, 2, 3])
    load(dev, 1, [3, 2, 1, 0, 0, 0, 0, 0])
    in_lut(dev, 0, 0, [10, 20, 30, 40])
    in_lut(dev, 0, 1, [1, 100, -5, 32767])
    dev.set_selector(0, 1, Source.BANK, 1)
    dev.set_alu(0, AluOp.SUB)
    decoding_out_luts(dev, 0)
    go_live(dev)
    # A = LUT_A[bank0], B = LUT_B[bank1]
    expected = [10 - 32767, 20 - (-5), 30 - 100, 40 - 1, 10 - 1, 20 - 1, 30 - 1, 40 - 1]
    expected = [max(-4096, min(4095, v)) for v in expected]
    assert alu_result(dev.frame()).ravel().tolist() == expected


def test_cascade_reads_previous_channel(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 0, [0, 1, 2, 3, 0, 1, 2, 3])
    load(dev, 2, [1, 1, 1, 1, 0, 0, 0, 0])
    # Processor 0: A = B = bank 0, LUT values v -> 100 v; out G = r // 2 (as a byte).
    in_lut(dev, 0, 0, [0, 100, 200, 300])
    out_lut(dev, 0, 1, [(i - 4096) // 2 % 256 for i in range(8192)])
    # Processor 1: A = previous G, B = bank 2; A LUT is identity, B LUT adds 1000.
    dev.set_selector(1, 0, Source.PREVIOUS, 1)
    dev.set_selector(1, 1, Source.BANK, 2)
    in_lut(dev, 1, 0, list(range(256)))
    in_lut(dev, 1, 1, [0, 1000])
    decoding_out_luts(dev, 1)
    dev.set_display(DisplayMode.LIVE, 1)
    go_live(dev)
    g0 = [0, 50, 100, 150, 0, 50, 100, 150]
    expected = [g + 1000 * b for g, b in zip(g0, [1, 1, 1, 1, 0, 0, 0, 0], strict=True)]
    assert alu_result(dev.frame()).ravel().tolist() == expected


def test_cascade_both_paths_previous(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 3, [5, 6, 7, 8, 9, 10, 11, 12])
    dev.set_selector(0, 0, Source.BANK, 3)
    dev.set_selector(0, 1, Source.BANK, 3)
    in_lut(dev, 0, 0, list(range(256)))
    out_lut(dev, 0, 0, [(i - 4096) % 256 for i in range(8192)])  # R = v
    out_lut(dev, 0, 2, [(2 * (i - 4096)) % 256 for i in range(8192)])  # B = 2 v
    dev.set_selector(1, 0, Source.PREVIOUS, 0)
    dev.set_selector(1, 1, Source.PREVIOUS, 2)
    in_lut(dev, 1, 0, list(range(256)))
    in_lut(dev, 1, 1, list(range(256)))
    dev.set_alu(1, AluOp.SUB)
    decoding_out_luts(dev, 1)
    dev.set_display(DisplayMode.LIVE, 1)
    go_live(dev)
    v = np.array([5, 6, 7, 8, 9, 10, 11, 12])
    assert alu_result(dev.frame()).ravel().tolist() == (v - 2 * v).tolist()


def test_writeback_into_the_bank_it_reads(engine: str) -> None:
    dev = small(engine=engine)
    start = [0, 1, 2, 3, 250, 253, 254, 255]
    load(dev, 0, start)
    in_lut(dev, 0, 0, list(range(256)))  # A = v, B = 0
    out_lut(dev, 0, 2, [min(255, max(0, i - 4096 + 3)) for i in range(8192)])  # B = v + 3
    dev.set_routing(0, Route.WRITEBACK, 2, 0)
    go_live(dev)
    dev.trigger_pass(0)
    once = [min(255, v + 3) for v in start]
    assert list(dev.read_bank(0, 0, 8)) == once
    dev.trigger_pass(0)
    assert list(dev.read_bank(0, 0, 8)) == [min(255, v + 3) for v in once]
    assert dev.bank_checksum(0) == zlib.crc32(dev.read_bank(0, 0, 8))


def test_writeback_into_another_bank_and_display_pass(engine: str) -> None:
    dev = small(engine=engine)
    load(dev, 1, [9, 8, 7, 6, 5, 4, 3, 2])
    dev.set_selector(0, 0, Source.BANK, 1)
    dev.set_selector(0, 1, Source.BANK, 1)
    in_lut(dev, 0, 0, list(range(256)))
    in_lut(dev, 0, 1, list(range(256)))
    decoding_out_luts(dev, 0)  # R = (2 v + 4096) % 256 = 2 v
    dev.trigger_pass(0)  # routing is DISPLAY: nothing is written
    assert dev.read_bank(5, 0, 8) == bytes(8)
    dev.set_routing(0, Route.WRITEBACK, 0, 5)
    dev.trigger_pass(0)  # staged, not live: still DISPLAY
    assert dev.read_bank(5, 0, 8) == bytes(8)
    go_live(dev)
    dev.trigger_pass(0)
    assert list(dev.read_bank(5, 0, 8)) == [18, 16, 14, 12, 10, 8, 6, 4]


def test_display_modes(engine: str) -> None:
    dev = small(engine=engine)
    for b in range(3):
        load(dev, b, np.arange(8) + 10 * b)
    dev.set_display(DisplayMode.BANKS, banks=(2, 0, 2))
    go_live(dev)
    frame = dev.frame()
    assert frame.shape == (2, 4, 3) and frame.dtype == np.uint8
    assert frame[..., 0].ravel().tolist() == list(range(20, 28))
    assert frame[..., 1].ravel().tolist() == list(range(8))
    assert frame[..., 2].ravel().tolist() == list(range(20, 28))
    # Row-major: pixel (x, y) is byte y * width + x.
    assert frame[1, 0, 1] == 4
    # A bank write shows in the next frame without a commit (banks are not staged).
    dev.load_bank(0, 3, bytes([99]))
    assert dev.frame()[0, 3, 1] == 99
    dev.set_display(DisplayMode.LIVE, 0)
    out_lut(dev, 0, 0, [7] * 8192)
    out_lut(dev, 0, 1, [8] * 8192)
    out_lut(dev, 0, 2, [9] * 8192)
    go_live(dev)
    assert dev.frame().reshape(-1, 3).tolist() == [[7, 8, 9]] * 8


def test_bank_pair_addressing_on_extended(engine: str) -> None:
    dev = small("extended", 4, 2, engine)
    load(dev, 4, [0, 1, 2, 255, 0, 0, 1, 1])  # high
    load(dev, 7, [0, 1, 2, 255, 1, 255, 0, 255])  # low
    entries = np.zeros(65536, dtype=np.int64)
    for hi, lo, value in [
        (0, 0, 5),
        (1, 1, -7),
        (2, 2, 4095),
        (255, 255, -4096),
        (0, 1, 11),
        (0, 255, 12),
        (1, 0, 13),
        (1, 255, 14),
    ]:
        entries[256 * hi + lo] = value
    in_lut(dev, 0, 0, entries.tolist())
    dev.set_selector(0, 0, Source.BANK_PAIR, 4, 7)
    dev.set_selector(0, 1, Source.BANK, 4)
    in_lut(dev, 0, 1, [0, 100, 0])  # B adds 100 where the high bank is 1
    decoding_out_luts(dev, 0)
    go_live(dev)
    assert alu_result(dev.frame()).ravel().tolist() == [5, 93, 4095, -4096, 11, 12, 113, 114]


def test_commit_is_atomic(engine: str) -> None:
    dev = small(engine=engine)
    out_lut(dev, 0, 0, [50] * 8192)
    assert dev.pending and not dev.committing
    assert dev.frame().max() == 0  # staged only
    assert dev.vblank() is False  # a blank without a commit changes nothing
    assert dev.frame().max() == 0 and dev.frame_number == 1
    dev.commit()
    assert not dev.pending and dev.committing
    assert dev.frame().max() == 0  # requested, not yet applied
    out_lut(dev, 0, 1, [60] * 8192)  # after the commit: belongs to the next one
    assert dev.pending
    assert dev.vblank() is True
    assert dev.frame_number == 2 and not dev.committing and dev.pending
    assert dev.frame().reshape(-1, 3).tolist() == [[50, 0, 0]] * 8
    go_live(dev)
    assert dev.frame().reshape(-1, 3).tolist() == [[50, 60, 0]] * 8
    assert not dev.pending and not dev.committing and dev.frame_number == 3


def test_staged_state_stays_a_copy_after_commit(engine: str) -> None:
    dev = small(engine=engine)
    out_lut(dev, 0, 0, [1] * 8192)
    go_live(dev)
    out_lut(dev, 0, 1, [2] * 4096, offset=4096)  # a slice: the rest stays as committed
    go_live(dev)
    assert dev.frame().reshape(-1, 3).tolist() == [[1, 2, 0]] * 8


def test_reset_clears_and_resizes(engine: str) -> None:
    dev = small("extended", 4, 2, engine)
    load(dev, 0, [1] * 8)
    out_lut(dev, 0, 0, [9] * 8192)
    dev.set_display(DisplayMode.BANKS, banks=(0, 0, 0))
    go_live(dev)
    out_lut(dev, 0, 1, [3] * 8192)
    dev.commit()
    number = dev.frame_number
    dev.reset()
    assert not dev.pending and not dev.committing and dev.frame_number == number
    assert dev.frame().shape == (2, 4, 3) and dev.frame().max() == 0
    assert dev.read_bank(0, 0, 8) == bytes(8)
    dev.vblank()  # the cancelled commit does not come back
    assert dev.frame().max() == 0
    dev.reset(6, 3)
    assert dev.profile.width == 6 and dev.profile.height == 3
    assert dev.frame().shape == (3, 6, 3)
    dev.reset(0, 5)  # 0 keeps the current width
    assert (dev.profile.width, dev.profile.height) == (6, 5)
    assert len(dev.read_bank(15, 0, 30)) == 30


def test_frame_crc_follows_the_frame(engine: str) -> None:
    dev = small(engine=engine)
    assert dev.frame_crc() == zlib.crc32(dev.frame().tobytes())
    out_lut(dev, 0, 2, [77] * 8192)
    go_live(dev)
    assert dev.frame_crc() == zlib.crc32(bytes([0, 0, 77] * 8))
