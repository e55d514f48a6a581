"""How big a bulk chunk, and how long to wait for a reply: what the line has shown so far.

The link asks a ``Pacer`` before it sends and tells it what happened after:

- **chunk size**, additive increase and multiplicative decrease (TCP's congestion window,
  ZMODEM's block size): halve after a loss, at most once for the frames in flight when it
  was found (only a frame sent after the last decrease counts again), grow by
  ``CHUNK_STEP`` after each chunk answered at its first attempt; between ``MIN_CHUNK`` and
  the payload limit.  A noisy line settles where most chunks get through.
- **line rate**, bytes per second: the best of the recent delivery rates (bytes the link
  moved while a request was answered, over the time it took), never more than the baud
  rate of a real line (10 bits a byte: 115200 baud = 11.5 KB/s);
- **service time** per command kind, the device's own time beyond moving the bytes, as
  TCP's retransmission timeout (twice the smoothed time, for scheduling jitter, plus four
  mean deviations; by Karn's rule only replies to frames sent once are measured); two frame
  periods more in faithful timing for a command that waits for the vertical blank.
"""

from __future__ import annotations

from collections import deque

from protocol import commands as c

__all__ = [
    "Pacer",
    "MAX_CHUNK",
    "MIN_CHUNK",
    "CHUNK_STEP",
    "MIN_RTO",
    "FIRST_RTO",
    "IN_FLIGHT",
    "IN_FLIGHT_BYTES",
]

MAX_CHUNK = 65536  #: largest bulk chunk (bytes of data; capped by the profile's payload)
MIN_CHUNK = 64  #: smallest bulk chunk
CHUNK_STEP = 256  #: bytes a chunk grows by after each chunk that got through
MIN_RTO = 0.05  #: shortest wait for a reply before resending (scheduling jitter)
FIRST_RTO = 0.2  #: wait for a command kind not measured yet (an early resend is harmless)
IN_FLIGHT = 32  #: frames in flight on the link, well inside the device's record of 64
IN_FLIGHT_BYTES = 32768  #: bulk window: at least this many bytes in flight
UNKNOWN_RATE = 2e6  #: bytes per second assumed of a line not measured yet (no baud rate)
_RATE_KEEP = 32
_RATE_SAMPLE_MIN = 4096  #: bytes a delivery must have moved to say anything about the rate


class Pacer:
    """Chunk size, line rate and service times of one link (not thread-safe: the link
    calls it with its lock held).

    Parameters
    ----------
    line_rate
        Bytes per second of a real line (baud / 10), the ceiling of the measured rate;
        ``None`` for ptys, sockets and in-process ports, whose rate is only measured.
    """

    def __init__(self, line_rate: float | None = None) -> None:
        if line_rate is not None and line_rate <= 0:
            raise ValueError("line_rate must be positive")
        self.line_rate = line_rate
        self.frame_period = 0.0  #: faithful timing: seconds between vertical blanks
        self._service: dict[type[c.Command], tuple[float, float]] = {}
        self.new_line()

    def new_line(self) -> None:
        """A new port: measure its rate again and start from the largest chunks (the
        device's service times stay)."""
        self.chunk = MAX_CHUNK
        self._rates: deque[float] = deque(maxlen=_RATE_KEEP)
        self._line_free = 0.0
        self._last_delivery = 0.0
        self._last_shrink = 0.0

    # ------------------------------------------------------------------ chunks

    def limit(self, max_payload: int) -> None:
        """The device's payload limit is known: chunks are never larger."""
        self.chunk = min(self.chunk, max_payload)

    def chunk_for(self, limit: int) -> int:
        """The chunk to cut now, for a command carrying at most ``limit`` data bytes."""
        return max(1, min(self.chunk, limit))

    def window(self, window: int) -> int:
        """Frames in flight for a bulk batch: ``window``, more while chunks are small."""
        return max(window, min(IN_FLIGHT, IN_FLIGHT_BYTES // max(1, self.chunk)))

    def shrink(self, sent: float, now: float) -> bool:
        """A chunk last sent at ``sent`` was lost; whether the chunks became smaller."""
        if sent < self._last_shrink or self.chunk <= MIN_CHUNK:
            return False
        self.chunk = max(MIN_CHUNK, self.chunk // 2)
        self._last_shrink = now
        return True

    def unshrink(self, max_payload: int) -> None:
        """Take back a decrease that a needless timeout caused."""
        self.chunk = min(MAX_CHUNK, max_payload, self.chunk * 2)

    def grow(self, max_payload: int) -> None:
        """A chunk got through at its first attempt."""
        self.chunk = min(MAX_CHUNK, max_payload, self.chunk + CHUNK_STEP)

    # ------------------------------------------------------------------ time

    def rate(self) -> float:
        """Bytes per second the line moves (the best recent measurement, capped)."""
        measured = max(self._rates) if self._rates else None
        if self.line_rate is not None:
            return min(measured or self.line_rate, self.line_rate)
        return measured or UNKNOWN_RATE

    def transfer_time(self, command: c.Command, wire_bytes: int, reply_overhead: int) -> float:
        """Seconds the command's frame and its reply need on the line."""
        reply = reply_overhead
        if isinstance(command, c.ReadBank | c.ReadFrame | c.ReadFrameZ):
            reply += command.length + command.length // 254  # COBS adds one in 254
        return (wire_bytes + reply) / self.rate()

    def schedule(self, now: float, transfer: float) -> float:
        """A frame needing ``transfer`` seconds goes out at ``now``: seconds of bytes ahead
        of it on the line."""
        ahead = max(0.0, self._line_free - now)
        self._line_free = now + ahead + transfer
        return ahead

    def service_time(self, kind: type[c.Command]) -> float:
        """How long the device may take over a command of this kind beyond its bytes; a
        kind not measured yet gets the slowest kind's, or ``FIRST_RTO`` on a new link."""
        measured = self._service.get(kind)
        if measured is not None:
            wait = _rto(*measured)
        elif self._service:
            wait = max(_rto(s, v) for s, v in self._service.values())
        else:
            wait = FIRST_RTO
        if self.frame_period and c.waits_for_vblank(kind.OPCODE):
            wait += 2 * self.frame_period
        return wait

    def stalled(self, waited: float) -> None:
        """A reply took ``waited`` seconds although nothing was lost (the device was busy):
        every kind's wait becomes at least about twice that, then decays with new samples."""
        for kind, (srtt, var) in self._service.items():
            self._service[kind] = (max(srtt, waited / 2), max(var, waited / 4))

    def delivered(
        self,
        kind: type[c.Command],
        *,
        now: float,
        sent: float,
        issued: float,
        moved: int,
        transfer: float,
        first_attempt: bool,
    ) -> None:
        """A reply came at ``now`` to a frame last sent at ``sent`` and first at ``issued``,
        while the link moved ``moved`` bytes."""
        elapsed = now - issued
        if moved >= _RATE_SAMPLE_MIN and elapsed > 0:
            self._rates.append(moved / elapsed)
        if first_attempt:  # Karn: a resent frame's reply may answer either attempt
            start = max(sent, self._last_delivery)  # replies come in order: queued behind
            sample = max(0.0, now - start - transfer)
            old = self._service.get(kind)
            if old is None:
                self._service[kind] = (sample, sample / 2)
            else:
                srtt, var = old
                var = 0.75 * var + 0.25 * abs(srtt - sample)
                self._service[kind] = (0.875 * srtt + 0.125 * sample, var)
        self._last_delivery = now


def _rto(srtt: float, var: float) -> float:
    return max(MIN_RTO, 2 * srtt + 4 * var)
