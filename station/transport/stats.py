"""Counters of one link, kept across reconnects, for benchmarks and the console's monitor."""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any

from station.transport.pacing import MAX_CHUNK

__all__ = ["LinkStats"]

_RTT_KEEP = 4096


@dataclass
class LinkStats:
    """Counters of one link; ``rtt`` keeps the last round-trip times in seconds."""

    bytes_sent: int = 0
    bytes_received: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    requests: int = 0
    retries: int = 0  #: frames sent again (after a timeout or a reply that overtook them)
    overtaken: int = 0  #: losses found because a later reply came first (no timeout waited)
    spurious: int = 0  #: timeouts proved needless (the device was busy, not the line bad)
    resplits: int = 0  #: lost chunks cut again into smaller ones
    timeouts: int = 0  #: requests that failed because nothing answered in time
    rejected: int = 0  #: received frames the protocol rejected (damaged, unknown)
    stale: int = 0  #: replies discarded because nobody waited for their sequence number
    device_errors: int = 0  #: ErrorReply answers
    chunk: int = MAX_CHUNK  #: bulk chunk size now
    chunk_min: int = MAX_CHUNK  #: smallest bulk chunk size reached
    rtt: deque[float] = field(default_factory=lambda: deque(maxlen=_RTT_KEEP))

    @property
    def errors(self) -> int:
        """Everything that went wrong: rejected frames, device errors and timeouts."""
        return self.rejected + self.device_errors + self.timeouts

    def rtt_quantile(self, q: float) -> float | None:
        """Round-trip time at quantile ``q`` (0..1) of the kept samples, or ``None``."""
        if not self.rtt:
            return None
        ordered = sorted(self.rtt)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]

    @property
    def rtt_median(self) -> float | None:
        return statistics.median(self.rtt) if self.rtt else None

    @property
    def rtt_p99(self) -> float | None:
        return self.rtt_quantile(0.99)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready summary: every counter, ``errors``, round trips in milliseconds."""
        out: dict[str, Any] = {
            f.name: getattr(self, f.name) for f in fields(self) if f.name != "rtt"
        }
        out["errors"] = self.errors
        for name, value in (("rtt_median_ms", self.rtt_median), ("rtt_p99_ms", self.rtt_p99)):
            out[name] = None if value is None else value * 1e3
        out["rtt_samples"] = len(self.rtt)
        return out
