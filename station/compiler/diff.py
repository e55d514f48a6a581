"""The state diff: what to send so the device holds a step's configuration.

The station mirrors what it believes the device holds (``DeviceMirror``, starting from the
reset state of SPEC section 1).  ``diff_step`` compares one program step with it and yields
only the commands that change something: LUT slices cover the changed entries that some pixel
can reach (runs closer than ``GAP`` entries are merged, since a command's framing costs
about as much as that many entries), then selectors, ALU, routing and display.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np

from protocol.commands import AluOp, DisplayMode, LutKind, Route, Source
from protocol.profile import Profile
from station.compiler.program import DisplayConfig, PathConfig, ProcessorConfig, Step

__all__ = ["DeviceMirror", "LutSlice", "Op", "diff_step", "changed_runs", "GAP"]

GAP = 12  # entries: a gap shorter than this is sent rather than split into two commands
GAP_OUT = 24  # output LUT entries are one byte: a command's framing costs about this many


@dataclass(frozen=True)
class LutSlice:
    kind: LutKind
    processor: int
    index: int
    offset: int
    values: np.ndarray


@dataclass(frozen=True)
class Op:
    """One command to send: ``what`` in lut | selector | alu | routing | display."""

    what: str
    processor: int = 0
    args: tuple[object, ...] = ()
    lut: LutSlice | None = None


@dataclass
class DeviceMirror:
    """What the station believes the device holds (live == staged after each commit)."""

    processors: int
    n_in: int
    n_out: int
    luts_in: list[list[np.ndarray]] = field(default_factory=list)
    luts_out: list[np.ndarray] = field(default_factory=list)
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
            processors=p, n_in=n_in, n_out=profile.output_lut_entries,
            luts_in=[[np.zeros(n_in, np.int16) for _ in range(profile.paths)] for _ in range(p)],
            luts_out=[np.zeros((profile.output_luts, profile.output_lut_entries), np.uint8)
                      for _ in range(p)],
            selectors=[[PathConfig(Source.BANK, 0) for _ in range(profile.paths)]
                       for _ in range(p)],
            alu=[(AluOp.ADD, 0) for _ in range(p)],
            routing=[(Route.DISPLAY, 0, 0) for _ in range(p)],
        )

    def apply(self, op: Op) -> None:
        """Record that ``op`` was sent (and, after the commit, is live)."""
        if op.what == "lut":
            s = op.lut
            assert s is not None
            target = (self.luts_in[s.processor][s.index] if s.kind == LutKind.INPUT
                      else self.luts_out[s.processor][s.index])
            target[s.offset : s.offset + len(s.values)] = s.values
        elif op.what == "selector":
            path, cfg = cast(tuple[int, PathConfig], op.args)
            self.selectors[op.processor][path] = cfg
        elif op.what == "alu":
            self.alu[op.processor] = op.args  # type: ignore[assignment]
        elif op.what == "routing":
            self.routing[op.processor] = op.args  # type: ignore[assignment]
        elif op.what == "display":
            self.display = op.args[0]  # type: ignore[assignment]


def changed_runs(want: np.ndarray, have: np.ndarray, care: np.ndarray,
                 gap: int = GAP) -> list[tuple[int, int]]:
    """Half-open index ranges covering every cared-for entry where ``want != have``."""
    idx = np.flatnonzero((want != have) & care)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > gap)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]]) + 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _config_ops(p: int, cfg: ProcessorConfig, m: DeviceMirror) -> list[Op]:
    ops: list[Op] = []
    for path in range(2):
        want, have = cfg.luts_in[path], m.luts_in[p][path]
        for a, b in changed_runs(want, have, cfg.care_in[path]):
            ops.append(Op("lut", p, lut=LutSlice(LutKind.INPUT, p, path, a, want[a:b].copy())))
    for ch in cfg.out_channels:
        want, have = cfg.luts_out[ch], m.luts_out[p][ch]
        for a, b in changed_runs(want, have, cfg.care_out, GAP_OUT):
            ops.append(Op("lut", p, lut=LutSlice(LutKind.OUTPUT, p, ch, a, want[a:b].copy())))
    for path in range(2):
        if m.selectors[p][path] != cfg.paths[path]:
            ops.append(Op("selector", p, (path, cfg.paths[path])))
    if m.alu[p] != (cfg.op, cfg.shift):
        ops.append(Op("alu", p, (cfg.op, cfg.shift)))
    routing = (cfg.route, cfg.channel, cfg.bank) if cfg.route == Route.WRITEBACK else (
        Route.DISPLAY, m.routing[p][1], m.routing[p][2])
    if m.routing[p][0] != routing[0] or (routing[0] == Route.WRITEBACK
                                         and m.routing[p] != routing):
        ops.append(Op("routing", p, routing))
    return ops


def diff_step(step: Step, mirror: DeviceMirror, only: set[int] | None = None,
              display: bool = True) -> list[Op]:
    """Commands that make the device hold ``step`` (processors in ``only``, default all)."""
    ops: list[Op] = []
    for p, cfg in sorted(step.processors.items()):
        if only is None or p in only:
            ops += _config_ops(p, cfg, mirror)
    if display and step.display is not None and step.display != mirror.display:
        ops.append(Op("display", 0, (step.display,)))
    return ops
