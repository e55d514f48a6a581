"""Every refused command raises DeviceFault with its typed code and changes nothing; on the
wire it is answered with that code, leaves the generation alone and counts in ``errors``;
and the SPEC's rules for unused fields, zero-length transfers and precedence hold."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from devicesim.core import Device
from devicesim.endpoint import Endpoint, Timing
from devicesim.errors import DeviceFault
from protocol import commands as c
from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source
from protocol.profile import get_profile

from .helpers import Wire, go_live, load, out_lut, small

OOR, BAD, UNS, STATE = (
    ErrorCode.OUT_OF_RANGE,
    ErrorCode.BAD_PAYLOAD,
    ErrorCode.UNSUPPORTED,
    ErrorCode.BAD_STATE,
)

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
    banks = tuple(
        dev.read_bank(b, 0, dev.profile.width * dev.profile.height)
        for b in range(dev.profile.banks)
    )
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


# --------------------------------------------------------------------------- on the wire

PROFILE_4x2 = get_profile("gmr270").with_size(4, 2)
REFUSED: list[tuple[c.Command, ErrorCode]] = [
    (c.Reset(513, 1), OOR),
    (c.LoadBank(8, 0, b"x"), OOR),
    (c.LoadBank(0, 8, b"x"), OOR),
    (c.ReadBank(0, 0, 70000), OOR),
    (c.BankChecksum(8), OOR),
    (c.LoadLut(LutKind.OUTPUT, 0, 0, 8192, b"\0"), OOR),
    (c.SetSelector(0, 0, Source.PREVIOUS, 9), STATE),  # BAD_STATE before the channel
    (c.SetSelector(0, 0, Source.BANK_PAIR, 99, 99), UNS),  # UNSUPPORTED before the banks
    (c.SetAlu(2, AluOp.ADD), OOR),
    (c.SetRouting(0, Route.WRITEBACK, 0, 8), OOR),
    (c.SetDisplay(DisplayMode.BANKS, 0, (0, 8, 0)), OOR),
    (c.TriggerPass(2), OOR),
    (c.ReadFrame(0, 25), OOR),
]


@pytest.mark.parametrize("timing", ["fast", "faithful"])
@pytest.mark.parametrize(("command", "code"), REFUSED, ids=[repr(r[0])[:40] for r in REFUSED])
def test_a_refused_command_has_no_effect_on_the_wire(
    command: c.Command, code: ErrorCode, timing: Timing
) -> None:
    with Device(PROFILE_4x2) as dev:
        host = Wire(Endpoint(dev, timing))
        host.call(c.LoadBank(0, 0, bytes(range(8))))
        before = host.call(c.Status())
        reply = host.call(command)
        assert isinstance(reply, c.ErrorReply) and reply.code == code, reply
        after = host.call(c.Status())
        assert isinstance(before, c.StatusReply) and isinstance(after, c.StatusReply)
        assert after.generation == before.generation
        assert after.errors == before.errors + 1  # a refusal counts, like a rejected frame
        assert (after.frame_crc, after.pending) == (before.frame_crc, before.pending)
        assert dev.read_bank(0, 0, 8) == bytes(range(8))


def test_which_rule_wins() -> None:
    """SPEC 2.8: session before payload, the record before the state, then field order."""
    with Device(PROFILE_4x2) as dev:
        endpoint = Endpoint(dev)
        host = Wire(endpoint)
        host.call(c.Identify())
        from protocol.framing import encode_frame

        # a stale frame with a bad payload: STALE_SESSION (the session comes first)
        bad = encode_frame(99, c.Opcode.SET_ALU, (b"\x00\x07",), session=12345)
        reply = host.send(bad)
        assert isinstance(reply, c.ErrorReply) and reply.code == c.ErrorCode.STALE_SESSION
        # a recorded frame is answered from the record even though it would fail now
        load = host.frame(c.LoadBank(0, 4, b"\x01\x02\x03\x04"))
        assert host.send(load) == c.Ack()
        host.call(c.Reset(2, 2))  # the load would now be out of range
        assert host.send(load) == c.Ack()
        assert dev.read_bank(0, 0, 4) == bytes(4)
        # a length over the reply limit is refused before the bank is looked at
        reply = host.call(c.ReadBank(99, 0, 70000))
        assert isinstance(reply, c.ErrorReply) and "70000" in reply.message


def test_unused_fields_are_ignored() -> None:
    with Device(PROFILE_4x2) as dev:
        host = Wire(Endpoint(dev))
        for command in [
            c.SetSelector(1, 0, Source.BANK, 2, index2=200),
            c.SetSelector(1, 1, Source.PREVIOUS, 1, index2=255),
            c.SetRouting(0, Route.DISPLAY, channel=9, bank=200),
            c.SetDisplay(DisplayMode.LIVE, 1, banks=(99, 99, 99)),
            c.SetDisplay(DisplayMode.BANKS, 9, banks=(1, 2, 3)),
        ]:
            assert host.call(command) == c.Ack(), command


def test_zero_length_transfers() -> None:
    with Device(PROFILE_4x2) as dev:
        host = Wire(Endpoint(dev, "faithful"))
        generation = host.endpoint.generation
        assert host.call(c.LoadBank(0, 8, b"")) == c.Ack()  # at the end: allowed
        assert host.call(c.ReadBank(0, 8, 0)) == c.BankData(0, 8, b"")
        assert host.call(c.ReadFrame(24, 0)) == c.FrameData(0, 24, b"")
        status = host.call(c.Status())
        assert isinstance(status, c.StatusReply) and not status.committing  # no new picture
        assert host.call(c.LoadLut(LutKind.OUTPUT, 0, 0, 8192, b"")) == c.Ack()
        status = host.call(c.Status())
        assert isinstance(status, c.StatusReply) and status.pending
        assert host.endpoint.generation == generation + 2  # both loads count
        for command in (c.LoadBank(0, 9, b""), c.ReadBank(0, 9, 0), c.ReadFrame(25, 0)):
            reply = host.call(command)
            assert isinstance(reply, c.ErrorReply) and reply.code == OOR, command
