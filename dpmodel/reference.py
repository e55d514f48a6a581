"""The stage-by-stage reference engine: SPEC section 1 written out literally.

Every stage is a separate NumPy step over the whole frame (input LUTs gathered into int32,
add or subtract, arithmetic shift, saturation to ``alu_bits``, output LUTs indexed by the
result's top bits), with no caching
and no composition, so it is easy to check against the specification.  The fast engine
must produce the same bytes; the property tests compare the two.

Being staged, it can also say what a frame's ALU did: ``saturation`` counts the pixels whose
result was clipped to the ALU's range in each processor evaluated, and how many of them had
no input at the LUT extreme that a program uses on purpose to force the clip (``lut_max``
to the top, ``lut_min`` to the bottom), so a host can tell a planned clip from an overflow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Source
from protocol.profile import Profile

from .state import Config, DeviceState

__all__ = ["ReferenceEngine", "Saturation"]

U8 = npt.NDArray[np.uint8]
I32 = npt.NDArray[np.int32]


@dataclass(frozen=True)
class Saturation:
    """Pixels of one processor evaluation whose ALU result was clipped, a diagnostic.

    ``high`` / ``low``: clipped to ``alu_max`` / ``alu_min``; ``high_forced`` /
    ``low_forced``: those of them where an input path held ``lut_max`` / ``lut_min`` (the
    value a program puts in a LUT to force that clip, e.g. to mark the sky or an exact 0).
    """

    high: int
    low: int
    high_forced: int
    low_forced: int

    @property
    def high_unforced(self) -> int:
        """Clipped to the top although no input held ``lut_max``: an overflow."""
        return self.high - self.high_forced

    @property
    def low_unforced(self) -> int:
        """Clipped to the bottom although no input held ``lut_min``."""
        return self.low - self.low_forced


class ReferenceEngine:
    """Evaluates processors from the live state on every call."""

    name = "staged"

    def outputs(self, state: DeviceState, processor: int) -> U8:
        """The three output channels of ``processor``, shape (output_luts, pixels) uint8."""
        memo: dict[int, U8] = {}
        return self._evaluate(state, state.live, processor, memo)

    def saturation(self, state: DeviceState, processor: int) -> dict[int, Saturation]:
        """The ALU clips of an evaluation of ``processor`` on the live state, for it and for
        every processor it reads through a cascade (processor -> counts)."""
        counts: dict[int, Saturation] = {}
        self._evaluate(state, state.live, processor, {}, counts)
        return counts

    def _evaluate(
        self,
        state: DeviceState,
        cfg: Config,
        p: int,
        memo: dict[int, U8],
        counts: dict[int, Saturation] | None = None,
    ) -> U8:
        if p in memo:
            return memo[p]
        prof = state.profile
        values: list[I32] = []
        for path, sel in enumerate(cfg.selectors[p]):
            # Stage 1: the path's address, then its signed 16-bit input-LUT value.
            if sel.source == Source.BANK:
                address = state.banks[sel.index].astype(np.int64)
            elif sel.source == Source.PREVIOUS:
                previous = self._evaluate(state, cfg, p - 1, memo, counts)
                address = previous[sel.index].astype(np.int64)
            else:  # Source.BANK_PAIR: 256 * high + low
                high = state.banks[sel.index].astype(np.int64)
                low = state.banks[sel.index2].astype(np.int64)
                address = 256 * high + low
            values.append(cfg.input_luts[p, path][address].astype(np.int32))
        # Stage 2: exact add or subtract, arithmetic right shift (floor), saturation.
        alu = cfg.alus[p]
        if alu.op == AluOp.ADD:
            s = values[0] + values[1]
        else:
            s = values[0] - values[1]
        r = np.right_shift(s, alu.shift)
        if counts is not None:
            counts[p] = _saturation(r, values, prof)
        r = np.clip(r, prof.alu_min, prof.alu_max)
        # Stage 3: output LUTs indexed by the offset-binary ALU result, its top bits when the
        # result is wider than the LUT's index.
        index = np.right_shift(r - prof.alu_min, prof.output_shift)
        out = np.stack([cfg.output_luts[p, c][index] for c in range(prof.output_luts)])
        memo[p] = out
        return out

    def channel(self, state: DeviceState, processor: int, channel: int) -> U8:
        """Output channel ``channel`` of ``processor`` (what a write-back pass stores)."""
        out: U8 = self.outputs(state, processor)[channel].copy()
        return out

    def frame_rgbx(self, state: DeviceState) -> U8:
        """The displayed frame, shape (height, width, 4) uint8: R, G, B and X = 0."""
        prof = state.profile
        display = state.live.display
        if display.mode == DisplayMode.LIVE:
            planes = self.outputs(state, display.processor)
        else:
            planes = np.stack([state.banks[b] for b in display.banks])
        rgbx = np.zeros((state.pixels, 4), dtype=np.uint8)
        rgbx[:, :3] = planes.T
        frame = rgbx.reshape(prof.height, prof.width, 4)
        frame.flags.writeable = False
        return frame

    def close(self) -> None:
        """Nothing to release (the reference holds no workers)."""


def _saturation(r: I32, values: list[I32], prof: Profile) -> Saturation:
    """Counts of ``r`` outside the ALU's range, and of those with an input at the LUT's
    extreme on the same side."""
    high, low = r > prof.alu_max, r < prof.alu_min
    top = np.logical_or.reduce([v == prof.lut_max for v in values])
    bottom = np.logical_or.reduce([v == prof.lut_min for v in values])
    return Saturation(
        int(high.sum()), int(low.sum()), int((high & top).sum()), int((low & bottom).sum())
    )
