"""Counters of one link, kept across reconnects, for benchmarks and the console's monitor."""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from protocol import codec
from protocol import commands as c
from station.transport.pacing import MAX_CHUNK

__all__ = ["LinkStats", "LogEntry", "LOG_KEEP"]

_RTT_KEEP = 4096
LOG_KEEP = 512  #: frames the protocol log remembers (sent and received)

#: What the log keeps of a frame: wall time, sent (else received), seq, then either the
#: message itself (small ones) with size -1, or a data message's type with its payload size
#: (bulk data is not kept alive by the log).  ``None`` for a rejected frame.
RawEntry = tuple[float, bool, "int | None", "c.Command | c.Reply | type | None", int]

#: The command a reply type answers, for replies that answer only one kind.
_ANSWERS: dict[type, c.Opcode] = {}
for _op, _kind in codec.REPLY_TYPES.items():
    if _kind is not c.Ack:
        _ANSWERS[_kind] = c.Opcode(_op)


def raw_entry(now: float, sent: bool, seq: int | None, message: c.Command | c.Reply) -> RawEntry:
    """The log's tuple for ``message``: cheap (no encoding, no copy of bulk data)."""
    kind = type(message)
    header = codec.DATA_HEADER.get(kind)
    if header is not None:
        data: bytes = getattr(message, "data", b"")
        return (now, sent, seq, kind, header + len(data))
    return (now, sent, seq, message, -1)


def _name(enum: type[c.Opcode] | type[c.ErrorCode], value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return f"0x{value:02x}"


@dataclass(frozen=True)
class LogEntry:
    """One frame of the protocol log.

    ``opcode`` names the command, or for a reply the command it answers (``"ERROR"`` for an
    ``ErrorReply``, whose ``code`` is then set; ``"REJECTED"`` for a frame the protocol
    refused).  ``size`` is the payload's length in bytes (0 when unknown).
    """

    time: float  #: wall-clock seconds (``time.time()``)
    direction: Literal["sent", "received"]
    opcode: str
    seq: int | None
    size: int
    code: str | None = None

    def __post_init__(self) -> None:
        if self.direction not in ("sent", "received"):
            raise ValueError(f"direction must be 'sent' or 'received', not {self.direction!r}")
        if self.size < 0:
            raise ValueError(f"size must be >= 0, not {self.size}")

    @classmethod
    def of(cls, raw: RawEntry) -> LogEntry:
        """The entry for one of the log's raw tuples."""
        now, sent, seq, what, size = raw
        direction: Literal["sent", "received"] = "sent" if sent else "received"
        code: str | None = None
        kind = what if isinstance(what, type) else type(what)
        if what is None:
            return cls(now, direction, "REJECTED", seq, max(size, 0))
        if issubclass(kind, c.Command):
            name = kind.OPCODE.name
        elif isinstance(what, c.ErrorReply):
            name = "ERROR"
            code = _name(c.ErrorCode, int(what.code))
        elif isinstance(what, c.Ack):
            name = "ACK" if what.command is None else _name(c.Opcode, int(what.command))
        else:
            name = _ANSWERS[kind].name if kind in _ANSWERS else kind.__name__
        if size < 0 and not isinstance(what, type):
            try:
                size = sum(len(part) for part in codec.encode_payload(what)[1])
            except ValueError:
                size = 0
        return cls(now, direction, name, seq, max(size, 0), code)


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
    #: the last ``LOG_KEEP`` frames each way as raw tuples (``protocol_log`` builds entries)
    log: deque[RawEntry] = field(default_factory=lambda: deque(maxlen=LOG_KEEP))

    def protocol_log(self) -> list[LogEntry]:
        """The kept frames, oldest first (a snapshot: safe while the link runs)."""
        for _ in range(8):
            try:
                raw = tuple(self.log)
                break
            except RuntimeError:  # appended to while copied
                continue
        else:
            raw = ()
        return [LogEntry.of(r) for r in raw]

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
            f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("rtt", "log")
        }
        out["errors"] = self.errors
        for name, value in (("rtt_median_ms", self.rtt_median), ("rtt_p99_ms", self.rtt_p99)):
            out[name] = None if value is None else value * 1e3
        out["rtt_samples"] = len(self.rtt)
        return out
