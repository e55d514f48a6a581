"""An in-process stand-in for ``station.link.Link``: runs commands on a devicesim Device.

It has the Link's methods and counts the bytes the real link would put on the wire (every
command and reply encoded with ``protocol.codec``, chunked like the Link), so the
controller's wire costs can be tested without a pty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from devicesim.core import Device
from protocol import codec
from protocol import commands as c
from protocol.profile import Profile


@dataclass
class Stats:
    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0


class FakeLink:
    def __init__(self, profile: Profile, engine: str = "fast") -> None:
        self.device = Device(profile, engine)
        self.profile = profile
        self.stats = Stats()
        self.commands: list[c.Command] = []
        self._seq = 0
        self.last_frame_number: int | None = None

    # ------------------------------------------------------------------ accounting

    def _count(self, command: c.Command, reply: c.Reply | None = None) -> None:
        self._seq = (self._seq + 1) & 0xFFFF
        self.stats.bytes_sent += len(codec.encode(self._seq, command))
        self.stats.frames_sent += 1
        reply = reply if reply is not None else c.Ack()
        opcode = codec.encode_payload(command)[0]
        self.stats.bytes_received += len(codec.encode(self._seq, reply, reply_to=opcode))
        self.commands.append(command)

    def _chunk(self, kind: type[Any]) -> int:
        return codec.max_data(kind, self.profile.max_payload)

    # ------------------------------------------------------------------ Link methods

    def send_many(self, commands: list[c.Command]) -> list[c.Reply]:
        """Staged writes, as the controller batches them."""
        for cmd in commands:
            self.send(cmd)
        return [c.Ack() for _ in commands]

    def send(self, cmd: c.Command) -> c.Reply:
        if isinstance(cmd, c.LoadLut):
            self._count(cmd)
            self.device.load_lut(cmd.kind, cmd.processor, cmd.index, cmd.offset, cmd.data)
        elif isinstance(cmd, c.SetSelector):
            self._count(cmd)
            self.device.set_selector(cmd.processor, cmd.path, cmd.source, cmd.index, cmd.index2)
        elif isinstance(cmd, c.SetAlu):
            self._count(cmd)
            self.device.set_alu(cmd.processor, cmd.op, cmd.shift)
        elif isinstance(cmd, c.SetRouting):
            self._count(cmd)
            self.device.set_routing(cmd.processor, cmd.route, cmd.channel, cmd.bank)
        elif isinstance(cmd, c.SetDisplay):
            self._count(cmd)
            self.device.set_display(cmd.mode, cmd.processor, cmd.banks)
        else:
            raise NotImplementedError(type(cmd).__name__)
        return c.Ack()

    def reset(self, width: int = 0, height: int = 0) -> None:
        self._count(c.Reset(width, height))
        self.device.reset(width, height)
        if width and height:
            self.profile = self.profile.with_size(width, height)

    def load_bank(self, bank: int, data: Any, *, offset: int = 0, verify: bool = True) -> None:
        raw = bytes(np.ascontiguousarray(data).reshape(-1).view(np.uint8))
        step = self._chunk(c.LoadBank)
        for start in range(0, len(raw), step):
            cmd = c.LoadBank(bank, offset + start, raw[start : start + step])
            self._count(cmd)
            self.device.load_bank(bank, offset + start, cmd.data)
        if verify:
            crc = self.device.bank_checksum(bank)
            self._count(c.BankChecksum(bank), c.ChecksumReply(crc))

    def load_lut(self, kind: c.LutKind, processor: int, index: int, values: Any,
                 offset: int = 0) -> None:
        arr = np.asarray(values)
        dtype = np.dtype("<i2") if kind == c.LutKind.INPUT else np.dtype("u1")
        if arr.size and (arr.min() < np.iinfo(dtype).min or arr.max() > np.iinfo(dtype).max):
            raise ValueError("LUT values out of range")
        raw = arr.astype(dtype).tobytes()
        step = (self._chunk(c.LoadLut) // dtype.itemsize) * dtype.itemsize
        for start in range(0, len(raw), step):
            cmd = c.LoadLut(kind, processor, index, offset + start // dtype.itemsize,
                            raw[start : start + step])
            self._count(cmd)
            self.device.load_lut(kind, processor, index, cmd.offset, cmd.data)

    def set_selector(self, processor: int, path: int, source: c.Source, index: int = 0,
                     index2: int = 0) -> None:
        self._count(c.SetSelector(processor, path, c.Source(source), index, index2))
        self.device.set_selector(processor, path, source, index, index2)

    def set_alu(self, processor: int, op: c.AluOp, shift: int = 0) -> None:
        self._count(c.SetAlu(processor, c.AluOp(op), shift))
        self.device.set_alu(processor, op, shift)

    def set_routing(self, processor: int, route: c.Route, channel: int = 0,
                    bank: int = 0) -> None:
        self._count(c.SetRouting(processor, c.Route(route), channel, bank))
        self.device.set_routing(processor, route, channel, bank)

    def set_display(self, mode: c.DisplayMode, processor: int = 0,
                    banks: Any = (0, 0, 0)) -> None:
        b = tuple(int(x) for x in banks)
        self._count(c.SetDisplay(c.DisplayMode(mode), processor, b))  # type: ignore[arg-type]
        self.device.set_display(mode, processor, b)

    def commit(self) -> int:
        self.device.commit()
        self.device.vblank()
        frame = self.device.frame_number
        self._count(c.Commit(), c.CommitReply(frame))
        return frame

    def trigger_pass(self, processor: int) -> int:
        if self.device.committing:
            self.device.vblank()
        self.device.trigger_pass(processor)
        frame = self.device.frame_number
        self._count(c.TriggerPass(processor), c.PassReply(frame))
        return frame

    def read_frame(self) -> np.ndarray:
        frame = np.array(self.device.frame())
        self.last_frame_number = self.device.frame_number
        return frame

    def read_bank(self, bank: int) -> bytes:
        return bytes(np.asarray(self.device.bank(bank)).reshape(-1))
