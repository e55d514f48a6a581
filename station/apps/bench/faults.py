"""``station bench faults``: the link's fault matrix, measured end to end (issue 8's table).

Every case runs real programs: a ``devicesim serve`` (a fresh one per case, so its peak
RSS, ``VmHWM`` in ``/proc/PID/status``, belongs to that case alone) and, where the line is
noisy, a ``devicesim line`` between it and the station that flips, drops and duplicates
bytes at set per-byte rates from a fixed seed.  The station never imports the simulator: it
starts both as programs and talks to them only through ptys, as it would to hardware.

Per case: ``completed`` (the job was done and checked), ``seconds``, ``MBps`` (10**6 bytes
of payload per second), ``retries`` (frames resent plus chunks cut again), ``chunk_min``
(smallest chunk the link reached), ``corrupted_accepted`` (bytes the station took that
differ from the truth, checked over a clean line afterwards; must be 0),
``executions_per_pass`` (write-back passes executed per pass requested; must be 1) and
``device_peak_rss_MB``.  Cases that do not apply leave a figure ``None``.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import serial

from protocol import codec
from protocol import commands as c
from protocol.connection import NEED_DATA, Connection, Received
from protocol.profile import Profile
from station.apps.bench.harness import environment, table, write_json
from station.errors import DeviceGoneError, PortBusyError, SessionLostError, StationError
from station.transport.device_process import DeviceProcess, LineProcess
from station.transport.link import READER_IDLE, Link

if TYPE_CHECKING:  # the scene stack is imported only by the cases that need it
    from station.aspect import Aspect
    from station.controller import Station

__all__ = ["FaultCase", "run_fault_matrix", "add_parser", "TARGETS"]

#: What issue 8 asks of the cases it names (checked in the report).
TARGETS = {
    "512^2 load, flip+drop+dup 1e-4": 10.0,  # seconds at most
    "512^2 load, flip 1e-3": 60.0,
    "restore after a device restart": 2.0,
}
LINK_TIMEOUT_S = 20.0
_SCENE = "sample:jacksboro"


@dataclass
class FaultCase:
    """One row of the matrix (the JSON fields issue 8 names, plus a note)."""

    name: str
    completed: bool = False
    seconds: float | None = None
    MBps: float | None = None
    retries: int | None = None
    chunk_min: int | None = None
    corrupted_accepted: int | None = None
    executions_per_pass: float | None = None
    device_peak_rss_MB: float | None = None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------- helpers


def peak_rss_mb(pid: int) -> float | None:
    """A process's peak resident set (``VmHWM``) in MB, or ``None`` if it cannot be read."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return None


@contextmanager
def _device(
    profile: str = "gmr270", timing: str = "fast", size: tuple[int, int] | None = None
) -> Iterator[DeviceProcess]:
    extra = () if size is None else ("--size", f"{size[0]}x{size[1]}")
    with DeviceProcess.start(profile=profile, timing=timing, extra_args=extra) as dev:
        yield dev


def _link_figures(case: FaultCase, link: Link) -> None:
    s = link.stats
    case.retries = s.retries + s.resplits
    case.chunk_min = min(s.chunk_min, link.profile.max_payload if link.profile else s.chunk_min)


class _RawHost:
    """A host that does not lock the port and sends exactly the frames it is told to."""

    def __init__(self, port: str) -> None:
        self.port = serial.Serial(port, timeout=0.05, write_timeout=10.0)
        self.conn = Connection("host")
        self.seq = 40000

    def send(self, command: c.Command, seq: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        wire = self.conn.send(seq, command)
        self.port.write(wire)
        return wire

    def replies(self, count: int, timeout: float) -> list[tuple[int, c.Reply]]:
        out: list[tuple[int, c.Reply]] = []
        deadline = time.monotonic() + timeout
        while len(out) < count and time.monotonic() < deadline:
            try:
                data = self.port.read(self.port.in_waiting or 1)
            except serial.SerialException:  # another reader on the pty took the bytes
                data = b""
            if not data:
                continue
            self.conn.receive_data(data)
            while (event := self.conn.next_event()) is not NEED_DATA:
                if isinstance(event, Received) and isinstance(event.message, c.Reply):
                    out.append((event.seq, event.message))
        return out

    def call(self, command: c.Command, timeout: float = 5.0) -> c.Reply | None:
        """Send ``command`` and wait for its reply (others are discarded)."""
        self.send(command)
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            for seq, reply in self.replies(1, left):
                if seq == self.seq:
                    return reply
        return None

    def close(self) -> None:
        self.port.close()


def _increment_pass(link: Link, bank: int = 0) -> None:
    """Processor 0 adds 1 (mod 256) to ``bank`` at each pass (so a repeat shows)."""
    profile = link.profile
    assert profile is not None
    r = np.arange(profile.output_lut_entries) - profile.output_lut_entries // 2
    link.set_selector(0, 0, c.Source.BANK, bank)
    link.set_selector(0, 1, c.Source.BANK, bank)
    link.load_lut(c.LutKind.INPUT, 0, 0, np.arange(profile.input_lut_entries) + 1)
    link.load_lut(c.LutKind.INPUT, 0, 1, np.zeros(profile.input_lut_entries, np.int64))
    link.set_alu(0, c.AluOp.ADD, 0)
    link.load_lut(c.LutKind.OUTPUT, 0, 0, r % 256)
    link.set_routing(0, c.Route.WRITEBACK, 0, bank)
    link.commit()


def _passes_run(before: bytes, after: bytes) -> float:
    """How many increment passes turned ``before`` into ``after`` (-1: not a whole number)."""
    diff = (np.frombuffer(after, np.uint8).astype(np.int16) - np.frombuffer(before, np.uint8)) % 256
    return float(diff[0]) if (diff == diff[0]).all() else -1.0


# ---------------------------------------------------------------------- bank transfers


def load_case(
    name: str,
    *,
    flip: float = 0.0,
    drop: float = 0.0,
    dup: float = 0.0,
    profile: str = "gmr270",
    size: tuple[int, int] = (512, 512),
    seed: int = 1,
    reads: bool = False,
) -> FaultCase:
    """Load a random bank through a noisy line (and read it, and the frame, back through it
    with ``reads``), then count wrong bytes over a clean line."""
    case = FaultCase(name)
    rng = np.random.default_rng(seed)
    n = size[0] * size[1]
    truth = [rng.integers(0, 256, n, dtype=np.uint8).tobytes() for _ in range(3)]
    with _device(profile, size=size) as dev:
        try:
            if reads:  # the banks go in over a clean line; the noisy one only reads
                with Link.open(dev.port, timeout=LINK_TIMEOUT_S) as clean:
                    for b, data in enumerate(truth):
                        clean.load_bank(b, data)
                    clean.set_display(c.DisplayMode.BANKS, 0, (0, 1, 2))
                    clean.commit()
            with LineProcess.start_line(dev.port, flip=flip, drop=drop, dup=dup, seed=seed) as line:
                with Link.open(line.port, timeout=LINK_TIMEOUT_S) as link:
                    t0 = time.perf_counter()
                    if reads:
                        got_bank = link.read_bank(0)
                        frame = link.read_frame().tobytes()
                        moved = len(got_bank) + len(frame)
                        expected = np.stack(
                            [np.frombuffer(t, np.uint8) for t in truth], axis=-1
                        ).tobytes()
                        wrong = _wrong(got_bank, truth[0]) + _wrong(frame, expected)
                    else:
                        link.load_bank(0, truth[0])
                        moved, wrong = n, 0
                    case.seconds = time.perf_counter() - t0
                    case.MBps = moved / case.seconds / 1e6
                    _link_figures(case, link)
            if not reads:
                with Link.open(dev.port, timeout=LINK_TIMEOUT_S) as clean:
                    wrong = _wrong(clean.read_bank(0), truth[0])
            case.corrupted_accepted = wrong
            case.completed = wrong == 0
        except StationError as exc:
            case.note = str(exc)
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


def _wrong(got: bytes, truth: bytes) -> int:
    if len(got) != len(truth):
        return max(len(got), len(truth))
    return int(np.count_nonzero(np.frombuffer(got, np.uint8) != np.frombuffer(truth, np.uint8)))


# ---------------------------------------------------------------------- other hosts


def second_host_case() -> FaultCase:
    """Host A's pass reply is lost; host B identifies; A resends the same frame."""
    case = FaultCase("reply lost, another host identifies, A resends")
    with _device() as dev:
        with LineProcess.start_line(dev.port) as line, Link.open(line.port, timeout=5.0) as a:
            size = a.profile.width * a.profile.height if a.profile else 0
            start = (np.arange(size) * 7 % 256).astype(np.uint8).tobytes()
            a.load_bank(0, start)
            _increment_pass(a)
            outcome: list[BaseException | int] = []

            def run_pass() -> None:
                try:
                    outcome.append(a.trigger_pass(0))
                except StationError as exc:
                    outcome.append(exc)

            os.kill(line.pid, signal.SIGUSR1)  # from now on nothing reaches A
            time.sleep(0.2)
            t0 = time.perf_counter()
            worker = threading.Thread(target=run_pass)
            worker.start()
            time.sleep(0.3)  # A's pass has run; its reply (and resends' replies) are lost
            b = _RawHost(dev.port)  # on the device's own pty: it shares the line's reads
            try:
                b_reply = b.call(c.Identify(), timeout=1.0)
            finally:
                b.close()
            os.kill(line.pid, signal.SIGUSR2)  # the line is good again: A's resend arrives
            worker.join(30)
            case.seconds = time.perf_counter() - t0
            _link_figures(case, a)
        with Link.open(dev.port, timeout=5.0) as check:
            case.executions_per_pass = _passes_run(start, check.read_bank(0))
        got = outcome[0] if outcome else None
        case.note = (
            f"A got {type(got).__name__}: {got}; B saw its IDENTIFY reply: "
            f"{isinstance(b_reply, c.IdentifyReply)}"
        )
        case.completed = isinstance(got, SessionLostError) and case.executions_per_pass == 1
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


def _station(link: Link) -> tuple[Station, Aspect]:
    from station.aspect import Aspect  # the scene stack only for the cases that need it
    from station.controller import Station
    from station.scene.bundle import load_scene

    return Station(link, load_scene(_SCENE)), Aspect(sun_azimuth=135.0, sun_elevation=30.0)


def _clean_render(aspect: Aspect) -> bytes:
    with _device() as dev, Link.open(dev.port, timeout=LINK_TIMEOUT_S) as link:
        station, _ = _station(link)
        station.apply(aspect)
        return bytes(station.frame().tobytes())


def reset_between_updates_case() -> FaultCase:
    """Station A applies a1; another host resets the device; A applies a2."""
    case = FaultCase("another host resets between updates")
    with _device() as dev, Link.open(dev.port, timeout=LINK_TIMEOUT_S) as link:
        station, a1 = _station(link)
        station.apply(a1)
        time.sleep(2 * READER_IDLE)  # our reader has stopped: the other host reads its replies
        other = _RawHost(dev.port)
        try:
            other.call(c.Identify())
            other.call(c.Reset())
        finally:
            other.close()
        a2 = a1.with_(sun_azimuth=200.0)
        t0 = time.perf_counter()
        report = station.apply(a2)
        case.seconds = time.perf_counter() - t0
        got = bytes(station.frame().tobytes())
        _link_figures(case, link)
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    want = _clean_render(a2)
    case.corrupted_accepted = _wrong(got, want)
    case.completed = got == want
    case.note = (
        f"update reloaded {report.wire.banks} banks; frame equals a clean render: {got == want}"
    )
    return case


def two_stations_case() -> FaultCase:
    case = FaultCase("two stations open one port")
    with _device() as dev, Link.open(dev.port, timeout=5.0) as first:
        t0 = time.perf_counter()
        try:
            Link.open(dev.port, timeout=5.0).close()
            case.note = "the second station opened the port"
        except PortBusyError as exc:
            case.note = str(exc)
            case.completed = isinstance(first.status(), c.StatusReply)
        case.seconds = time.perf_counter() - t0
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


def restart_case() -> FaultCase:
    """The device is killed between updates; the station reconnects to a new one and
    restores its aspect, which must equal the picture it had."""
    case = FaultCase("restore after a device restart")
    with _device() as first:
        link = Link.open(first.port, timeout=2.0)
        try:
            station, a1 = _station(link)
            station.apply(a1)
            before = bytes(station.frame().tobytes())
            first.kill()
            errors: list[str] = []
            for _ in range(2):
                try:
                    station.apply(a1.with_(sun_azimuth=80.0))
                except DeviceGoneError as exc:
                    errors.append(str(exc))
            with _device() as second:
                t0 = time.perf_counter()
                link.reconnect(second.port)
                station.reconnect()
                case.seconds = time.perf_counter() - t0
                after = bytes(station.frame().tobytes())
                _link_figures(case, link)
                case.device_peak_rss_MB = peak_rss_mb(second.pid)
        finally:
            link.close()
    case.corrupted_accepted = _wrong(after, before)
    case.completed = after == before and len(errors) == 2
    case.note = f"errors while gone: {errors[:1]}"
    return case


# ---------------------------------------------------------------------- the device's bounds


def same_seq_case() -> FaultCase:
    """Faithful timing: two different commands in flight with one sequence number."""
    case = FaultCase("two commands in flight with one seq (faithful)")
    with _device(timing="faithful") as dev:
        with Link.open(dev.port, timeout=5.0) as setup:
            size = setup.profile.width * setup.profile.height if setup.profile else 0
            start = bytes(size)
            setup.load_bank(0, start)
            _increment_pass(setup)
        host = _RawHost(dev.port)
        try:
            host.call(c.Identify())
            seq = 777
            t0 = time.perf_counter()
            first = host.send(c.TriggerPass(0), seq)
            second = host.send(c.SetAlu(1, c.AluOp.SUB, 2), seq)
            replies = host.replies(2, 3.0)
            host.port.write(first)  # the record must still answer the pass with its reply
            again = host.replies(1, 3.0)
            host.port.write(second)
            again2 = host.replies(1, 3.0)
            case.seconds = time.perf_counter() - t0
            bank = host.call(c.ReadBank(0, 0, min(size, 60000)))
        finally:
            host.close()
        kinds = [type(r).__name__ for _, r in replies]
        internal = any(
            isinstance(r, c.ErrorReply) and r.code == c.ErrorCode.INTERNAL
            for _, r in replies + again + again2
        )
        pass_reply = next((r for _, r in replies if isinstance(r, c.PassReply)), None)
        record_ok = bool(again) and again[0][1] == pass_reply
        if isinstance(bank, c.BankData):
            case.executions_per_pass = _passes_run(start[: len(bank.data)], bank.data)
        case.note = f"replies {kinds}, resend of the pass answered {again[:1]}"
        case.completed = not internal and record_ok and case.executions_per_pass == 1
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


def read_frame_burst_case(burst: int) -> FaultCase:
    """``burst`` bytes of largest READ_FRAME requests at once, replies read slowly."""
    case = FaultCase(f"{burst // 1024} KiB burst of max-size READ_FRAME")
    with _device() as dev:
        host = _RawHost(dev.port)
        try:
            profile = host.call(c.Identify())
            assert isinstance(profile, c.IdentifyReply)
            p: Profile = profile.profile
            length = codec.max_data(c.FrameData, p.max_payload)
            frame = host.conn.send(1, c.ReadFrame(0, min(length, p.width * p.height * 3)))
            count = max(1, burst // len(frame))
            data = frame * count
            t0 = time.perf_counter()
            writer = threading.Thread(target=_write_quietly, args=(host.port, data))
            writer.start()
            time.sleep(1.0)  # the host does not read: the device must not buffer for it
            moved = 0
            deadline = time.monotonic() + 120
            while writer.is_alive() or moved < count * length:
                got = host.port.read(1 << 20)
                moved += len(got)
                if not got and not writer.is_alive() or time.monotonic() > deadline:
                    break
            writer.join(10)
            host.port.reset_input_buffer()
            t1 = time.perf_counter()
            answered = isinstance(host.call(c.Identify(), timeout=30), c.IdentifyReply)
            case.seconds = time.perf_counter() - t0
            case.MBps = moved / (t1 - t0) / 1e6
            case.note = (
                f"{count} requests; IDENTIFY afterwards answered in "
                f"{time.perf_counter() - t1:.2f} s"
            )
            case.completed = answered
        finally:
            host.close()
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


def _write_quietly(port: serial.Serial, data: bytes) -> None:
    try:
        port.write(data)
    except (serial.SerialException, OSError):
        pass


def faithful_flood_case(seconds: float) -> FaultCase:
    """Faithful timing: passes and bank loads sent without waiting for ``seconds``."""
    case = FaultCase(f"faithful flood of passes and loads, {seconds:g} s")
    with _device(timing="faithful") as dev:
        host = _RawHost(dev.port)
        stop = threading.Event()
        try:
            host.call(c.Identify())
            load = c.LoadBank(1, 0, bytes(32768))
            sent = [0]

            def flood() -> None:
                i = 0
                while not stop.is_set():
                    i += 1  # new sequence numbers: new commands, not retransmissions
                    command = c.TriggerPass(0) if i % 2 else load
                    try:
                        host.port.write(host.conn.send(i & 0x7FFF, command))
                        sent[0] += 1
                    except (serial.SerialException, OSError):
                        pass

            def drain() -> None:
                while not stop.is_set():
                    host.port.read(1 << 16)

            threads = [threading.Thread(target=flood), threading.Thread(target=drain)]
            for t in threads:
                t.start()
            time.sleep(seconds)
            stop.set()
            for t in threads:
                t.join(15)
            host.port.reset_input_buffer()
            t0 = time.perf_counter()
            answered = isinstance(host.call(c.Identify(), timeout=60), c.IdentifyReply)
            case.seconds = time.perf_counter() - t0
            case.note = (
                f"{sent[0]} commands sent; IDENTIFY after the flood answered in "
                f"{case.seconds:.2f} s"
            )
            case.completed = answered
        finally:
            stop.set()
            host.close()
        case.device_peak_rss_MB = peak_rss_mb(dev.pid)
    return case


# ---------------------------------------------------------------------- the matrix


def cases(quick: bool) -> list[tuple[str, Callable[[], FaultCase]]]:
    """Every row of the matrix, as (name, how to run it)."""
    seeds = (1,) if quick else (1, 2, 3)
    rows: list[tuple[str, Callable[[], FaultCase]]] = [
        (
            "512^2 load, clean line (baseline)",
            lambda: load_case("512^2 load, clean line (baseline)"),
        ),
    ]
    noisy: list[tuple[str, float, float, float, int]] = [
        (f"512^2 load, flip 1e-5, seed {seed}", 1e-5, 0.0, 0.0, seed) for seed in seeds
    ]
    noisy += [
        ("512^2 load, flip 1e-4", 1e-4, 0.0, 0.0, 1),
        ("512^2 load, flip 1e-3", 1e-3, 0.0, 0.0, 1),
        ("512^2 load, drop 1e-4", 0.0, 1e-4, 0.0, 1),
        ("512^2 load, dup 1e-4", 0.0, 0.0, 1e-4, 1),
        ("512^2 load, flip+drop+dup 1e-4", 1e-4, 1e-4, 1e-4, 1),
    ]
    for name, flip, drop, dup, seed in noisy:
        rows.append(
            (name, functools.partial(load_case, name, flip=flip, drop=drop, dup=dup, seed=seed))
        )
    rows.append(
        (
            "512^2 read bank + frame, flip+drop+dup 1e-4",
            lambda: load_case(
                "512^2 read bank + frame, flip+drop+dup 1e-4",
                flip=1e-4,
                drop=1e-4,
                dup=1e-4,
                reads=True,
            ),
        )
    )
    big = (2048, 2048) if quick else (4096, 4096)
    name = f"{big[0]}^2 load (extended), flip 1e-5"
    rows.append((name, lambda: load_case(name, flip=1e-5, profile="extended", size=big)))
    rows += [
        ("second host", second_host_case),
        ("reset between updates", reset_between_updates_case),
        ("two stations", two_stations_case),
        ("restart", restart_case),
        ("same seq", same_seq_case),
        ("read-frame burst", lambda: read_frame_burst_case(32768 if quick else 262144)),
        ("faithful flood", lambda: faithful_flood_case(3.0 if quick else 20.0)),
    ]
    return rows


def run_fault_matrix(
    quick: bool = False,
    only: str | None = None,
    progress: Callable[[FaultCase], None] | None = None,
) -> dict[str, Any]:
    """Run the matrix (rows whose name contains ``only``); the report ``--json`` writes."""
    out: list[FaultCase] = []
    for name, run in cases(quick):
        if only and only not in name:
            continue
        try:
            case = run()
        except StationError as exc:  # a case that could not even be set up
            case = FaultCase(name, note=f"{type(exc).__name__}: {exc}")
        out.append(case)
        if progress is not None:
            progress(case)
    return {
        "cases": [case.to_json() for case in out],
        "quick": quick,
        "targets": TARGETS,
        "environment": environment(),
    }


def format_rows(report: dict[str, Any]) -> str:
    header = (
        "case",
        "done",
        "s",
        "MB/s",
        "retries",
        "chunk min",
        "bad bytes",
        "exec/pass",
        "RSS MB",
    )
    rows = [
        (
            r["name"],
            r["completed"],
            r["seconds"],
            r["MBps"],
            r["retries"],
            r["chunk_min"],
            r["corrupted_accepted"],
            r["executions_per_pass"],
            r["device_peak_rss_MB"],
        )
        for r in report["cases"]
    ]
    notes = [f"  {r['name']}: {r['note']}" for r in report["cases"] if r["note"]]
    return "\n".join([table(header, rows, title="fault matrix"), *notes])


def _main(args: argparse.Namespace) -> int:
    def show(case: FaultCase) -> None:
        print(
            f"{case.name}: {'ok' if case.completed else 'NOT completed'}"
            f"{'' if case.seconds is None else f' in {case.seconds:.2f} s'}",
            flush=True,
        )

    report = run_fault_matrix(args.quick, args.only, show)
    write_json(report, args.json)
    print(format_rows(report))
    return 0


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``faults`` to the ``station bench`` subcommands."""
    p = bench_subparsers.add_parser(
        "faults",
        help="the link's fault matrix: noisy lines, other hosts, restarts, device bounds",
        description=(
            "Run issue 8's fault matrix against real device and noisy-line programs and "
            "report per case: completed, seconds, MB/s, retries, smallest chunk, corrupted "
            "bytes accepted, executions per pass and the device's peak RSS."
        ),
    )
    p.add_argument(
        "--quick", action="store_true", help="one seed, 2048^2 instead of 4096^2, shorter floods"
    )
    p.add_argument("--only", metavar="TEXT", help="only the cases whose name contains TEXT")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)
