"""The device profile: what a display processor offers, as data.

Both ends share it: the device simulator is built from one, and the station receives it in
the IDENTIFY reply and plans against it.  Named profiles live in ``PROFILES``; nothing in
the code branches on a profile's name, only on its fields.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["Profile", "PROFILES", "get_profile"]


@dataclass(frozen=True)
class Profile:
    """Limits and sizes of one display processor (DESIGN section 3)."""

    name: str
    width: int  #: frame width in pixels
    height: int  #: frame height in pixels
    max_width: int  #: largest width RESET may configure
    max_height: int  #: largest height RESET may configure
    frame_rate_mhz: int  #: video frame rate in millihertz (30000 = 30 frames/s)
    banks: int  #: number of 8-bit memory banks
    processors: int  #: video processors, each usable alone or cascaded into the next
    paths: int  #: input paths per processor (A, B)
    input_lut_entries: int  #: entries of an input LUT addressed by one bank (256)
    input_lut_bits: int  #: input LUT values are signed integers of this width (16)
    pair_lut_entries: int  #: entries of an input LUT addressed by a bank pair (0: no pairs)
    alu_bits: int  #: the ALU result saturates to a signed integer of this width (13)
    output_luts: int  #: output LUTs (R, G, B)
    output_lut_entries: int  #: entries of each output LUT, a power of two <= ``2 ** alu_bits``
    output_bits: int  #: output LUT values are unsigned integers of this width (8)
    max_payload: int  #: largest frame payload either end accepts, in bytes

    @property
    def frame_rate(self) -> float:
        """Frames per second."""
        return self.frame_rate_mhz / 1000.0

    @property
    def alu_min(self) -> int:
        return -(1 << (self.alu_bits - 1))

    @property
    def alu_max(self) -> int:
        return (1 << (self.alu_bits - 1)) - 1

    @property
    def output_shift(self) -> int:
        """Low ALU-result bits the output LUT index drops (SPEC section 1): 0 when the LUT has
        ``2 ** alu_bits`` entries, else ``alu_bits - log2(output_lut_entries)``."""
        return self.alu_bits - (self.output_lut_entries.bit_length() - 1)

    @property
    def lut_min(self) -> int:
        return -(1 << (self.input_lut_bits - 1))

    @property
    def lut_max(self) -> int:
        return (1 << (self.input_lut_bits - 1)) - 1

    @property
    def bank_pairs(self) -> bool:
        return self.pair_lut_entries > 0

    def with_size(self, width: int, height: int) -> Profile:
        """The same device configured for another frame size (checked against the limits)."""
        if not (1 <= width <= self.max_width and 1 <= height <= self.max_height):
            raise ValueError(
                f"frame {width}x{height} outside 1..{self.max_width} x 1..{self.max_height}"
            )
        return replace(self, width=width, height=height)


_COMMON = dict(
    frame_rate_mhz=30000,
    processors=2,
    paths=2,
    input_lut_entries=256,
    input_lut_bits=16,
    alu_bits=13,
    output_luts=3,
    output_lut_entries=8192,
    output_bits=8,
    max_payload=65536,
)

PROFILES: dict[str, Profile] = {
    # Close to the 1982 machine: fixed 512 x 512 frame, 8 banks, no bank pairs.
    "gmr270": Profile(
        name="gmr270",
        width=512,
        height=512,
        max_width=512,
        max_height=512,
        banks=8,
        pair_lut_entries=0,
        **_COMMON,
    ),
    # For accuracy studies: frames up to 4096 x 4096 and bank-pair (16-bit) input addressing.
    "extended": Profile(
        name="extended",
        width=1024,
        height=1024,
        max_width=4096,
        max_height=4096,
        banks=16,
        pair_lut_entries=65536,
        **_COMMON,
    ),
}


def get_profile(name: str) -> Profile:
    """The named profile, or ``KeyError`` listing the known names."""
    try:
        return PROFILES[name]
    except KeyError:
        raise KeyError(f"unknown profile {name!r}; known: {', '.join(PROFILES)}") from None
