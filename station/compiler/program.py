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
import enum
import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Route, Source
from station.scene.horizon import sector_bank

__all__ = [
    "PathConfig",
    "ProcessorConfig",
    "PassSpec",
    "DisplayConfig",
    "Step",
    "DeviceProgram",
    "Plan",
    "NotAtomic",
    "Alternative",
    "ShadowPlan",
    "SunMask",
]

I16 = npt.NDArray[np.int16]
U8 = npt.NDArray[np.uint8]
Bools = npt.NDArray[np.bool_]
F64s = npt.NDArray[np.float64]
BankSets = tuple[tuple[int, int, int], tuple[int, int, int]]


@dataclass(frozen=True)
class PathConfig:
    """What one input path reads (SET_SELECTOR)."""

    source: Source
    index: int = 0
    index2: int = 0


@dataclass(frozen=True)
class DisplayConfig:
    """What the display shows (SET_DISPLAY)."""

    mode: DisplayMode
    processor: int = 0
    banks: tuple[int, int, int] = (0, 0, 0)

    def __str__(self) -> str:
        if self.mode == DisplayMode.LIVE:
            return f"LIVE {self.processor}"
        return "BANKS {} {} {}".format(*self.banks)


@dataclass(eq=False)
class ProcessorConfig:
    """Everything one processor holds for one evaluation."""

    paths: tuple[PathConfig, PathConfig]
    luts_in: tuple[I16, I16]  #: input LUT entries
    care_in: tuple[Bools, Bools]  #: entries some pixel reaches
    op: AluOp
    shift: int
    luts_out: U8  #: (output LUTs, output LUT entries)
    care_out: Bools  #: (output LUT entries,)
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
            h.update(
                np.ascontiguousarray(self.luts_out[list(self.out_channels)][:, self.care_out]).data
            )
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
    """Processor configurations committed together, then the passes they run."""

    processors: dict[int, ProcessorConfig]
    passes: list[PassSpec]
    display: DisplayConfig | None = None  #: the last step sets the display


class Alternative(enum.Enum):
    """A change of request that would make a plan atomic (:class:`NotAtomic`), or make a
    request that does not fit compile (``PlanError.alternatives``); its ``value`` says it in
    words."""

    METHOD_CASCADE = "method cascade"
    METHOD_MULTIPASS = "method multipass"
    METHOD_AUTO = "method auto"
    MORE_PROCESSORS = "a profile with more processors (one step)"
    MONOCHROME = "monochrome (one display bank, written by one pass)"
    CODING_SINGLE = "coding paper44 or palette"
    CODING_LINEAR3 = "coding linear3"
    CODING_PAIR = "coding pair88"
    NO_SHADING = "no shading (case 2)"
    EXTENDED_PROFILE = "the extended profile (16 banks)"
    BANK_PAIRS = "a profile with bank-pair addressing (extended)"
    LARGER_FRAME = "a profile with a larger frame (extended: up to 4096x4096)"
    SMALLER_SCENE = "the scene cropped or resampled to fit the frame"
    CONSTANT_ALBEDO = "albedo constant"
    PHOTO_SCENE = "a scene built from a photograph (albedo banks)"
    DEPTH_BANK = "a scene with a depth bank"
    NO_SHADOWS = "no shadows or sky light"
    HORIZON_SCENE = "a scene built with horizon banks (station scene build --horizon)"


@dataclass(frozen=True)
class ShadowPlan:
    """What the compiler did for cast shadows and sky light (``Plan.shadow``).

    The sun's azimuth lies between two sector centres (``bracket``); their horizon banks are
    on the device, the even-numbered sector's in one slot and the odd one's in the other
    (``banks``), so a move into the next bracket replaces one bank.
    """

    shadows: bool  #: asked for
    skylight: bool  #: asked for
    sectors: int = 0  #: horizon sectors of the scene
    sector: int | None = None  #: the sector whose centre is nearest the sun
    bracket: tuple[int, int] | None = None  #: the sectors either side of the sun (lower, upper)
    weight: float = 0.0  #: the upper sector's weight in the interpolation (as the LUTs use it)
    banks: tuple[str, str] | None = None  #: horizon banks loaded (even slot, odd slot)
    reason: str = ""  #: why no horizon bank is loaded

    @property
    def bank(self) -> str | None:
        """The loaded horizon bank of the nearest sector (None: none loaded)."""
        if self.banks is None or self.sector is None:
            return None
        name = sector_bank(self.sector)
        return name if name in self.banks else None

    def note(self) -> str:
        parts = []
        if self.shadows:
            if self.banks is not None and self.bracket is not None:
                width = 360.0 / self.sectors
                lo, hi = self.bracket
                parts.append(
                    f"shadows: horizon banks {self.banks[0]} and {self.banks[1]}, the horizon "
                    f"interpolated between sectors {lo} ({lo * width:g} deg, weight "
                    f"{1.0 - self.weight:.3f}) and {hi} ({hi * width:g} deg, weight "
                    f"{self.weight:.3f}) of {self.sectors}"
                )
            else:
                parts.append(f"shadows: no horizon bank loaded ({self.reason})")
        if self.skylight:
            parts.append("sky light: sky-view bank")
        return "; ".join(parts)

    def to_json(self) -> dict[str, object]:
        return {
            "shadows": self.shadows,
            "skylight": self.skylight,
            "sectors": self.sectors,
            "sector": self.sector,
            "bracket": list(self.bracket) if self.bracket is not None else None,
            "weight": round(self.weight, 6),
            "banks": list(self.banks) if self.banks is not None else None,
            "bank": self.bank,
            "reason": self.reason or None,
        }


@dataclass(frozen=True, eq=False)
class SunMask:
    """The share of the sun's disc the device lets through at each pixel, exactly as its
    LUTs compute it: the sunlit evaluation's input LUTs on the two horizon banks, the ALU
    (SPEC section 1), and the factor the shadow evaluation's log LUT takes for each output
    entry's code."""

    banks: tuple[int, int]  #: device banks paths A and B read
    luts: tuple[I16, I16]  #: the input LUTs (indexed by bank code)
    shift: int
    alu_min: int
    alu_max: int
    drop: int  #: ALU result bits below the output LUT index
    share: F64s  #: (output entries,) the visible share each entry stands for

    def visible(self, a: npt.ArrayLike, b: npt.ArrayLike) -> F64s:
        """The visible share of pixels whose banks hold codes ``a`` (path A) and ``b``."""
        s = np.take(self.luts[0].astype(np.int64), np.asarray(a, dtype=np.intp))
        s += np.take(self.luts[1].astype(np.int64), np.asarray(b, dtype=np.intp))
        r = np.clip(np.right_shift(s, self.shift), self.alu_min, self.alu_max)
        out: F64s = np.take(self.share, np.right_shift(r - self.alu_min, self.drop))
        return out


@dataclass(frozen=True)
class NotAtomic:
    """Why an update of a plan may show a frame mixing old and new, and what would not."""

    live: bool  #: the live evaluation reads a work bank a pass rewrites after the commit
    reconfigured: bool  #: (live) an earlier step reconfigures the shown processor
    steps: int  #: configuration steps of the plan
    double_needs: int  #: banks two display sets (double buffering) would need
    banks: int  #: banks the profile has
    alternatives: tuple[Alternative, ...]  #: requests that would be atomic

    def note(self) -> str:
        """The reason in words (the plan's notes)."""
        alts = ", ".join(a.value for a in self.alternatives) or "nothing smaller"
        if self.live:
            return (
                "not atomic: the shown (live) evaluation reads a work bank that a pass "
                "rewrites after the commit of its new LUTs"
                + (", and an earlier step reconfigures its processor" if self.reconfigured else "")
                + f"; atomic with: {alts}"
            )
        return (
            f"not atomic: the passes rewrite the three shown display banks one by one over "
            f"{self.steps} step(s), so a frame may show some channels new and others old; "
            f"two display sets (double buffering) would need {self.double_needs} banks and "
            f"the profile has {self.banks}; atomic with: {alts}"
        )


@dataclass(frozen=True)
class Plan:
    """What the compiler decided for one aspect, for reports and tests (``to_json``)."""

    coding: str  #: orientation coding
    method: str  #: cascade or multipass
    evaluations: tuple[str, ...]
    passes: tuple[str, ...]  #: evaluations run as passes, in order
    steps: int  #: configuration steps (commits)
    cascade: tuple[str, ...]  #: edges evaluated by PREVIOUS, ``producer->consumer``
    scene_banks: dict[str, int]  #: scene bank -> device bank
    work_banks: dict[str, int]  #: evaluation -> work bank holding its output
    display: DisplayConfig
    banks_used: int
    atomic: bool
    display_sets: BankSets | None  #: double buffering
    albedo: str
    haze: bool
    monochrome: bool
    shading: bool
    frame: tuple[int, int]  #: (width, height) of the device frame
    visibility_km: float
    per_channel: bool  #: one evaluation per colour channel
    aliased: tuple[str, ...] = ()  #: work values kept in a display bank (over budget)
    not_atomic: NotAtomic | None = None
    merged: tuple[tuple[str, int], ...] = ()  #: (bank, pixels re-coded to free a sky code)
    shadow: ShadowPlan | None = None  #: cast shadows and sky light, when asked for

    @property
    def banks(self) -> dict[str, int]:
        """Every bank used by name (work banks as ``work:<evaluation>``), by device index."""
        named = [*self.scene_banks.items(), *((f"work:{k}", v) for k, v in self.work_banks.items())]
        return dict(sorted(named, key=lambda x: x[1]))

    def notes(self) -> list[str]:
        """What a reader should know about the plan, in words."""
        notes = []
        if self.per_channel:
            notes.append(
                "colour: one evaluation per channel, written back into three display "
                "banks shown as BANKS(r, g, b)"
            )
        if self.aliased:
            notes.append(
                "over budget: " + ", ".join(self.aliased) + " written into the "
                "display bank its haze pass then overwrites (a haze change re-runs it)"
            )
        if self.display_sets is not None:
            notes.append(
                "atomic: double-buffered display banks {} and {}: an update writes "
                "every channel into the set not shown, then one commit switches the "
                "display (a picture change re-runs all three display passes, even for "
                "channels that did not change, plus one commit)".format(*self.display_sets)
            )
        elif self.not_atomic is not None:
            notes.append(self.not_atomic.note())
        if self.shadow is not None:
            notes.append(self.shadow.note())
        if self.merged:
            notes.append(
                "codes merged to reserve a sky code: "
                + ", ".join(f"{b}: {n} px" for b, n in self.merged)
            )
        return notes

    def to_json(self) -> dict[str, object]:
        """The plan as a JSON-friendly dict (reports)."""
        out: dict[str, object] = {
            "coding": self.coding,
            "method": self.method,
            "evaluations": list(self.evaluations),
            "passes": list(self.passes),
            "steps": self.steps,
            "cascade": list(self.cascade),
            "banks": self.banks,
            "display": str(self.display),
            "banks_used": self.banks_used,
            "atomic": self.atomic,
            "display_sets": [list(x) for x in self.display_sets] if self.display_sets else None,
            "albedo": self.albedo,
            "haze": self.haze,
            "monochrome": self.monochrome,
            "shading": self.shading,
            "frame": list(self.frame),
            "notes": self.notes(),
        }
        if math.isinf(self.visibility_km):
            out["visibility_km"] = "inf"
        if self.shadow is not None:
            out["shadow"] = self.shadow.to_json()
        return out


@dataclass
class DeviceProgram:
    """Desired device state for one aspect (see the module docstring)."""

    frame: tuple[int, int]  #: (height, width) of the device frame
    region: tuple[int, int]  #: (height, width) of the scene at the frame's top-left
    banks: dict[int, U8]  #: device bank index -> (H, W) uint8 contents to load
    bank_digest: dict[int, str]  #: content hash per loaded bank
    steps: list[Step]
    display: DisplayConfig
    plan: Plan
    #: (set 0, set 1) display banks R, G, B; the program as compiled writes and shows set 0
    display_sets: BankSets | None = None
    #: how the device's LUTs turn the two horizon banks into the sun's visible share (the
    #: shadow mask's error; None: no horizon bank on the device)
    sun_mask: SunMask | None = None

    def sun_visible(self) -> F64s:
        """(H, W) the share of the sun's disc the device lets through at each scene pixel
        (1 everywhere when no horizon bank is needed)."""
        h, w = self.region
        if self.sun_mask is None:
            return np.ones((h, w))
        a, b = (self.banks[i][:h, :w] for i in self.sun_mask.banks)
        return self.sun_mask.visible(a, b)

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
            return DisplayConfig(
                d.mode,
                d.processor,
                (
                    to.get(d.banks[0], d.banks[0]),
                    to.get(d.banks[1], d.banks[1]),
                    to.get(d.banks[2], d.banks[2]),
                ),
            )

        steps = [
            Step(
                {p: cfg(c) for p, c in s.processors.items()},
                [
                    dataclasses.replace(
                        q, bank=to.get(q.bank, q.bank), reads=tuple(to.get(b, b) for b in q.reads)
                    )
                    for q in s.passes
                ],
                disp(s.display),
            )
            for s in self.steps
        ]
        display = disp(self.display)
        assert display is not None
        plan = dataclasses.replace(self.plan, display=display)
        return dataclasses.replace(self, steps=steps, display=display, plan=plan)
