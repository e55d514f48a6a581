"""Tone curve: relative radiance to displayed 8-bit levels (DN).

``DN = 255 * clip(gain * radiance, 0, 1) ** (1 / gamma)``, float64 and unrounded.

The device's output LUTs are built with exactly this curve (the compiler evaluates
``ToneCurve.apply`` at the radiance each ALU result stands for and rounds once), and the
reference renderer ends with it too, so every accuracy figure compares like with like and
the only unavoidable error is the final rounding (0.29 DN RMS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ToneCurve"]


@dataclass(frozen=True)
class ToneCurve:
    """Exposure ``gain`` and display ``gamma`` of the radiance-to-DN mapping.

    Examples
    --------
    >>> ToneCurve(gain=2.0).apply(np.array([0.0, 0.25, 1.0])).tolist()
    [0.0, 127.5, 255.0]
    """

    gain: float = 1.0
    gamma: float = 1.0

    def __post_init__(self) -> None:
        for name in ("gain", "gamma"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"tone curve {name} must be a finite number > 0, not {value}")
            object.__setattr__(self, name, value)

    def apply(self, radiance: np.ndarray) -> np.ndarray:
        """Radiance (any shape) to float64 DN in [0, 255]; NaN stays NaN (not clipped away)."""
        r = np.asarray(radiance, dtype=np.float64)
        x = np.clip(self.gain * r, 0.0, 1.0)
        if self.gamma != 1.0:
            x = x ** (1.0 / self.gamma)
        return 255.0 * x

    def inverse(self, dn: np.ndarray) -> np.ndarray:
        """The radiance shown as ``dn`` (the smallest one, where the curve saturates)."""
        x = np.clip(np.asarray(dn, dtype=np.float64) / 255.0, 0.0, 1.0)
        return x**self.gamma / self.gain
