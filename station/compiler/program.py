"""The device program: the state the station wants the device in, step by step.

A program holds the banks to load (by device index), then one or more *steps*.  A step is
the configuration of the processors it uses (selectors, input LUTs, ALU, output LUTs,
routing), committed at once, followed by the passes it triggers; the last step also sets the
display.  Most programs have one step; a per-channel evaluation (colour albedo or colour
haze) needs one configuration per channel and so one step each.

A colour program whose three display banks are written by several passes may carry two
*display sets* (double buffering): the controller writes the set not on the screen and
switches the display to it once every channel is there (``on_display_set``).

``care`` masks say which LUT entries any pixel can reach: the others are left as the device
has them (the diff never sends them), which is what makes a sun move cheap.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol.commands import AluOp, DisplayMode, Route, Source

__all__ = ["PathConfig", "ProcessorConfig", "PassSpec", "DisplayConfig", "Step",
           "DeviceProgram"]


@dataclass(frozen=True)
class PathConfig:
    """What one input path reads (SET_SELECTOR)."""

    source: Source
    index: int = 0
    index2: int = 0


@dataclass(frozen=True)
class DisplayConfig:
    mode: DisplayMode
    processor: int = 0
    banks: tuple[int, int, int] = (0, 0, 0)


@dataclass(eq=False)
class ProcessorConfig:
    """Everything one processor holds for one evaluation."""

    paths: tuple[PathConfig, PathConfig]
    luts_in: tuple[np.ndarray, np.ndarray]  #: int16, input LUT entries
    care_in: tuple[np.ndarray, np.ndarray]  #: bool, entries some pixel reaches
    op: AluOp
    shift: int
    luts_out: np.ndarray  #: (3, 8192) uint8
    care_out: np.ndarray  #: (8192,) bool
    route: Route = Route.DISPLAY
    channel: int = 0
    bank: int = 0
    label: str = ""
    out_channels: tuple[int, ...] = (0, 1, 2)  #: output channels anything reads
    _sig: str | None = field(default=None, repr=False)

    def signature(self) -> str:
        """Hash of everything that determines the output (reachable entries only)."""
        if self._sig is None:
            h = hashlib.blake2b(digest_size=12)
            for p in self.paths:
                h.update(bytes((int(p.source), p.index, p.index2)))
            for lut, care in zip(self.luts_in, self.care_in, strict=True):
                h.update(np.ascontiguousarray(lut[care]).data)
                h.update(np.packbits(care).data)
            h.update(bytes((int(self.op), self.shift)))
            h.update(bytes(self.out_channels))
            h.update(np.ascontiguousarray(self.luts_out[list(self.out_channels)][:, self.care_out])
                     .data)
            h.update(np.packbits(self.care_out).data)
            self._sig = h.hexdigest()
        return self._sig


@dataclass(frozen=True)
class PassSpec:
    """TRIGGER_PASS ``processor``; it writes ``bank`` and reads ``reads`` (device banks)."""

    processor: int
    bank: int
    reads: tuple[int, ...]
    cascade: bool  #: the pass evaluates processor - 1 too (a PREVIOUS path)
    label: str = ""


@dataclass
class Step:
    processors: dict[int, ProcessorConfig]
    passes: list[PassSpec]
    display: DisplayConfig | None = None  #: the last step sets the display


@dataclass
class DeviceProgram:
    """Desired device state for one aspect (see the module docstring)."""

    frame: tuple[int, int]  #: (height, width) of the device frame
    region: tuple[int, int]  #: (height, width) of the scene at the frame's top-left
    banks: dict[int, np.ndarray]  #: device bank index -> (H, W) uint8 contents to load
    bank_digest: dict[int, str]  #: content hash per loaded bank
    steps: list[Step]
    display: DisplayConfig
    plan: dict[str, Any]
    #: (set 0, set 1) display banks R, G, B; the program as compiled writes and shows set 0
    display_sets: tuple[tuple[int, int, int], tuple[int, int, int]] | None = None

    @property
    def passes(self) -> list[PassSpec]:
        return [p for s in self.steps for p in s.passes]

    def on_display_set(self, which: int) -> DeviceProgram:
        """The same program writing and showing display set ``which`` (0: itself)."""
        if self.display_sets is None or which == 0:
            return self
        to = dict(zip(self.display_sets[0], self.display_sets[which], strict=True))

        def cfg(c: ProcessorConfig) -> ProcessorConfig:
            if c.route != Route.WRITEBACK or c.bank not in to:
                return c
            return dataclasses.replace(c, bank=to[c.bank])

        def disp(d: DisplayConfig | None) -> DisplayConfig | None:
            if d is None or d.mode != DisplayMode.BANKS:
                return d
            return DisplayConfig(d.mode, d.processor,
                                 (to.get(d.banks[0], d.banks[0]), to.get(d.banks[1], d.banks[1]),
                                  to.get(d.banks[2], d.banks[2])))

        steps = [Step({p: cfg(c) for p, c in s.processors.items()},
                      [dataclasses.replace(q, bank=to.get(q.bank, q.bank),
                                           reads=tuple(to.get(b, b) for b in q.reads))
                       for q in s.passes], disp(s.display)) for s in self.steps]
        display = disp(self.display)
        assert display is not None
        plan = dict(self.plan, display="BANKS {} {} {}".format(*display.banks))
        return dataclasses.replace(self, steps=steps, display=display, plan=plan)
