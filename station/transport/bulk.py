"""Bulk commands cut into chunks, and their replies put back together.

A LOAD_BANK, LOAD_LUT, READ_BANK, READ_FRAME or READ_FRAME_Z may move more data than one
frame carries, or more than gets through a bad line.  A ``BulkJob`` hands out byte ranges
of its command's data at whatever chunk size the link asks for at the moment, takes back a
range whose chunk was given up (to cut it again, smaller), and assembles the read data; the
link decides the sizes and keeps time.  Loading or reading the same bytes twice has no
other effect, which is what makes cutting a lost chunk again safe.

A READ_FRAME_Z reads a compressed stream whose length only its replies tell: a slice may
come back shorter than asked (at the stream's end), and each slice names the picture it
comes from (``pictures``), so the link can tell a stream read whole from one spliced
together from two pictures.
"""

from __future__ import annotations

from collections import deque

from protocol import commands as c
from station.errors import LinkError

__all__ = ["BulkJob", "bulk_size"]


def bulk_size(command: c.Command) -> int:
    """Bytes of data a command moves that may be cut into chunks (0: sent whole)."""
    if isinstance(command, c.LoadBank | c.LoadLut):
        return len(command.data)
    if isinstance(command, c.ReadBank | c.ReadFrame | c.ReadFrameZ):
        return command.length
    return 0


class BulkJob:
    """One command of a batch; a bulk one is cut into parts at the link's chunk size.

    Parts are byte ranges of the command's data; a lost part may come back (``redo``) to be
    cut again smaller.  Reads are assembled into ``buffer``.
    """

    def __init__(self, command: c.Command) -> None:
        self.command = command
        self.size = bulk_size(command)
        self.align = 2 if isinstance(command, c.LoadLut) and command.kind == c.LutKind.INPUT else 1
        self.kind: type[c.Command] | type[c.Reply] = type(command)
        if isinstance(command, c.ReadBank):
            self.kind = c.BankData
        elif isinstance(command, c.ReadFrame):
            self.kind = c.FrameData
        elif isinstance(command, c.ReadFrameZ):
            self.kind = c.FrameZData
        self._cursor = 0
        self._whole_sent = False
        self.redo: deque[tuple[int, int]] = deque()
        self.open = 0
        self.reply: c.Reply | None = None
        reads = isinstance(command, c.ReadBank | c.ReadFrame | c.ReadFrameZ)
        self.buffer = bytearray(self.size) if reads else None
        self.frames: set[int] = set()
        #: READ_FRAME_Z: the (frame CRC, stream length) of every slice's picture
        self.pictures: set[tuple[int, int]] = set()

    @property
    def has_parts(self) -> bool:
        if self.size == 0:
            return not self._whole_sent
        return bool(self.redo) or self._cursor < self.size

    @property
    def finished(self) -> bool:
        return not self.has_parts and self.open == 0

    def next_part(self, chunk: int) -> tuple[int, int]:
        """The next byte range to send, at most ``chunk`` long (a whole command: (0, 0))."""
        self.open += 1
        if self.size == 0:
            self._whole_sent = True
            return 0, 0
        chunk = max(self.align, chunk - chunk % self.align)
        if self.redo:
            start, length = self.redo.popleft()
            if length > chunk:
                self.redo.appendleft((start + chunk, length - chunk))
                length = chunk
            return start, length
        start, length = self._cursor, min(chunk, self.size - self._cursor)
        self._cursor += length
        return start, length

    def part(self, start: int, length: int) -> c.Command:
        cmd = self.command
        if self.size == 0:
            return cmd
        if isinstance(cmd, c.LoadBank):
            return c.LoadBank(cmd.bank, cmd.offset + start, cmd.data[start : start + length])
        if isinstance(cmd, c.LoadLut):
            return c.LoadLut(
                cmd.kind,
                cmd.processor,
                cmd.index,
                cmd.offset + start // self.align,
                cmd.data[start : start + length],
            )
        if isinstance(cmd, c.ReadBank):
            return c.ReadBank(cmd.bank, cmd.offset + start, length)
        if isinstance(cmd, c.ReadFrameZ):
            return c.ReadFrameZ(cmd.offset + start, length)
        assert isinstance(cmd, c.ReadFrame)
        return c.ReadFrame(cmd.offset + start, length)

    def give_back(self, start: int, length: int) -> None:
        """A part was given up: send its range again later (cut at the chunk size then)."""
        self.open -= 1
        if self.size == 0:
            self._whole_sent = False
        else:
            self.redo.append((start, length))

    def complete(self, part: c.Command, start: int, reply: c.Reply) -> None:
        self.open -= 1
        self.reply = self.reply or reply
        if self.buffer is None:
            return
        if isinstance(part, c.ReadFrameZ):
            # a slice is short only at the stream's end (of its own picture's stream)
            ok = (
                isinstance(reply, c.FrameZData)
                and reply.offset == part.offset
                and (len(reply.data) == min(part.length, max(0, reply.total - part.offset)))
            )
            if ok:
                assert isinstance(reply, c.FrameZData)
                self.frames.add(reply.frame)
                self.pictures.add((reply.frame_crc, reply.total))
        elif isinstance(part, c.ReadBank):
            ok = isinstance(reply, c.BankData) and (reply.bank, reply.offset, len(reply.data)) == (
                part.bank,
                part.offset,
                part.length,
            )
        else:
            assert isinstance(part, c.ReadFrame)
            ok = isinstance(reply, c.FrameData) and (reply.offset, len(reply.data)) == (
                part.offset,
                part.length,
            )
            if ok:
                assert isinstance(reply, c.FrameData)
                self.frames.add(reply.frame)
        if not ok:
            raise LinkError(f"protocol violated: {type(reply).__name__} does not match {part!r}")
        data = reply.data  # type: ignore[attr-defined]
        self.buffer[start : start + len(data)] = data

    def result(self) -> c.Reply:
        cmd = self.command
        if self.buffer is None or self.size == 0:
            assert self.reply is not None
            return self.reply
        if isinstance(cmd, c.ReadBank):
            return c.BankData(cmd.bank, cmd.offset, bytes(self.buffer))
        if isinstance(cmd, c.ReadFrameZ):
            # the picture of the first slice; ``pictures`` says whether all agree
            assert isinstance(self.reply, c.FrameZData)
            crc, total = self.reply.frame_crc, self.reply.total
            end = min(self.size, max(0, total - cmd.offset))
            return c.FrameZData(max(self.frames), crc, total, cmd.offset, bytes(self.buffer[:end]))
        assert isinstance(cmd, c.ReadFrame)
        return c.FrameData(max(self.frames), cmd.offset, bytes(self.buffer))
