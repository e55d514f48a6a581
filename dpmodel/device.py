"""The ``Device`` facade: one method per command, every argument checked against the profile.

A method either does its whole job or raises ``DeviceFault`` having changed nothing, so the
endpoint can answer a refused command with an ``ErrorReply`` and carry on.  The facade is a
pure library: no I/O, no clock.  Timing is the caller's: ``commit`` only requests,
``vblank`` is the vertical blank that applies the request, and ``trigger_pass`` evaluates the
live state as it is (a caller honouring SPEC section 1 calls ``vblank`` first while
``committing`` is true).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from protocol import commands as c
from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source
from protocol.profile import Profile

from .errors import DeviceFault
from .fast import BLOCK_PIXELS, FastEngine
from .reference import ReferenceEngine
from .state import Alu, DeviceState, Display, Routing, Selector, input_lut_size

__all__ = ["Device", "ENGINES", "rgb_from_rgbx"]

ENGINES = ("fast", "staged")

U8 = npt.NDArray[np.uint8]


def _fault(code: ErrorCode, message: str) -> DeviceFault:
    return DeviceFault(code, message)


def _check_range(value: int, limit: int, what: str) -> None:
    if not 0 <= value < limit:
        raise _fault(ErrorCode.OUT_OF_RANGE, f"{what} {value} not in 0..{limit - 1}")


def _enum(
    kind: type[Source] | type[AluOp] | type[Route] | type[DisplayMode] | type[LutKind],
    value: int,
    what: str,
) -> int:
    try:
        return int(kind(value))
    except ValueError:
        raise _fault(ErrorCode.BAD_PAYLOAD, f"{what} {value} is not a known value") from None


class Device:
    """An emulated display processor (SPEC section 1) built from a profile.

    Parameters
    ----------
    profile : Profile
        The device's limits and default frame size; ``reset`` may change the frame size.
    engine : {"fast", "staged"}
        ``"fast"``: composed tables, cached 16-bit keys and frames, threads on large frames.
        ``"staged"``: the stage-by-stage reference.  Both give the same bytes.
    threads, thread_pixels, block_pixels, wide_pixels : int
        Fast engine only: worker threads, the frame size from which they are used, the
        pixels per block of a chain of gathers, and the frame size from which a displayed
        bank pair's key is also kept widened for a single gather.

    Examples
    --------
    >>> from protocol.profile import get_profile
    >>> dev = Device(get_profile("gmr270"))
    >>> dev.load_lut(LutKind.OUTPUT, 0, 0, 4096, bytes([200]))
    >>> dev.commit(); dev.vblank()
    True
    >>> int(dev.frame()[0, 0, 0])
    200
    """

    def __init__(
        self,
        profile: Profile,
        engine: str = "fast",
        *,
        threads: int = 2,
        thread_pixels: int = FastEngine.THREAD_PIXELS,
        block_pixels: int = BLOCK_PIXELS,
        wide_pixels: int = FastEngine.WIDE_PIXELS,
    ) -> None:
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
        entries = profile.output_lut_entries
        if entries < 2 or entries & (entries - 1) or entries > 1 << profile.alu_bits:
            raise ValueError(
                f"profile {profile.name!r}: output LUTs of {entries} entries are "
                f"not a power of two between 2 and 2 ** alu_bits"
            )
        self.engine = engine
        self._state = DeviceState(profile)
        self._view: tuple[U8, U8] | None = None  # (RGBX frame, its RGB view)
        self._rgb: tuple[U8, U8, int | None] | None = None  # (RGBX frame, RGB copy, CRC)
        self._engine: FastEngine | ReferenceEngine = (
            FastEngine(threads, thread_pixels, block_pixels, wide_pixels)
            if engine == "fast"
            else ReferenceEngine()
        )

    # ----------------------------------------------------------------- status

    @property
    def profile(self) -> Profile:
        """The profile at the current frame size (what IDENTIFY reports)."""
        return self._state.profile

    @property
    def frame_number(self) -> int:
        """Vertical blanks so far: the number of the frame now displayed."""
        return self._state.frame_number

    @property
    def pending(self) -> bool:
        """Staged changes not yet committed."""
        return self._state.pending

    @property
    def committing(self) -> bool:
        """A commit waits for the next vertical blank."""
        return self._state.committing

    def close(self) -> None:
        """Release the fast engine's worker threads (the device stays usable)."""
        self._engine.close()

    def __enter__(self) -> Device:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- reset and banks

    def reset(self, width: int = 0, height: int = 0) -> None:
        """Zero everything; a nonzero ``width``/``height`` sets a new frame size (0 keeps the
        current one)."""
        prof = self._state.profile
        try:
            profile = prof.with_size(width or prof.width, height or prof.height)
        except ValueError as exc:  # outside max_width x max_height
            raise _fault(ErrorCode.OUT_OF_RANGE, str(exc)) from None
        self._state.clear(profile)

    def _check_span(self, bank: int, offset: int, length: int) -> None:
        _check_range(bank, self._state.profile.banks, "bank")
        size = self._state.pixels
        if offset < 0 or length < 0 or offset + length > size:
            raise _fault(
                ErrorCode.OUT_OF_RANGE,
                f"bytes {offset}..{offset + length} outside bank of {size} bytes",
            )

    def load_bank(self, bank: int, offset: int, data: bytes) -> None:
        """Write ``data`` into bank ``bank`` from byte ``offset`` (not staged)."""
        self._check_span(bank, offset, len(data))
        if data:
            self._state.banks.write(bank, offset, np.frombuffer(data, np.uint8))
            self._state.bank_written(bank, offset, offset + len(data))

    def read_bank(self, bank: int, offset: int, length: int) -> bytes:
        """``length`` bytes of bank ``bank`` from byte ``offset``."""
        self._check_span(bank, offset, length)
        return self._state.banks[bank][offset : offset + length].tobytes()

    def bank_checksum(self, bank: int) -> int:
        """CRC-32 (``zlib.crc32``) of the whole bank."""
        _check_range(bank, self._state.profile.banks, "bank")
        return zlib.crc32(self._state.banks[bank].data)

    def bank(self, bank: int) -> U8:
        """A read-only (height, width) view of bank ``bank`` (for tests and the video side)."""
        _check_range(bank, self._state.profile.banks, "bank")
        prof = self._state.profile
        view: U8 = self._state.banks[bank].reshape(prof.height, prof.width).view()
        view.flags.writeable = False
        return view

    # ----------------------------------------------------------------- staged configuration

    def _check_processor(self, processor: int) -> None:
        _check_range(processor, self._state.profile.processors, "processor")

    def load_lut(self, kind: int, processor: int, index: int, offset: int, data: bytes) -> None:
        """Stage entries ``offset ..`` of an input (int16 LE) or output (uint8) LUT."""
        kind = _enum(LutKind, kind, "LUT kind")
        prof = self._state.profile
        self._check_processor(processor)
        values: npt.NDArray[np.int16] | U8
        if kind == LutKind.INPUT:
            _check_range(index, prof.paths, "path")
            if len(data) % 2:
                raise _fault(ErrorCode.BAD_PAYLOAD, "input LUT data must be whole int16 values")
            values = np.frombuffer(data, dtype="<i2")
            size = input_lut_size(prof)
        else:
            _check_range(index, prof.output_luts, "output channel")
            values = np.frombuffer(data, dtype=np.uint8)
            size = prof.output_lut_entries
        if offset < 0 or offset + len(values) > size:
            raise _fault(
                ErrorCode.OUT_OF_RANGE,
                f"entries {offset}..{offset + len(values)} outside LUT of {size} entries",
            )
        staged = self._state.staged
        table = staged.input_luts if kind == LutKind.INPUT else staged.output_luts
        table[processor, index, offset : offset + len(values)] = values
        self._state.staged_written()

    def set_selector(
        self, processor: int, path: int, source: int, index: int = 0, index2: int = 0
    ) -> None:
        """Stage what input path ``path`` of ``processor`` reads."""
        source = _enum(Source, source, "source")
        prof = self._state.profile
        self._check_processor(processor)
        _check_range(path, prof.paths, "path")
        if source == Source.BANK:
            _check_range(index, prof.banks, "bank")
            index2 = 0
        elif source == Source.PREVIOUS:
            if processor == 0:
                raise _fault(ErrorCode.BAD_STATE, "processor 0 has no previous processor")
            _check_range(index, prof.output_luts, "previous output channel")
            index2 = 0
        else:
            if not prof.bank_pairs:
                raise _fault(
                    ErrorCode.UNSUPPORTED, f"profile {prof.name!r} offers no bank-pair addressing"
                )
            _check_range(index, prof.banks, "high bank")
            _check_range(index2, prof.banks, "low bank")
        self._state.staged.selectors[processor][path] = Selector(Source(source), index, index2)
        self._state.staged_written()

    def set_alu(self, processor: int, op: int, shift: int = 0) -> None:
        """Stage the ALU of ``processor``: ``sat((A op B) >> shift)``."""
        op = _enum(AluOp, op, "ALU op")
        self._check_processor(processor)
        _check_range(shift, self._state.profile.input_lut_bits, "shift")
        self._state.staged.alus[processor] = Alu(AluOp(op), shift)
        self._state.staged_written()

    def set_routing(self, processor: int, route: int, channel: int = 0, bank: int = 0) -> None:
        """Stage where a triggered pass of ``processor`` sends its output."""
        route = _enum(Route, route, "route")
        prof = self._state.profile
        self._check_processor(processor)
        if route == Route.WRITEBACK:
            _check_range(channel, prof.output_luts, "output channel")
            _check_range(bank, prof.banks, "bank")
        else:
            channel = bank = 0
        self._state.staged.routings[processor] = Routing(Route(route), channel, bank)
        self._state.staged_written()

    def set_display(self, mode: int, processor: int = 0, banks: Sequence[int] = (0, 0, 0)) -> None:
        """Stage what the video output shows: a live processor or three banks."""
        mode = _enum(DisplayMode, mode, "display mode")
        prof = self._state.profile
        if mode == DisplayMode.LIVE:
            self._check_processor(processor)
            display = Display(DisplayMode.LIVE, processor)
        else:
            if len(banks) != 3:
                raise _fault(ErrorCode.BAD_PAYLOAD, "display needs three banks")
            for b in banks:
                _check_range(b, prof.banks, "bank")
            display = Display(DisplayMode.BANKS, 0, (banks[0], banks[1], banks[2]))
        self._state.staged.display = display
        self._state.staged_written()

    # ----------------------------------------------------------------- commit, blank, pass

    def commit(self) -> None:
        """Request that the staged state, as it is now, goes live at the next vertical blank."""
        self._state.request_commit()

    def vblank(self) -> bool:
        """The vertical blank: apply a requested commit, count the frame.

        Returns True if a commit took effect.
        """
        return self._state.vertical_blank()

    def trigger_pass(self, processor: int) -> None:
        """Evaluate ``processor`` on the live state and apply its routing.

        A WRITEBACK pass computes the whole frame before writing, so it may read the bank it
        writes; a DISPLAY pass has no effect beyond what the display already shows.
        """
        self._check_processor(processor)
        routing = self._state.live.routings[processor]
        if routing.route != Route.WRITEBACK:
            return
        if isinstance(self._engine, FastEngine):  # gathered straight into the bank
            self._engine.write_back(self._state, processor, routing.channel, routing.bank)
            return
        out = self._engine.channel(self._state, processor, routing.channel)
        self._state.banks.store(routing.bank, out)
        self._state.bank_written(routing.bank)

    # ----------------------------------------------------------------- commands

    def execute(self, command: c.Command) -> None:
        """Do what a state-changing command does, the vertical blank of a commit at once.

        The host's shadow of the device feeds it the commands it sent, so the model it
        predicts the frame with is driven exactly as the device is (no timing: a COMMIT is
        live before the next command, as a pass waits for it on the device).  Queries
        change nothing and are ignored.
        """
        match command:
            case c.Reset(width=width, height=height):
                self.reset(width, height)
            case c.LoadBank(bank=bank, offset=offset, data=data):
                self.load_bank(bank, offset, data)
            case c.LoadLut(kind=kind, processor=p, index=index, offset=offset, data=data):
                self.load_lut(kind, p, index, offset, data)
            case c.SetSelector(processor=p, path=path, source=source, index=i, index2=i2):
                self.set_selector(p, path, source, i, i2)
            case c.SetAlu(processor=p, op=op, shift=shift):
                self.set_alu(p, op, shift)
            case c.SetRouting(processor=p, route=route, channel=channel, bank=bank):
                self.set_routing(p, route, channel, bank)
            case c.SetDisplay(mode=mode, processor=p, banks=banks):
                self.set_display(mode, p, banks)
            case c.Commit():
                self.commit()
                self.vblank()
            case c.TriggerPass(processor=p):
                if self.committing:
                    self.vblank()
                self.trigger_pass(p)
            case _:
                pass

    @property
    def banks_held(self) -> tuple[int, ...]:
        """The banks that hold memory: those written since the last reset."""
        return self._state.banks.allocated

    def frame_rgbx(self) -> U8:
        """The displayed frame, (height, width, 4) uint8 RGBX with X = 0, C-contiguous and
        read-only: the engine's own buffer (what the video output copies in one go)."""
        return self._engine.frame_rgbx(self._state)

    def frame(self) -> U8:
        """The displayed frame, (height, width, 3) uint8 RGB, read-only.

        A strided view of ``frame_rgbx`` (not C-contiguous; ``frame_rgb`` is), the same
        object while the frame is unchanged.
        """
        rgbx = self.frame_rgbx()
        if self._view is None or self._view[0] is not rgbx:
            self._view = (rgbx, rgbx[..., :3])
        return self._view[1]

    def frame_rgb(self) -> U8:
        """The displayed frame as C-contiguous (height, width, 3) RGB (READ_FRAME's bytes),
        made on demand once per frame."""
        rgbx = self.frame_rgbx()
        if self._rgb is None or self._rgb[0] is not rgbx:
            self._rgb = (rgbx, rgb_from_rgbx(rgbx), None)
        return self._rgb[1]

    def frame_crc(self) -> int:
        """CRC-32 of the displayed frame's RGB bytes (what STATUS reports), cached with it."""
        self.frame_rgb()
        assert self._rgb is not None
        rgbx, rgb, crc = self._rgb
        if crc is None:
            crc = zlib.crc32(rgb.data)
            self._rgb = (rgbx, rgb, crc)
        return crc


def rgb_from_rgbx(rgbx: U8) -> U8:
    """Contiguous (H, W, 3) RGB from (H, W, 4) RGBX, read-only, in one pass.

    Word ``i`` is stored at byte ``3 i`` as an unaligned uint32: its fourth byte spills onto
    the first byte of pixel ``i + 1``, which the next word then overwrites; the last pixel
    is copied as three bytes.  (A strided ``rgbx[..., :3]`` copy takes about ten times as
    long: NumPy copies it three bytes at a time.)
    """
    height, width = rgbx.shape[0], rgbx.shape[1]
    n = height * width
    pixels = np.ascontiguousarray(rgbx).reshape(n, 4)
    buf = np.empty(3 * n, dtype=np.uint8)
    if n:
        words: npt.NDArray[np.uint32] = np.ndarray(
            (n - 1,), dtype=np.uint32, buffer=buf, strides=(3,)
        )
        np.copyto(words, pixels[:-1].view(np.uint32).ravel())
        buf[3 * n - 3 : 3 * n] = pixels[-1, :3]
    rgb = buf.reshape(height, width, 3)
    rgb.flags.writeable = False
    return rgb
