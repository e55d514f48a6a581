"""Generated bank contents and LUTs for the low-level commands (``bank ramp``, ``lut fn=``).

Small, exact integer tables: a replayed script must load the same bytes on every machine.
"""

from __future__ import annotations

import numpy as np

from protocol.commands import LutKind
from protocol.profile import Profile
from station.errors import ScriptError

__all__ = ["bank_ramp", "lut_function", "lut_range"]


def bank_ramp(width: int, height: int, axis: str = "x") -> np.ndarray:
    """A 0..255 ramp across the frame along ``x``, ``y`` or the diagonal ``xy``."""
    x = np.arange(width, dtype=np.int64)[None, :]
    y = np.arange(height, dtype=np.int64)[:, None]
    if axis == "x":
        ramp = x * 256 // width + 0 * y
    elif axis == "y":
        ramp = y * 256 // height + 0 * x
    elif axis == "xy":
        ramp = (x + y) * 256 // (width + height)
    else:
        raise ScriptError(f"ramp axis must be x, y or xy, not {axis!r}")
    return ramp.astype(np.uint8)


def lut_range(kind: LutKind, profile: Profile) -> tuple[int, int]:
    """(lowest, highest) entry of a LUT: signed input entries, ``output_bits`` output levels."""
    if kind == LutKind.INPUT:
        return int(profile.lut_min), int(profile.lut_max)
    return 0, (1 << int(profile.output_bits)) - 1


def lut_function(
    fn: str,
    kind: LutKind,
    entries: int,
    profile: Profile,
    *,
    const: int = 0,
    scale: float = 1.0,
    bias: float = 0.0,
) -> np.ndarray:
    """A whole LUT from a named generator, ``round(scale * g + bias)`` clipped to its range.

    ``identity`` passes values through: an input LUT maps code ``i`` to ``i``, an output LUT
    shows ALU result ``r`` as level ``r`` (clipped to 0..255).  ``ramp`` spans the range
    linearly: input codes onto 0..``alu_max``, output indices onto 0..255.  ``zero`` and
    ``const`` fill.
    """
    j = np.arange(entries, dtype=np.float64)
    out_max = (1 << int(profile.output_bits)) - 1
    if fn == "identity":
        g = j if kind == LutKind.INPUT else np.clip(j + int(profile.alu_min), 0, out_max)
    elif fn == "ramp":
        top = int(profile.alu_max) if kind == LutKind.INPUT else out_max
        g = np.round(j * top / max(entries - 1, 1))
    elif fn == "zero":
        g = np.zeros(entries)
    elif fn == "const":
        g = np.full(entries, float(const))
    else:
        raise ScriptError(f"unknown LUT generator {fn!r}")
    lo, hi = lut_range(kind, profile)
    return np.clip(np.round(scale * g + bias), lo, hi).astype(np.int64)
