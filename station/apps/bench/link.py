"""Link benchmark: the pty's raw rate, bank loads, LUT round trips, commit to picture.

Every speed is set against a baseline measured in the same run, because the machines are
noisy: ``raw_pty_MBps`` pushes bytes through a fresh pseudo-terminal pair between two
processes with nothing else on the line (the ceiling of any protocol over a pty), and
``bank_load_MBps`` moves whole verified banks through the full protocol to a real
``devicesim serve --timing fast``.  Throughputs are medians over repeats, in 10**6 bytes
per second.

- ``lut_rtt_us_*``: one LOAD_LUT of a 256-entry input LUT (the trackball's usual change),
  from the call to its acknowledgement, through the link and its reader thread;
- ``rtt_breakdown_us``: where that round trip goes (medians): ``link_wrapper`` (argument
  checks and the job around the exchange), ``encode``, ``write``, ``line_and_device`` (from
  the frame written to the reply's bytes read by the reader thread), ``decode`` (the reader
  decoding it and handing it over), ``wakeup`` (the caller running again); beside them the
  baselines ``raw_pty_rtt`` (the same bytes there and back through a fresh pty to an echo
  process: two process wakeups, nothing else) and ``device_handling`` (the device's own
  work, measured in process by ``python -m devicesim.bench_frame --endpoint``), and
  ``device_select_and_wakeups`` = write + line_and_device - raw_pty_rtt - device_handling;
- ``sun_move_ms``: ``Station.apply`` of a sun move on Jacksboro (paper44) until the new
  frame is in the video output, split into ``compile``, ``link`` (the time spent waiting
  for replies; requests in flight together, a pipelined burst, count once) and ``rest``
  (the shadow model, the wait for the video output); ``round_trips`` is the number of
  such waits (1 when the session check, the LUT and the COMMIT go in one burst);
- ``commit_to_frame_ms_median``: from sending COMMIT after staging an output-LUT change
  until the new picture is in the video output (shared memory, polled as the console's
  monitor would); the same in faithful timing is reported beside it for comparison with
  the hardware's one frame.
- ``line_budget``: what a scene load, a sun move and a haze change carry on the line each
  way (Jacksboro, paper44), without verification, verified by the frame CRC, and verified
  by reading the frame back, with the time each takes at 9600, 115200 and 1 Mbaud (10 bits
  a byte; the busier direction, the line being full duplex).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tty
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol import commands as c
from station.apps.bench.harness import (
    device_bench,
    median,
    paired_ratio,
    percentile,
    table,
    take_turns,
)
from station.aspect import Aspect
from station.controller import BAUD_RATES, LineCount, Station
from station.errors import StationError
from station.transport.connect import connect
from station.transport.exchange import RoundTrip
from station.transport.link import Link
from station.transport.video import VideoReader

__all__ = [
    "LinkBenchConfig",
    "QUICK",
    "FULL",
    "RawPty",
    "raw_pty_MBps",
    "run_link_bench",
    "TARGETS",
    "line_budget",
    "format_line_budget",
]

MB = 1e6
TARGETS = {
    "bank_load_vs_raw_min": 0.35,
    "lut_rtt_us_max": 1000.0,
    "lut_rtt_us_median_max": 100.0,
    "lut_rtt_us_p99_max": 1000.0,
    "sun_move_ms_median_max": 2.0,
}
DEVICE_SHARE_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class LinkBenchConfig:
    raw_bytes: int  #: bytes per raw-pty repeat
    repeats: int  #: repeats of each throughput measurement
    banks_per_repeat: int  #: full banks loaded per bank-load repeat
    lut_round_trips: int
    commits: int
    sun_moves: int = 30


QUICK = LinkBenchConfig(
    raw_bytes=8 << 20,
    repeats=5,
    banks_per_repeat=8,
    lut_round_trips=400,
    commits=20,
    sun_moves=12,
)
FULL = LinkBenchConfig(
    raw_bytes=16 << 20,
    repeats=9,
    banks_per_repeat=24,
    lut_round_trips=3000,
    commits=60,
    sun_moves=40,
)

# The far end of the raw measurement: read exactly N bytes from the pty master it inherits,
# in large blocks as the device server does, and say when they are all in.
_SINK = """
import os, sys
fd = int(sys.argv[1])
for line in sys.stdin:
    total, got = int(line), 0
    print("ready", flush=True)
    while got < total:
        got += len(os.read(fd, 1 << 20))
    print("done", flush=True)
"""


# The far end of the raw round trip: read a request of N bytes, answer M bytes, until EOF.
_ECHO = """
import os, sys
fd, need, reply = int(sys.argv[1]), int(sys.argv[2]), bytes(int(sys.argv[3]))
try:
    while True:
        got = 0
        while got < need:
            data = os.read(fd, 1 << 16)
            if not data:
                sys.exit(0)
            got += len(data)
        os.write(fd, reply)
except OSError:
    pass
"""


def raw_pty_rtt_us(count: int, request: int, reply: int) -> list[float]:
    """Round trips of ``request`` bytes out and ``reply`` bytes back through a fresh pty to
    an echo process (microseconds each): the floor under any protocol's round trip."""
    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        echo = subprocess.Popen(
            [sys.executable, "-c", _ECHO, str(master), str(request), str(reply)],
            pass_fds=(master,),
            stdin=subprocess.DEVNULL,
        )
    except BaseException:
        os.close(master)
        os.close(slave)
        raise
    os.close(master)
    payload = bytes(request)
    times: list[float] = []
    try:
        for i in range(count + 20):  # the first ones start the echo process
            start = time.perf_counter()
            os.write(slave, payload)
            got = 0
            while got < reply:
                got += len(os.read(slave, 1 << 16))
            if i >= 20:
                times.append((time.perf_counter() - start) * 1e6)
    finally:
        os.close(slave)
        try:
            echo.wait(10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return times


def device_share(quick: bool) -> dict[str, float]:
    """The device's own share of a round trip and of a commit, measured in the simulator's
    process (``python -m devicesim.bench_frame --endpoint``): the station never imports it."""
    options = ["--endpoint", *(["--quick"] if quick else [])]
    figures = device_bench(options, "endpoint", DEVICE_SHARE_TIMEOUT_S, "device timing")
    return {str(k): float(v) for k, v in figures.items()}


def rtt_breakdown(
    totals: list[float], trace: list[RoundTrip], raw: list[float], device: dict[str, float]
) -> dict[str, float]:
    """Medians of each stage of the LUT round trip, with the baselines beside them."""
    stages = {
        name: median([getattr(t, name) for t in trace]) for name in (*RoundTrip.STAGES, "total")
    }
    total = median(totals)
    handling = device.get("lut_handling_us", 0.0)
    raw_rtt = median(raw)
    return {
        "total": total,
        "total_p99": percentile(totals, 99),
        "link_wrapper": max(0.0, total - stages["total"]),
        **{k: v for k, v in stages.items() if k != "total"},
        "exchange_total": stages["total"],
        "raw_pty_rtt": raw_rtt,
        "device_handling": handling,
        "device_select_and_wakeups": stages["write"]
        + stages["line_and_device"]
        - raw_rtt
        - handling,
    }


class RawPty:
    """A fresh pty pair whose master is read by a separate sink process, for the baseline.

    ``measure(total)`` writes ``total`` bytes into the slave ``block`` bytes at a time (as
    a link writes frames) and returns the rate at which the sink received them.  The pair
    stays open between measurements, so they can be interleaved with the protocol's own
    and both see the same load on a noisy machine.
    """

    def __init__(self, block: int = 1 << 16) -> None:
        master, slave = os.openpty()
        try:
            tty.setraw(slave)
            self._sink = subprocess.Popen(
                [sys.executable, "-c", _SINK, str(master)],
                pass_fds=(master,),
                stdout=subprocess.PIPE,
                stdin=subprocess.PIPE,
                text=True,
            )
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        os.close(master)  # the sink holds it now
        self._slave: int | None = slave
        self._payload = memoryview(
            np.random.default_rng(0).integers(0, 256, block, np.uint8).tobytes()
        )
        self.block = block

    def measure(self, total: int) -> float:
        assert self._slave is not None and self._sink.stdin and self._sink.stdout
        self._sink.stdin.write(f"{total}\n")
        self._sink.stdin.flush()
        if self._sink.stdout.readline().strip() != "ready":
            raise StationError("raw pty sink did not answer")
        start = time.perf_counter()
        sent = 0
        while sent < total:
            sent += os.write(self._slave, self._payload[: min(self.block, total - sent)])
        if self._sink.stdout.readline().strip() != "done":
            raise StationError("raw pty sink stopped early")
        return total / (time.perf_counter() - start) / MB

    def close(self) -> None:
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None
        for stream in (self._sink.stdin, self._sink.stdout):
            if stream is not None:
                stream.close()
        try:
            self._sink.wait(10)
        except subprocess.TimeoutExpired:
            self._sink.kill()
            self._sink.wait()

    def __enter__(self) -> RawPty:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def raw_pty_MBps(total: int, repeats: int, block: int = 1 << 16) -> list[float]:
    """The raw pty rate, ``repeats`` times (MB/s each)."""
    with RawPty(block) as raw:
        return [raw.measure(total) for _ in range(repeats)]


def _bank_load_rate(link: Link, banks: list[np.ndarray], count: int) -> float:
    """Load ``count`` whole banks (verified by checksum); MB/s."""
    start = time.perf_counter()
    for i in range(count):
        link.load_bank(i % len(banks), banks[i % len(banks)], verify=True)
    return count * banks[0].size / (time.perf_counter() - start) / MB


def _throughputs(link: Link, config: LinkBenchConfig) -> tuple[list[float], list[float]]:
    """Raw pty and bank-load rates (MB/s), measured in turns so that both see the same load."""
    profile = link.profile
    assert profile is not None
    size = profile.width * profile.height
    rng = np.random.default_rng(1)
    banks = [rng.integers(0, 256, size, dtype=np.uint8) for _ in range(profile.banks)]
    with RawPty() as raw:
        raw.measure(1 << 20)  # warm-up, smaller than a sample
        _bank_load_rate(link, banks, 1)
        rates = take_turns(
            {
                "raw": lambda: raw.measure(config.raw_bytes),
                "bank": lambda: _bank_load_rate(link, banks, config.banks_per_repeat),
            },
            config.repeats,
            warmup=False,
        )
    for b in range(min(profile.banks, config.banks_per_repeat)):  # the bytes really arrived
        if link.read_bank(b) != banks[b].tobytes():
            raise StationError(f"bank {b} read back differs from what was loaded")
    return rates["raw"], rates["bank"]


def _lut_round_trips(link: Link, count: int) -> tuple[list[float], list[RoundTrip], int]:
    """LOAD_LUT round trips (us each), their traced stages, and the frame's wire bytes."""
    rng = np.random.default_rng(2)
    tables = [rng.integers(-4000, 4000, 256).astype(np.int16) for _ in range(8)]
    link.load_lut(c.LutKind.INPUT, 0, 0, tables[0])  # warm-up
    sent0 = link.stats.bytes_sent
    link.load_lut(c.LutKind.INPUT, 0, 0, tables[1])
    wire = link.stats.bytes_sent - sent0
    times = []
    trace: list[RoundTrip] = []
    with link.tracing(trace):
        for i in range(count):
            start = time.perf_counter()
            link.load_lut(c.LutKind.INPUT, 0, 0, tables[i % len(tables)])
            times.append((time.perf_counter() - start) * 1e6)
    return times, trace, wire


def sun_moves(link: Link, video: VideoReader | None, count: int) -> dict[str, float]:
    """``Station.apply`` of sun moves on Jacksboro (paper44) to the frame in the video
    output: medians of the whole (ms) and of its parts."""
    from station.scene.bundle import load_scene

    scene = load_scene("sample:jacksboro", coding="paper44")
    station = Station(link, scene, video=video)
    station.apply(_SUN)
    totals: list[float] = []
    compiles: list[float] = []
    links: list[float] = []
    trips: list[float] = []
    for i in range(count):
        trace: list[RoundTrip] = []
        with link.tracing(trace):
            report = station.apply(_SUN.with_(sun_azimuth=300.0 + (i % 2) * 15.0 + i * 0.01))
        totals.append(report.update_ms)
        compiles.append(report.compile_ms)
        spans = _waits(trace)
        links.append(sum(end - start for start, end in spans) * 1e3)
        trips.append(float(len(spans)))
    total = median(totals)
    return {
        "median": total,
        "p99": percentile(totals, 99),
        "compile": median(compiles),
        "link": median(links),
        "round_trips": median(trips),
        "rest": max(0.0, total - median(compiles) - median(links)),
    }


def _waits(trace: list[RoundTrip]) -> list[tuple[float, float]]:
    """The round trips a caller waited for, as (start, end) seconds: requests in flight
    together (a pipelined burst) make one wait."""
    spans: list[tuple[float, float]] = []
    for start, end in sorted((t.start, t.start + t.total / 1e6) for t in trace):
        if spans and start <= spans[-1][1]:
            spans[-1] = (spans[-1][0], max(spans[-1][1], end))
        else:
            spans.append((start, end))
    return spans


def _commit_to_frame(link: Link, reader: VideoReader | None, count: int) -> list[float]:
    """Stage a new red output LUT, commit, poll the video output until the picture shows
    it; milliseconds per commit.  The last picture is checked pixel for pixel."""
    profile = link.profile
    assert profile is not None
    if reader is None:
        raise StationError("commit to video needs the device's video output")
    size = profile.width * profile.height
    bank = np.random.default_rng(3).integers(0, 256, size, dtype=np.uint8)
    link.reset()
    link.load_bank(0, bank)
    link.load_lut(c.LutKind.INPUT, 0, 0, np.arange(256))  # A = bank value, B = 0
    link.set_display(c.DisplayMode.LIVE, 0)
    link.commit()
    times = []
    entries = np.arange(profile.output_lut_entries)
    # Commits at random moments of the video clock: right after a picture shows, the next
    # commit would always just miss a blank and wait a whole frame in faithful timing.
    phase = np.random.default_rng(4).uniform(0.0, 1.0 / profile.frame_rate, count)
    shown: np.ndarray | None = None
    table = entries
    for i in range(count):
        table = ((entries * (i + 3)) // 7 % 256).astype(np.uint8)
        time.sleep(phase[i])
        link.load_lut(c.LutKind.OUTPUT, 0, 0, table)
        start = time.perf_counter()
        shows_at = link.commit()
        deadline = start + 5.0
        while True:
            got = reader.read()
            if got is not None and got[0] >= shows_at:
                shown = got[1]
                break
            if time.perf_counter() > deadline:
                raise StationError("the committed frame never reached the video output")
        times.append((time.perf_counter() - start) * 1e3)
    expected = table[bank.astype(np.intp) + profile.output_lut_entries // 2]
    if shown is None or not np.array_equal(shown[..., 0].ravel(), expected):
        raise StationError("the video output does not show the committed LUT")
    return times


_SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)
_HAZE = _SUN.with_(visibility_km=10.0, method="multipass", monochrome=True)
#: (update, aspect before it or None for a fresh device, aspect after it)
_BUDGET: tuple[tuple[str, Aspect | None, Aspect], ...] = (
    ("scene load", None, _SUN),
    ("sun move", _SUN, _SUN.with_(sun_azimuth=300.0)),
    ("haze change", _HAZE, _HAZE.with_(visibility_km=4.0)),
)


def _budget_row(update: str, check: str, count: LineCount) -> dict[str, Any]:
    row: dict[str, Any] = {
        "update": update,
        "check": check,
        "sent": count.sent,
        "received": count.received,
    }
    for baud in BAUD_RATES:
        row[f"s_at_{baud}"] = round(count.seconds(baud), 4)
    return row


def line_budget(link: Link, video: VideoReader | None = None) -> list[dict[str, Any]]:
    """Bytes each way of a scene load, a sun move and a haze change on Jacksboro (paper44):
    the update alone, verified by CRC (+ one STATUS) and verified by read-back."""
    from station.scene.bundle import load_scene

    scene = load_scene("sample:jacksboro", coding="paper44")
    rows: list[dict[str, Any]] = []
    for update, before, after in _BUDGET:
        station = Station(link, scene, video=video)
        if before is not None:
            station.apply(before)
            station.verify()
        line0 = dict(station.line)
        station.apply(after)
        station.verify()
        station.frame()
        part = {k: station.line[k] - line0[k] for k in line0}
        rows.append(_budget_row(update, "none", part["update"]))
        rows.append(_budget_row(update, "frame CRC", part["update"] + part["verify"]))
        rows.append(_budget_row(update, "read-back", part["update"] + part["readback"]))
    return rows


def format_line_budget(rows: list[dict[str, Any]]) -> str:
    """The line budget as a plain table."""
    bauds = [f"s at {b}" for b in BAUD_RATES]
    return table(
        ["line budget", "check", "bytes sent", "bytes received", *bauds],
        [
            [
                r["update"],
                r["check"],
                r["sent"],
                r["received"],
                *(r[f"s_at_{b}"] for b in BAUD_RATES),
            ]
            for r in rows
        ],
    )


def run_link_bench(config: LinkBenchConfig, profile: str = "gmr270") -> dict[str, Any]:
    """All link figures, as a JSON-ready dict.

    ``bank_load_vs_raw`` is the paired ratio (median over the rounds of bank-load rate to
    raw rate within a round), the figure the target is checked on.
    """
    with connect(profile=profile, timing="fast") as device:
        raw, banks = _throughputs(device.link, config)
        luts, trace, wire = _lut_round_trips(device.link, config.lut_round_trips)
        raw_rtt = raw_pty_rtt_us(config.lut_round_trips, wire, 24)
        commits = _commit_to_frame(device.link, device.video, config.commits)
        moves = sun_moves(device.link, device.video, config.sun_moves)
        budget = line_budget(device.link, device.video) if profile == "gmr270" else []
    with connect(profile=profile, timing="faithful") as device:
        faithful = _commit_to_frame(device.link, device.video, max(5, config.commits // 4))
    vs_raw = paired_ratio(banks, raw)
    lut_median = median(luts)
    share = device_share(config.lut_round_trips < FULL.lut_round_trips)
    breakdown = rtt_breakdown(luts, trace, raw_rtt, share)
    return {
        "raw_pty_MBps": median(raw),
        "bank_load_MBps": median(banks),
        "lut_rtt_us_median": lut_median,
        "lut_rtt_us_p99": percentile(luts, 99),
        "commit_to_frame_ms_median": median(commits),
        "commit_to_frame_ms_p99": percentile(commits, 99),
        "commit_to_frame_ms_median_faithful": median(faithful),
        "rtt_breakdown_us": breakdown,
        "sun_move_ms": moves,
        "device_share_us": share,
        "bank_load_vs_raw": vs_raw,
        "line_budget": budget,
        "targets": {
            **TARGETS,
            "bank_load_ok": vs_raw >= TARGETS["bank_load_vs_raw_min"],
            "lut_rtt_ok": lut_median < TARGETS["lut_rtt_us_max"],
            "lut_rtt_median_ok": lut_median <= TARGETS["lut_rtt_us_median_max"],
            "lut_rtt_p99_ok": breakdown["total_p99"] <= TARGETS["lut_rtt_us_p99_max"],
            "sun_move_ok": moves["median"] <= TARGETS["sun_move_ms_median_max"],
        },
        "samples": {
            "raw_pty_MBps": raw,
            "bank_load_MBps": banks,
            "lut_round_trips": len(luts),
            "commits": len(commits),
            "commits_faithful": len(faithful),
        },
        "config": {
            "profile": profile,
            "raw_bytes": config.raw_bytes,
            "repeats": config.repeats,
            "banks_per_repeat": config.banks_per_repeat,
        },
    }
