"""Helpers for the device tests: small devices, LUT writers, ALU read-back, and an
in-process host for the endpoint."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from devicesim.core import Device
from devicesim.endpoint import Endpoint
from protocol import commands as c
from protocol.commands import LutKind
from protocol.connection import Connection, NeedData, Received
from protocol.profile import get_profile


def small(
    profile: str = "gmr270", width: int = 4, height: int = 2, engine: str = "fast", **options: int
) -> Device:
    """A device of the named profile configured for a tiny frame."""
    return Device(get_profile(profile).with_size(width, height), engine, **options)


def in_lut(dev: Device, p: int, path: int, values: Sequence[int], offset: int = 0) -> None:
    dev.load_lut(LutKind.INPUT, p, path, offset, np.asarray(values, dtype="<i2").tobytes())


def out_lut(
    dev: Device, p: int, c: int, values: Sequence[int] | np.ndarray, offset: int = 0
) -> None:
    dev.load_lut(LutKind.OUTPUT, p, c, offset, np.asarray(values, dtype=np.uint8).tobytes())


def decoding_out_luts(dev: Device, p: int) -> None:
    """Output LUTs from which the ALU result can be read back: r + 4096 = R + 256 * G."""
    i = np.arange(8192)
    out_lut(dev, p, 0, i % 256)
    out_lut(dev, p, 1, i // 256)
    out_lut(dev, p, 2, 255 - i % 256)


def alu_result(frame: np.ndarray) -> np.ndarray:
    """The signed ALU result per pixel, from a frame made with ``decoding_out_luts``."""
    f = frame.astype(np.int64)
    return f[..., 0] + 256 * f[..., 1] - 4096


def load(dev: Device, bank: int, values: Sequence[int] | np.ndarray) -> None:
    dev.load_bank(bank, 0, np.asarray(values, dtype=np.uint8).tobytes())


def go_live(dev: Device) -> None:
    dev.commit()
    dev.vblank()


class Wire:
    """A host in process, speaking the real protocol to an ``Endpoint``: one command in,
    its one reply out (the clock ticks while a faithful command waits)."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.conn = Connection("host")
        self.seq = 0

    def frame(self, command: c.Command) -> bytes:
        self.seq += 1
        return self.conn.send(self.seq, command)

    def replies(self, data: bytes) -> list[c.Reply]:
        self.conn.receive_data(data)
        out = []
        while not isinstance(event := self.conn.next_event(), NeedData):
            assert isinstance(event, Received) and isinstance(event.message, c.Reply)
            out.append(event.message)
        return out

    def call(self, command: c.Command) -> c.Reply:
        return self.send(self.frame(command))

    def send(self, frame: bytes) -> c.Reply:
        replies = self.replies(self.endpoint.receive(frame))
        for _ in range(4):
            if replies:
                break
            replies = self.replies(self.endpoint.vblank())
        assert len(replies) == 1, replies
        return replies[0]
