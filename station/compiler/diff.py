"""The state diff: the commands that make the device hold a step's configuration.

The station mirrors what it believes the device holds (``DeviceMirror``, starting from the
reset state of SPEC section 1, and applying every command it sends the way the device does).
``diff_step`` compares one program step with it and returns only the commands that change
something: LUT slices cover the changed entries that some pixel can reach (runs closer than
``GAP`` entries are merged, since a command's framing costs about as much as that many
entries; a slice longer than one frame carries is split), then selectors, ALU, routing and
display.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from protocol import codec
from protocol import commands as c
from protocol.commands import AluOp, DisplayMode, LutKind, Route, Source
from protocol.profile import Profile
from station.compiler.program import DisplayConfig, PathConfig, ProcessorConfig, Step

__all__ = ["DeviceMirror", "Diff", "diff_step", "changed_runs", "GAP"]

GAP = 12  # entries: a gap shorter than this is sent rather than split into two commands
GAP_OUT = 24  # output LUT entries are one byte: a command's framing costs about this many

I16 = npt.NDArray[np.int16]
U8 = npt.NDArray[np.uint8]
Bools = npt.NDArray[np.bool_]


@dataclass
class DeviceMirror:
    """What the station believes the device holds (live == staged after each commit)."""

    processors: int
    max_payload: int  #: the largest frame payload, for splitting LUT slices
    luts_in: list[list[I16]] = field(default_factory=list)
    luts_out: list[U8] = field(default_factory=list)
    selectors: list[list[PathConfig]] = field(default_factory=list)
    alu: list[tuple[AluOp, int]] = field(default_factory=list)
    routing: list[tuple[Route, int, int]] = field(default_factory=list)
    display: DisplayConfig = field(default_factory=lambda: DisplayConfig(DisplayMode.LIVE, 0))
    bank_sig: dict[int, str] = field(default_factory=dict)

    @classmethod
    def after_reset(cls, profile: Profile) -> DeviceMirror:
        n_in = max(profile.input_lut_entries, profile.pair_lut_entries)
        p = profile.processors
        return cls(
            processors=p,
            max_payload=profile.max_payload,
            luts_in=[[np.zeros(n_in, np.int16) for _ in range(profile.paths)] for _ in range(p)],
            luts_out=[
                np.zeros((profile.output_luts, profile.output_lut_entries), np.uint8)
                for _ in range(p)
            ],
            selectors=[
                [PathConfig(Source.BANK, 0) for _ in range(profile.paths)] for _ in range(p)
            ],
            alu=[(AluOp.ADD, 0) for _ in range(p)],
            routing=[(Route.DISPLAY, 0, 0) for _ in range(p)],
        )

    def apply(self, command: c.Command) -> None:
        """Record that ``command`` was sent (and, after the commit, is live)."""
        if isinstance(command, c.LoadLut):
            if command.kind == LutKind.INPUT:
                values: I16 | U8 = np.frombuffer(command.data, dtype="<i2")
                target: I16 | U8 = self.luts_in[command.processor][command.index]
            else:
                values = np.frombuffer(command.data, dtype=np.uint8)
                target = self.luts_out[command.processor][command.index]
            target[command.offset : command.offset + len(values)] = values
        elif isinstance(command, c.SetSelector):
            self.selectors[command.processor][command.path] = PathConfig(
                command.source, command.index, command.index2
            )
        elif isinstance(command, c.SetAlu):
            self.alu[command.processor] = (command.op, command.shift)
        elif isinstance(command, c.SetRouting):
            self.routing[command.processor] = (command.route, command.channel, command.bank)
        elif isinstance(command, c.SetDisplay):
            self.display = DisplayConfig(command.mode, command.processor, command.banks)
        else:
            raise TypeError(f"{type(command).__name__} does not change the configuration")


@dataclass(frozen=True)
class Diff:
    """The commands of one diff, and how many LUT slices they carry."""

    commands: tuple[c.Command, ...] = ()
    lut_slices: int = 0

    def __bool__(self) -> bool:
        return bool(self.commands)


def changed_runs(
    want: npt.NDArray[np.generic], have: npt.NDArray[np.generic], care: Bools, gap: int = GAP
) -> list[tuple[int, int]]:
    """Half-open index ranges covering every cared-for entry where ``want != have``."""
    idx = np.flatnonzero((want != have) & care)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > gap)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]]) + 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _lut_slice(
    kind: LutKind, p: int, index: int, offset: int, values: I16 | U8, max_payload: int
) -> list[c.Command]:
    """LOAD_LUT commands for ``values`` from entry ``offset`` (split to fit a frame)."""
    if kind == LutKind.INPUT:
        raw, size = np.asarray(values, dtype="<i2").tobytes(), 2
    else:
        raw, size = np.asarray(values, dtype=np.uint8).tobytes(), 1
    step = (codec.max_data(c.LoadLut, max_payload) // size) * size
    return [
        c.LoadLut(kind, p, index, offset + a // size, raw[a : a + step])
        for a in range(0, len(raw), step)
    ]


def _config_commands(p: int, cfg: ProcessorConfig, m: DeviceMirror) -> tuple[list[c.Command], int]:
    out: list[c.Command] = []
    slices = 0
    for path in range(2):
        want, have = cfg.luts_in[path], m.luts_in[p][path]
        for a, b in changed_runs(want, have, cfg.care_in[path]):
            out += _lut_slice(LutKind.INPUT, p, path, a, want[a:b], m.max_payload)
            slices += 1
    for ch in cfg.out_channels:
        want_out, have_out = cfg.luts_out[ch], m.luts_out[p][ch]
        for a, b in changed_runs(want_out, have_out, cfg.care_out, GAP_OUT):
            out += _lut_slice(LutKind.OUTPUT, p, ch, a, want_out[a:b], m.max_payload)
            slices += 1
    for path in range(2):
        sel = cfg.paths[path]
        if m.selectors[p][path] != sel:
            out.append(c.SetSelector(p, path, sel.source, sel.index, sel.index2))
    if m.alu[p] != (cfg.op, cfg.shift):
        out.append(c.SetAlu(p, cfg.op, cfg.shift))
    routing = (
        (cfg.route, cfg.channel, cfg.bank)
        if cfg.route == Route.WRITEBACK
        else (Route.DISPLAY, 0, 0)
    )
    if m.routing[p][0] != routing[0] or (routing[0] == Route.WRITEBACK and m.routing[p] != routing):
        out.append(c.SetRouting(p, *routing))
    return out, slices


def diff_step(
    step: Step, mirror: DeviceMirror, only: set[int] | None = None, display: bool = True
) -> Diff:
    """Commands that make the device hold ``step`` (processors in ``only``, default all)."""
    commands: list[c.Command] = []
    slices = 0
    for p, cfg in sorted(step.processors.items()):
        if only is None or p in only:
            more, n = _config_commands(p, cfg, mirror)
            commands += more
            slices += n
    if display and step.display is not None and step.display != mirror.display:
        d = step.display
        commands.append(c.SetDisplay(d.mode, d.processor, d.banks))
    return Diff(tuple(commands), slices)
