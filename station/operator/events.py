"""What the operator model tells its subscribers: small frozen event values.

The model calls every subscriber from its worker threads (the applier, the error worker,
the scene builder), so the events are immutable values a GUI can queue to its own thread
as they are; the heat map is a private copy, never a view of a buffer that changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from station.aspect import Aspect
from station.compiler.metrics import ErrorStats
from station.controller import UpdateReport

__all__ = [
    "AspectRequested",
    "UpdateApplied",
    "UpdateFailed",
    "ErrorComputed",
    "SceneProgress",
    "SceneLoaded",
    "SceneFailed",
    "LinkState",
    "ReplayFinished",
    "OperatorEvent",
]


def _one_line(message: str) -> str:
    """The first non-blank line of a message (a GUI shows one line)."""
    for line in str(message).splitlines():
        if line.strip():
            return line.strip()
    return ""


@dataclass(frozen=True)
class AspectRequested:
    """The desired aspect changed (the applier will show it, or a later one)."""

    aspect: Aspect


@dataclass(frozen=True)
class UpdateApplied:
    """The device shows ``aspect``; ``frame`` is the first video frame that shows it."""

    report: UpdateReport
    frame: int
    aspect: Aspect | None = None


@dataclass(frozen=True)
class UpdateFailed:
    """An update (or a reconnect, a replay) failed; ``message`` is one line."""

    message: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "message", _one_line(self.message))


@dataclass(frozen=True)
class ErrorComputed:
    """The settled picture against the float64 reference.

    ``heatmap`` is ``|frame - reference|`` in DN, float32 (H, W): the largest of the three
    channels at each pixel, read-only.
    """

    stats: ErrorStats
    heatmap: npt.NDArray[np.float32] = field(compare=False, repr=False)
    aspect: Aspect | None = None

    def __post_init__(self) -> None:
        heat = np.array(self.heatmap, dtype=np.float32, copy=True)
        if heat.ndim != 2:
            raise ValueError(f"heatmap must be 2-D (H, W), not {heat.shape}")
        heat.setflags(write=False)
        object.__setattr__(self, "heatmap", heat)


@dataclass(frozen=True)
class SceneProgress:
    """A scene build or load is under way: ``stage`` name, ``fraction`` 0..1 done."""

    stage: str
    fraction: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"fraction must be in 0..1, not {self.fraction}")


@dataclass(frozen=True)
class SceneLoaded:
    """A new scene is on the device (``name``: what was opened)."""

    name: str


@dataclass(frozen=True)
class SceneFailed:
    """Opening a scene failed (``message``: one line); the previous scene stays shown."""

    message: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "message", _one_line(self.message))


@dataclass(frozen=True)
class LinkState:
    """A snapshot of the link's counters (``rtt_ms``: the last round trips, oldest first)."""

    port: str
    connected: bool
    session: int | None
    bytes_sent: int
    bytes_received: int
    frames_sent: int
    frames_received: int
    retries: int
    errors: int
    timeouts: int
    rtt_ms: tuple[float, ...]
    rtt_median_ms: float | None
    requests: int  #: aspects asked for (set_aspect, change, mouse, keys)
    updates: int  #: updates the applier sent (fewer than requests when it coalesced)
    queue_depth: int  #: 0 or 1: aspects waiting for the applier
    max_queue_depth: int


@dataclass(frozen=True)
class ReplayFinished:
    """A replayed script ran to its end (``commands``: how many operations it did)."""

    path: str
    commands: int


OperatorEvent = (
    AspectRequested
    | UpdateApplied
    | UpdateFailed
    | ErrorComputed
    | SceneProgress
    | SceneLoaded
    | SceneFailed
    | LinkState
    | ReplayFinished
)
