"""Every refused command raises DeviceFault with its typed code and changes nothing."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from devicesim.core import Device
from devicesim.errors import DeviceFault
from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source

from .helpers import go_live, load, out_lut, small

OOR, BAD, UNS, STATE = (ErrorCode.OUT_OF_RANGE, ErrorCode.BAD_PAYLOAD, ErrorCode.UNSUPPORTED,
                        ErrorCode.BAD_STATE)

# (profile, call, expected code); gmr270 is configured 4 x 2 (8 bytes a bank), 8 banks.
CASES: list[tuple[str, Callable[[Device], object], ErrorCode]] = [
    ("gmr270", lambda d: d.reset(513, 512), OOR),
    ("gmr270", lambda d: d.reset(512, 513), OOR),
    ("extended", lambda d: d.reset(4097, 1), OOR),
    ("gmr270", lambda d: d.load_bank(8, 0, b"x"), OOR),
    ("gmr270", lambda d: d.load_bank(0, 7, b"xy"), OOR),
    ("gmr270", lambda d: d.load_bank(0, 9, b""), OOR),
    ("gmr270", lambda d: d.read_bank(8, 0, 1), OOR),
    ("gmr270", lambda d: d.read_bank(0, 4, 5), OOR),
    ("gmr270", lambda d: d.bank_checksum(8), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.INPUT, 2, 0, 0, b"\0\0"), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.INPUT, 0, 2, 0, b"\0\0"), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.INPUT, 0, 0, 255, b"\0\0\0\0"), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.INPUT, 0, 0, 0, b"\0\0\0"), BAD),
    ("extended", lambda d: d.load_lut(LutKind.INPUT, 0, 0, 65535, b"\0\0\0\0"), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.OUTPUT, 0, 3, 0, b"\0"), OOR),
    ("gmr270", lambda d: d.load_lut(LutKind.OUTPUT, 0, 0, 8191, b"\0\0"), OOR),
    ("gmr270", lambda d: d.load_lut(7, 0, 0, 0, b"\0"), BAD),
    ("gmr270", lambda d: d.set_selector(2, 0, Source.BANK, 0), OOR),
    ("gmr270", lambda d: d.set_selector(0, 2, Source.BANK, 0), OOR),
    ("gmr270", lambda d: d.set_selector(0, 0, Source.BANK, 8), OOR),
    ("gmr270", lambda d: d.set_selector(0, 0, Source.PREVIOUS, 0), STATE),
    ("gmr270", lambda d: d.set_selector(1, 0, Source.PREVIOUS, 3), OOR),
    ("gmr270", lambda d: d.set_selector(0, 0, Source.BANK_PAIR, 0, 1), UNS),
    ("extended", lambda d: d.set_selector(0, 0, Source.BANK_PAIR, 16, 1), OOR),
    ("extended", lambda d: d.set_selector(0, 0, Source.BANK_PAIR, 0, 16), OOR),
    ("gmr270", lambda d: d.set_selector(0, 0, 9, 0), BAD),
    ("gmr270", lambda d: d.set_alu(2, AluOp.ADD), OOR),
    ("gmr270", lambda d: d.set_alu(0, AluOp.SUB, 16), OOR),
    ("gmr270", lambda d: d.set_alu(0, 2), BAD),
    ("gmr270", lambda d: d.set_routing(2, Route.DISPLAY), OOR),
    ("gmr270", lambda d: d.set_routing(0, Route.WRITEBACK, 3, 0), OOR),
    ("gmr270", lambda d: d.set_routing(0, Route.WRITEBACK, 0, 8), OOR),
    ("gmr270", lambda d: d.set_routing(0, 5), BAD),
    ("gmr270", lambda d: d.set_display(DisplayMode.LIVE, 2), OOR),
    ("gmr270", lambda d: d.set_display(DisplayMode.BANKS, 0, (0, 8, 0)), OOR),
    ("gmr270", lambda d: d.set_display(DisplayMode.BANKS, 0, (0, 1)), BAD),
    ("gmr270", lambda d: d.set_display(3), BAD),
    ("gmr270", lambda d: d.trigger_pass(2), OOR),
]


def _snapshot(dev: Device) -> tuple[object, ...]:
    banks = tuple(dev.read_bank(b, 0, dev.profile.width * dev.profile.height)
                  for b in range(dev.profile.banks))
    dev.commit()
    dev.vblank()  # makes anything a refused command might have staged visible
    return (dev.profile, dev.pending, banks, dev.frame().tobytes())


@pytest.mark.parametrize(("profile", "call", "code"), CASES)
def test_refused_command_changes_nothing(
    profile: str, call: Callable[[Device], object], code: ErrorCode, engine: str
) -> None:
    dev = small(profile, 4, 2, engine)
    load(dev, 0, np.arange(8) * 3)
    dev.set_display(DisplayMode.BANKS, banks=(0, 1, 0))
    out_lut(dev, 0, 0, np.arange(8192) % 251)
    go_live(dev)
    before = _snapshot(dev)
    with pytest.raises(DeviceFault) as info:
        call(dev)
    assert info.value.code == code
    assert info.value.message and code.name in str(info.value)
    assert _snapshot(dev) == before


def test_refused_command_keeps_pending_flags() -> None:
    dev = small()
    dev.commit()
    with pytest.raises(DeviceFault):
        dev.set_alu(0, AluOp.ADD, 99)
    assert not dev.pending and dev.committing


def test_unknown_engine() -> None:
    with pytest.raises(ValueError, match="engine"):
        small(engine="turbo")


def test_empty_writes_at_the_end_are_accepted() -> None:
    dev = small()
    dev.load_bank(0, 8, b"")
    assert dev.read_bank(0, 8, 0) == b""
    dev.load_lut(LutKind.OUTPUT, 0, 0, 8192, b"")
