"""Device programs shared by the endpoint and integration tests, and a reference runner.

A program is a list of protocol commands.  ``run_reference`` applies one to an in-process
``devicesim.core.Device`` with the semantics of SPEC section 1 (a commit is displayed
before anything after it, a pass runs on the committed state), which is what a server in
either timing must reproduce byte for byte.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from devicesim.core import Device
from protocol import commands as c
from protocol.profile import Profile

U8 = np.uint8


def apply_reference(d: Device, command: c.Command) -> None:
    """Run one command on an in-process device with the semantics of SPEC section 1."""
    if isinstance(command, c.LoadBank):
        d.load_bank(command.bank, command.offset, command.data)
    elif isinstance(command, c.LoadLut):
        d.load_lut(command.kind, command.processor, command.index, command.offset, command.data)
    elif isinstance(command, c.SetSelector):
        d.set_selector(
            command.processor, command.path, command.source, command.index, command.index2
        )
    elif isinstance(command, c.SetAlu):
        d.set_alu(command.processor, command.op, command.shift)
    elif isinstance(command, c.SetRouting):
        d.set_routing(command.processor, command.route, command.channel, command.bank)
    elif isinstance(command, c.SetDisplay):
        d.set_display(command.mode, command.processor, command.banks)
    elif isinstance(command, c.Commit):
        d.commit()
        d.vblank()
    elif isinstance(command, c.TriggerPass):
        if d.committing:
            d.vblank()
        d.trigger_pass(command.processor)
    elif isinstance(command, c.Reset):
        d.reset(command.width, command.height)
    else:
        raise ValueError(f"not a program step: {command!r}")


def run_reference(dev: Device, program: Sequence[c.Command]) -> None:
    for command in program:
        apply_reference(dev, command)


def input_lut(
    values: np.ndarray | Sequence[int], processor: int, path: int, offset: int = 0
) -> c.LoadLut:
    data = np.asarray(values, dtype="<i2").tobytes()
    return c.LoadLut(c.LutKind.INPUT, processor, path, offset, data)


def output_lut(
    values: np.ndarray | Sequence[int], processor: int, channel: int, offset: int = 0
) -> c.LoadLut:
    data = np.asarray(values, dtype=U8).tobytes()
    return c.LoadLut(c.LutKind.OUTPUT, processor, channel, offset, data)


def bank_load(bank: int, values: np.ndarray) -> c.LoadBank:
    return c.LoadBank(bank, 0, np.ascontiguousarray(values, dtype=U8).tobytes())


def increment_pass(profile: Profile, bank: int = 0, processor: int = 0) -> list[c.Command]:
    """Configure ``processor`` so that each pass adds 1 (mod 256) to every pixel of ``bank``.

    Path A reads the bank through ``v -> v + 1``, path B reads it through zeros, the ALU
    adds, the red output LUT maps ``r -> r mod 256`` and the routing writes red back into
    the bank.  Running the pass twice leaves a different bank than running it once, which
    is what the exactly-once tests need.
    """
    r = np.arange(profile.output_lut_entries) - (profile.output_lut_entries // 2)
    return [
        c.SetSelector(processor, 0, c.Source.BANK, bank),
        c.SetSelector(processor, 1, c.Source.BANK, bank),
        input_lut(np.arange(profile.input_lut_entries) + 1, processor, 0),
        input_lut(np.zeros(profile.input_lut_entries), processor, 1),
        c.SetAlu(processor, c.AluOp.ADD, 0),
        output_lut(r % 256, processor, 0),
        c.SetRouting(processor, c.Route.WRITEBACK, 0, bank),
        c.Commit(),
    ]


def random_program(
    rng: np.random.Generator, profile: Profile, steps: int = 24, banks: int = 4
) -> list[c.Command]:
    """A random but valid program over the first ``banks`` banks and every processor.

    It loads random banks and LUTs (input values wide enough to saturate the ALU), picks
    random selectors (the cascade included), ALU ops, shifts, write-back routes and display
    modes, and commits and triggers passes in between.
    """
    pixels = profile.width * profile.height
    procs = profile.processors
    program: list[c.Command] = [bank_load(b, rng.integers(0, 256, pixels)) for b in range(banks)]
    for p in range(procs):
        for path in range(profile.paths):
            program.append(input_lut(rng.integers(-3000, 3000, profile.input_lut_entries), p, path))
        for ch in range(profile.output_luts):
            program.append(output_lut(rng.integers(0, 256, profile.output_lut_entries), p, ch))
    program.append(c.Commit())
    for _ in range(steps):
        kind = rng.integers(0, 9)
        p = int(rng.integers(0, procs))
        if kind == 0:
            program.append(bank_load(int(rng.integers(0, banks)), rng.integers(0, 256, pixels)))
        elif kind == 1:
            n = int(rng.integers(1, 64))
            off = int(rng.integers(0, profile.input_lut_entries - n + 1))
            program.append(input_lut(rng.integers(-5000, 5000, n), p, int(rng.integers(0, 2)), off))
        elif kind == 2:
            n = int(rng.integers(1, 2048))
            off = int(rng.integers(0, profile.output_lut_entries - n + 1))
            program.append(
                output_lut(
                    rng.integers(0, 256, n), p, int(rng.integers(0, profile.output_luts)), off
                )
            )
        elif kind == 3:
            path = int(rng.integers(0, profile.paths))
            if p > 0 and rng.integers(0, 2):
                program.append(
                    c.SetSelector(
                        p, path, c.Source.PREVIOUS, int(rng.integers(0, profile.output_luts))
                    )
                )
            else:
                program.append(c.SetSelector(p, path, c.Source.BANK, int(rng.integers(0, banks))))
        elif kind == 4:
            program.append(c.SetAlu(p, c.AluOp(int(rng.integers(0, 2))), int(rng.integers(0, 4))))
        elif kind == 5:
            program.append(
                c.SetRouting(
                    p,
                    c.Route.WRITEBACK,
                    int(rng.integers(0, profile.output_luts)),
                    int(rng.integers(0, banks)),
                )
            )
        elif kind == 6:
            if rng.integers(0, 2):
                program.append(c.SetDisplay(c.DisplayMode.LIVE, p))
            else:
                chosen = rng.integers(0, banks, 3)
                program.append(
                    c.SetDisplay(
                        c.DisplayMode.BANKS, 0, (int(chosen[0]), int(chosen[1]), int(chosen[2]))
                    )
                )
        elif kind == 7:
            program.append(c.Commit())
        else:
            program.append(c.TriggerPass(p))
    program.append(c.Commit())
    return program
