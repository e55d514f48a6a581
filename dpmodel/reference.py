"""The stage-by-stage reference engine: SPEC section 1 written out literally.

Every stage is a separate NumPy step over the whole frame (input LUTs gathered into int32,
add or subtract, arithmetic shift, saturation to ``alu_bits``, output LUTs indexed by the
result's top bits), with no caching
and no composition, so it is easy to check against the specification.  The fast engine
must produce the same bytes; the property tests compare the two.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Source

from .state import Config, DeviceState

__all__ = ["ReferenceEngine"]

U8 = npt.NDArray[np.uint8]
I32 = npt.NDArray[np.int32]


class ReferenceEngine:
    """Evaluates processors from the live state on every call."""

    name = "staged"

    def outputs(self, state: DeviceState, processor: int) -> U8:
        """The three output channels of ``processor``, shape (output_luts, pixels) uint8."""
        memo: dict[int, U8] = {}
        return self._evaluate(state, state.live, processor, memo)

    def _evaluate(self, state: DeviceState, cfg: Config, p: int, memo: dict[int, U8]) -> U8:
        if p in memo:
            return memo[p]
        prof = state.profile
        values: list[I32] = []
        for path, sel in enumerate(cfg.selectors[p]):
            # Stage 1: the path's address, then its signed 16-bit input-LUT value.
            if sel.source == Source.BANK:
                address = state.banks[sel.index].astype(np.int64)
            elif sel.source == Source.PREVIOUS:
                previous = self._evaluate(state, cfg, p - 1, memo)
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
