"""The device's memory: banks, and the staged, requested and live configuration.

Bank memory is written directly; every other write goes to the *staged* configuration.
``commit`` snapshots the staged configuration as the *requested* one, and the next vertical
blank makes it live all at once (SPEC section 1, "Staging and commit").  Snapshotting at the
commit, not at the blank, keeps a write that arrives between the two out of the frame that
shows the commit, so no frame ever shows half of an update.

Engines read the live configuration and the banks and key their caches on the version
counters kept here: ``live_version`` changes whenever a commit is applied,
``processor_versions[p]`` only when what processor ``p`` computes (its LUTs, selectors or
ALU) really changed, ``bank_versions[b]`` whenever bank ``b`` was written.  Nothing here
validates: the ``Device`` facade checks every argument against the profile first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Route, Source
from protocol.profile import Profile

__all__ = [
    "Selector",
    "Alu",
    "Routing",
    "Display",
    "Config",
    "Banks",
    "DeviceState",
    "input_lut_size",
]

_WRITE_LOG = 256

U8 = npt.NDArray[np.uint8]
I16 = npt.NDArray[np.int16]


@dataclass(frozen=True)
class Selector:
    """What one input path reads: a bank, the previous processor's channel, or a bank pair."""

    source: Source = Source.BANK
    index: int = 0
    index2: int = 0


@dataclass(frozen=True)
class Alu:
    """``sat((A op B) >> shift)``."""

    op: AluOp = AluOp.ADD
    shift: int = 0


@dataclass(frozen=True)
class Routing:
    """Where a processor's output goes when a pass is triggered."""

    route: Route = Route.DISPLAY
    channel: int = 0
    bank: int = 0


@dataclass(frozen=True)
class Display:
    """What the video output shows."""

    mode: DisplayMode = DisplayMode.LIVE
    processor: int = 0
    banks: tuple[int, int, int] = (0, 0, 0)


def input_lut_size(profile: Profile) -> int:
    """Entries of every input LUT: large enough for a bank or, if offered, a bank pair."""
    return max(profile.input_lut_entries, profile.pair_lut_entries)


class Config:
    """One complete processor configuration (the staged, requested or live one).

    Attributes
    ----------
    input_luts : ndarray, int16, shape (processors, paths, input_lut_size)
    output_luts : ndarray, uint8, shape (processors, output_luts, output_lut_entries)
    selectors : list of list of Selector, [processor][path]
    alus, routings : list, one per processor
    display : Display
    """

    def __init__(self, profile: Profile) -> None:
        """The reset configuration: zero LUTs, ``BANK 0`` selectors, ADD >> 0, DISPLAY."""
        p, n = profile.processors, profile.paths
        self.input_luts: I16 = np.zeros((p, n, input_lut_size(profile)), dtype=np.int16)
        self.output_luts: U8 = np.zeros(
            (p, profile.output_luts, profile.output_lut_entries), dtype=np.uint8
        )
        self.selectors: list[list[Selector]] = [[Selector() for _ in range(n)] for _ in range(p)]
        self.alus: list[Alu] = [Alu() for _ in range(p)]
        self.routings: list[Routing] = [Routing() for _ in range(p)]
        self.display = Display()

    def copy(self) -> Config:
        """An independent copy (the dataclasses inside are immutable, the tables are copied)."""
        new = Config.__new__(Config)
        new.input_luts = self.input_luts.copy()
        new.output_luts = self.output_luts.copy()
        new.selectors = [list(row) for row in self.selectors]
        new.alus = list(self.alus)
        new.routings = list(self.routings)
        new.display = self.display
        return new


def _same_processor(a: Config, b: Config, p: int) -> bool:
    """Whether processor ``p`` computes the same in both configurations (routing aside)."""
    return (
        a.selectors[p] == b.selectors[p]
        and a.alus[p] == b.alus[p]
        and np.array_equal(a.input_luts[p], b.input_luts[p])
        and np.array_equal(a.output_luts[p], b.output_luts[p])
    )


class Banks:
    """Bank memory, allocated a bank at a time on its first write.

    A bank never written reads as a shared read-only row of zeros, so a model holding only
    the banks a host loaded (the station's shadow of an extended device, 16 banks of
    4096 x 4096 at most) costs the memory of those banks alone.  ``banks[b]`` is the
    (pixels,) row of bank ``b``; writes go through ``write`` and ``store``.
    """

    def __init__(self, count: int, pixels: int) -> None:
        self.count = count
        self.pixels = pixels
        self._rows: dict[int, U8] = {}
        zero: U8 = np.zeros(pixels, dtype=np.uint8)
        zero.flags.writeable = False
        self._zero = zero

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, bank: int) -> U8:
        return self._rows.get(bank, self._zero)

    def _row(self, bank: int) -> U8:
        row = self._rows.get(bank)
        if row is None:
            row = self._rows[bank] = np.zeros(self.pixels, dtype=np.uint8)
        return row

    def write(self, bank: int, offset: int, data: U8) -> None:
        """Bytes ``offset ..`` of bank ``bank`` := ``data``."""
        self._row(bank)[offset : offset + len(data)] = data

    def writable(self, bank: int) -> U8:
        """The (pixels,) row of bank ``bank`` to write in place (allocated if need be)."""
        return self._row(bank)

    def store(self, bank: int, row: U8) -> None:
        """The whole of bank ``bank`` := ``row`` (pixels bytes)."""
        np.copyto(self._row(bank), row)

    @property
    def allocated(self) -> tuple[int, ...]:
        """The banks that hold memory (written at least once since the reset)."""
        return tuple(sorted(self._rows))


class DeviceState:
    """Banks, configurations, commit handshake and the counters engines cache on."""

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.frame_number = 0
        self.live_version = 0
        self._version_source = 0
        self.clear(profile)

    def _next_version(self) -> int:
        self._version_source += 1
        return self._version_source

    def clear(self, profile: Profile) -> None:
        """Reset: zero banks and tables at the profile's frame size; the frame counter runs on."""
        self.profile = profile
        self.pixels = profile.width * profile.height
        self.banks = Banks(profile.banks, self.pixels)
        self.bank_versions: list[int] = [self._next_version() for _ in range(profile.banks)]
        # Recent bank writes (version, bank, lo, hi), complete for versions > log_since, so
        # a cache built from an older version can update just the bytes that changed.
        self.write_log: list[tuple[int, int, int, int]] = []
        self.log_since = self._version_source
        self.live = Config(profile)
        self.staged = self.live.copy()
        self.requested: Config | None = None
        self.pending = False
        self.live_version = self._next_version()
        self.processor_versions = [self.live_version] * profile.processors

    def bank_written(self, bank: int, lo: int = 0, hi: int | None = None) -> None:
        """Record that bytes ``lo:hi`` of bank ``bank`` changed (all of it by default)."""
        version = self._next_version()
        self.bank_versions[bank] = version
        self.write_log.append((version, bank, lo, self.pixels if hi is None else hi))
        if len(self.write_log) > _WRITE_LOG:
            self.log_since = self.write_log.pop(0)[0]

    def changes_since(self, bank: int, version: int) -> list[tuple[int, int]] | None:
        """Byte ranges of bank ``bank`` written after ``version``, or None if not known."""
        if version < self.log_since:
            return None
        return [(lo, hi) for v, b, lo, hi in self.write_log if b == bank and v > version]

    def staged_written(self) -> None:
        self.pending = True

    def request_commit(self) -> None:
        """COMMIT: the staged state as it is now becomes live at the next vertical blank."""
        self.requested = self.staged.copy()
        self.pending = False

    @property
    def committing(self) -> bool:
        return self.requested is not None

    def vertical_blank(self) -> bool:
        """Apply a requested commit all at once and count the frame; True if one was applied."""
        applied = self.requested is not None
        if self.requested is not None:
            old, self.live = self.live, self.requested
            self.requested = None
            self.live_version = self._next_version()
            for p in range(self.profile.processors):
                if not _same_processor(old, self.live, p):
                    self.processor_versions[p] = self.live_version
        self.frame_number += 1
        return applied
