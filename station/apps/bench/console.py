"""``station bench console``: the operator console's speed, offscreen (issue 9's figures).

- ``paint_fps``: a new frame published into a video segment -> read by the monitor (the
  seqlock copy) -> painted, at 512^2 and 1024^2, with the copy alone as the same-run
  baseline (``copy_fps``).  The segment is written here with ``protocol.video_layout``'s
  seqlock rules, as the device writes it, so only the monitor is timed.
- ``input_to_photon_ms``: a trackball packet written on a pty (the Microsoft 3-byte
  format of ``protocol.trackball``) -> ``TrackballReader`` -> operator model -> device ->
  video output -> the first new picture painted; fast and faithful device timing (the
  latter also in video frames); one isolated move every ``REST_S``.
- ``heartbeat_max_gap_ms``: the longest gap of a 1 ms GUI timer while a worker loads a
  4096^2 bank on the extended profile, and while the device is stopped (SIGSTOP) for 2 s
  with an aspect change pending (``change_call_ms``: how long that call took).
- ``coalescing``: packets at 200/s for 5 s: packets written, events decoded, aspects
  requested, updates sent, the model's largest queue depth (latest wins: at most 1).

Qt is imported inside the functions: ``station --help`` never loads it.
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
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from protocol import video_layout as layout
from protocol.trackball import MouseEvent, MouseProtocol, encode
from station.apps.bench.harness import environment, median, percentile, table, write_json
from station.aspect import Aspect
from station.transport.connect import DeviceConnection, connect

if TYPE_CHECKING:
    from station.console.probes import Heartbeat
    from station.console.window import ConsoleWindow
    from station.operator.model import OperatorModel

__all__ = ["add_parser", "run_console_bench", "TARGETS"]

TARGETS = {
    "paint_fps_1024_min": 200.0,
    "input_to_photon_fast_median_ms_max": 15.0,
    "input_to_photon_faithful_median_frames_max": 2.0,
    "heartbeat_max_gap_ms_max": 25.0,
    "max_queue_depth_max": 1,
}
_SCENE = "sample:jacksboro"
#: Rest between two latency samples: each is one isolated move, and the error view the
#: model computes once an aspect settles (0.15 s) is done before the next one.
REST_S = 0.4
IDLE_S = 3.0  #: the heartbeat's baseline: this long with nothing to do (scheduler noise)
_ASPECT = Aspect(sun_azimuth=135.0, sun_elevation=35.0)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "console",
        help="console paint rate, input-to-photon latency, GUI heartbeat, coalescing",
        description="Measure the operator console offscreen (QT_QPA_PLATFORM=offscreen).",
    )
    p.add_argument("--quick", action="store_true", help="fewer samples (about a minute)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)


# ---------------------------------------------------------------------- helpers


class _SegmentWriter:
    """A video segment written by the seqlock rules of ``protocol.video_layout``."""

    def __init__(self, size: int) -> None:
        from multiprocessing import shared_memory

        self.capacity = layout.frame_size(size, size)
        self.name = f"{layout.NAME_PREFIX}{os.getpid()}_bench{size}"
        self.shm = shared_memory.SharedMemory(
            name=self.name, create=True, size=layout.segment_size(self.capacity)
        )
        buf = self._buf()
        layout.write_preamble(buf)
        layout.write_sequence(buf, 0)
        self.seq = 0
        self.slot = 1
        self.publishes = 0
        self.size = size

    def _buf(self) -> memoryview:
        buf = self.shm.buf
        assert buf is not None
        return buf

    def publish(self, frame: int, rgbx: np.ndarray) -> None:
        buf = self._buf()
        slot = 1 - self.slot
        start = layout.slot_offset(slot, self.capacity)
        np.frombuffer(buf, np.uint8, rgbx.size, start)[:] = rgbx.reshape(-1)
        self.seq += 1
        layout.write_sequence(buf, self.seq)
        self.publishes += 1
        layout.write_header(
            buf, (frame, self.size, self.size, layout.CHANNELS, slot, self.capacity,
                  self.publishes)
        )  # fmt: skip
        self.seq += 1
        layout.write_sequence(buf, self.seq)
        self.slot = slot

    def close(self) -> None:
        self.shm.close()
        self.shm.unlink()


def _heartbeat() -> Heartbeat:
    from station.console.probes import Heartbeat

    return Heartbeat()


def _spin(predicate: Callable[[], bool], timeout: float) -> bool:
    """Run the event loop (as ``exec`` would) until ``predicate`` or ``timeout``."""
    from station.console.probes import spin

    return spin(predicate, timeout)


@contextmanager
def _console(
    timing: str = "fast", profile: str = "gmr270"
) -> Iterator[tuple[DeviceConnection, OperatorModel, ConsoleWindow]]:
    from station.console.window import ConsoleWindow
    from station.operator.model import OperatorModel
    from station.scene.bundle import load_scene

    scene = load_scene(_SCENE)
    with connect(None, profile=profile, timing=timing) as device:
        model = OperatorModel(device, scene, _ASPECT)
        window = ConsoleWindow(model, device.video)
        try:
            window.resize(1400, 900)
            window.show()
            if not _spin(lambda: model.wait_idle(0.0) and window.last_update is not None, 60):
                raise RuntimeError("the console never showed its first aspect")
            yield device, model, window
        finally:
            model.close()
            window.release()
            window.close()
            window.deleteLater()


@contextmanager
def _pty_trackball(window: ConsoleWindow) -> Iterator[tuple[int, Any]]:
    """A pty whose far end a ``TrackballReader`` reads (Microsoft protocol)."""
    from station.transport.trackball import TrackballReader

    master, slave = os.openpty()
    try:
        reader = TrackballReader.open(
            os.ttyname(slave), MouseProtocol.MICROSOFT, on_event=window.trackball
        )
        try:
            yield master, reader
        finally:
            reader.close()
    finally:
        os.close(slave)
        os.close(master)


# ---------------------------------------------------------------------- cases


def paint_fps(size: int, frames: int, rounds: int) -> dict[str, float]:
    """Frames per second from a new frame in shared memory to painted (and copy alone)."""
    from station.console.monitor import Monitor
    from station.transport.video import VideoReader

    writer = _SegmentWriter(size)
    try:
        rng = np.random.default_rng(size)
        pics = [rng.integers(0, 256, (size, size, 4), dtype=np.uint8) for _ in range(2)]
        for p in pics:
            p[..., 3] = 0
        reader = VideoReader(writer.name)
        copy_reader = VideoReader(writer.name)
        monitor = Monitor(reader, threaded=False)
        monitor.resize(size, size)
        monitor.show()
        _spin(lambda: False, 0.2)
        count = [0]

        def painted() -> float:
            t0 = time.perf_counter()
            for _ in range(frames):
                count[0] += 1
                writer.publish(count[0], pics[count[0] % 2])
                if not monitor.poll():
                    raise RuntimeError("the monitor missed a frame")
                monitor.repaint()
                if monitor.painted_frame != count[0]:
                    raise RuntimeError("the monitor did not paint the frame")
            return frames / (time.perf_counter() - t0)

        def copied() -> float:
            t0 = time.perf_counter()
            for _ in range(frames):
                count[0] += 1
                writer.publish(count[0], pics[count[0] % 2])
                if copy_reader.read() is None:
                    raise RuntimeError("the reader missed a frame")
            return frames / (time.perf_counter() - t0)

        painted()
        paint, copy = [], []
        for _ in range(rounds):
            paint.append(painted())
            copy.append(copied())
        monitor.stop()
        monitor.close()
        monitor.deleteLater()
        reader.close()
        copy_reader.close()
    finally:
        writer.close()
    return {"paint_fps": median(paint), "copy_fps": median(copy)}


def _longer(items: list[float], n: int) -> bool:
    return len(items) > n


def input_to_photon(timing: str, samples: int) -> dict[str, float]:
    """Trackball packet on the pty -> new picture painted, in ms (and video frames)."""
    with _console(timing) as (device, model, window), _pty_trackball(window) as (master, _):
        painted: list[float] = []
        window.monitor.framePainted.connect(lambda _n: painted.append(time.perf_counter()))
        updates: list[float] = []
        window.bridge.updateApplied.connect(lambda e: updates.append(e.report.update_ms))
        latencies: list[float] = []
        for i in range(samples):
            _spin(lambda: model.wait_idle(0.0), 10)
            _spin(lambda: False, REST_S)  # an isolated move: the error view has run
            before = len(painted)
            dx = 6 if i % 2 == 0 else -6
            t0 = time.perf_counter()
            os.write(master, encode(MouseProtocol.MICROSOFT, MouseEvent(dx, 0, False, False,
                                                                        False)))  # fmt: skip
            if _spin(functools.partial(_longer, painted, before), 5.0):
                latencies.append((painted[before] - t0) * 1e3)
        profile = device.link.profile
        rate = profile.frame_rate if profile is not None else 30.0
    if not latencies:
        raise RuntimeError(f"no picture followed a trackball packet ({timing} timing)")
    med = median(latencies)
    return {
        "median": med,
        "p99": percentile(latencies, 99),
        "median_frames": med * rate / 1e3,
        "model_update_ms_median": median(updates) if updates else float("nan"),
        "samples": float(len(latencies)),
    }


def _load_bank(
    device: DeviceConnection, data: np.ndarray, done: threading.Event, failed: list[BaseException]
) -> None:
    try:
        device.link.load_bank(0, data)
    except BaseException as exc:  # reported on the GUI thread
        failed.append(exc)
    finally:
        done.set()


def heartbeat_bank_load(repeats: int) -> dict[str, float]:
    """Longest 1 ms timer gap while a worker loads a 4096^2 bank (extended profile)."""
    from station.console.monitor import Monitor
    from station.transport.video import VideoReader

    with connect(None, profile="extended") as device:
        assert device.video is not None
        video = VideoReader(device.video.name)
        monitor = Monitor(video)
        monitor.resize(900, 900)
        monitor.show()
        beat = _heartbeat()
        try:
            device.link.reset(4096, 4096)
            _spin(lambda: monitor.painted_frame is not None, 10)
            _spin(lambda: False, 0.3)
            data = np.random.default_rng(4).integers(0, 256, 4096 * 4096, dtype=np.uint8)
            beat.reset()  # the baseline: the same GUI with nothing to do, as long
            end = time.monotonic() + IDLE_S
            _spin(lambda: time.monotonic() > end, IDLE_S + 1)
            idle = beat.max_gap_ms
            gaps, seconds = [], []
            for _ in range(repeats):
                done = threading.Event()
                failed: list[BaseException] = []
                worker = threading.Thread(
                    target=_load_bank, args=(device, data, done, failed), name="bench-bank-load"
                )
                beat.reset()
                t0 = time.perf_counter()
                worker.start()
                _spin(done.is_set, 120)
                seconds.append(time.perf_counter() - t0)
                gaps.append(beat.max_gap_ms)
                worker.join()
                if failed:
                    raise failed[0]
        finally:
            beat.stop()
            monitor.stop()
            monitor.close()
            monitor.deleteLater()
            video.close()
    return {"max_gap_ms": max(gaps), "load_s": median(seconds), "idle_max_gap_ms": idle}


def heartbeat_link_stall(stall_s: float = 2.0) -> dict[str, float]:
    """Longest 1 ms timer gap while the device is stopped with an aspect change pending."""
    with _console() as (device, model, window):
        assert device.process is not None
        beat = _heartbeat()
        pid = device.process.pid
        try:
            os.kill(pid, signal.SIGSTOP)
            try:
                beat.reset()
                t0 = time.perf_counter()
                model.change(sun_azimuth=200.0, sun_elevation=30.0)
                call_ms = (time.perf_counter() - t0) * 1e3
                end = time.monotonic() + stall_s
                _spin(lambda: time.monotonic() > end, stall_s + 1)
                gap = beat.max_gap_ms
            finally:
                os.kill(pid, signal.SIGCONT)
            _spin(lambda: model.wait_idle(0.0), 30)
        finally:
            beat.stop()
    return {"max_gap_ms": gap, "change_call_ms": call_ms}


def coalescing(rate_hz: float, seconds: float) -> dict[str, float]:
    """Trackball packets at ``rate_hz`` for ``seconds``: what was sent, and the queue."""
    with _console() as (_, model, window), _pty_trackball(window) as (master, reader):
        beat = _heartbeat()
        requests0, updates0 = model.requests, model.updates
        written = [0]
        stop = threading.Event()

        def write() -> None:
            period = 1.0 / rate_hz
            start = time.perf_counter()
            n = 0
            while not stop.is_set() and n < rate_hz * seconds:
                dx = 3 if (n // 50) % 2 == 0 else -3
                os.write(master, encode(MouseProtocol.MICROSOFT, MouseEvent(dx, 1 - (n % 3),
                                                                            False, False,
                                                                            False)))  # fmt: skip
                n += 1
                written[0] = n
                delay = start + n * period - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)

        writer = threading.Thread(target=write, name="bench-trackball")
        beat.reset()
        writer.start()
        _spin(lambda: not writer.is_alive(), seconds + 30)
        stop.set()
        writer.join()
        _spin(lambda: reader.events >= written[0], 5)
        _spin(lambda: model.wait_idle(0.0), 30)
        gap = beat.max_gap_ms
        beat.stop()
        return {
            "packets": written[0],
            "events": reader.events,
            "requests": model.requests - requests0,
            "updates": model.updates - updates0,
            "max_queue_depth": model.max_queue_depth,
            "heartbeat_max_gap_ms": gap,
        }


def run_console_bench(quick: bool) -> dict[str, Any]:
    """Every figure of the console benchmark (needs a QApplication; offscreen is fine)."""
    from station.console.app import application

    application()
    frames, rounds = (60, 3) if quick else (200, 7)
    report: dict[str, Any] = {"quick": quick, "environment": environment()}
    paint = {str(n): paint_fps(n, frames, rounds) for n in (512, 1024)}
    report["paint_fps"] = {k: v["paint_fps"] for k, v in paint.items()}
    report["copy_fps"] = {k: v["copy_fps"] for k, v in paint.items()}
    samples = 20 if quick else 60
    report["input_to_photon_ms"] = {
        "fast": input_to_photon("fast", samples),
        "faithful": input_to_photon("faithful", samples),
    }
    bank = heartbeat_bank_load(1 if quick else 3)
    stall = heartbeat_link_stall()
    report["heartbeat_max_gap_ms"] = {"bank_load": bank["max_gap_ms"],
                                      "link_stall": stall["max_gap_ms"],
                                      "idle_baseline": bank["idle_max_gap_ms"]}  # fmt: skip
    report["bank_load_s"] = bank["load_s"]
    report["stall_change_call_ms"] = stall["change_call_ms"]
    report["coalescing"] = coalescing(200.0, 2.0 if quick else 5.0)
    ip = report["input_to_photon_ms"]
    hb = report["heartbeat_max_gap_ms"]
    report["targets"] = {
        **TARGETS,
        "paint_ok": report["paint_fps"]["1024"] >= TARGETS["paint_fps_1024_min"],
        "fast_ok": ip["fast"]["median"] <= TARGETS["input_to_photon_fast_median_ms_max"],
        "faithful_ok": ip["faithful"]["median_frames"]
        <= TARGETS["input_to_photon_faithful_median_frames_max"],
        "heartbeat_ok": max(hb["bank_load"], hb["link_stall"])
        <= TARGETS["heartbeat_max_gap_ms_max"],
        "coalescing_ok": report["coalescing"]["max_queue_depth"] <= TARGETS["max_queue_depth_max"],
    }
    return report


def format_table(report: dict[str, Any]) -> str:
    ip, hb, co, tg = (report[k] for k in ("input_to_photon_ms", "heartbeat_max_gap_ms",
                                          "coalescing", "targets"))  # fmt: skip
    rows: list[list[object]] = [
        ["paint 512^2 (copy alone)", report["paint_fps"]["512"],
         f"frames/s ({report['copy_fps']['512']:.0f})"],
        ["paint 1024^2 (copy alone)", report["paint_fps"]["1024"],
         f"frames/s ({report['copy_fps']['1024']:.0f}); target >= 200: "
         + ("yes" if tg["paint_ok"] else "NO")],
        ["input->photon fast, median / p99", ip["fast"]["median"],
         f"/ {ip['fast']['p99']:.1f} ms; target <= 15: " + ("yes" if tg["fast_ok"] else "NO")
         + f" (of it the model's update {ip['fast']['model_update_ms_median']:.1f} ms)"],
        ["input->photon faithful, median / p99", ip["faithful"]["median"],
         f"/ {ip['faithful']['p99']:.1f} ms = {ip['faithful']['median_frames']:.2f} frames; "
         "target <= 2: " + ("yes" if tg["faithful_ok"] else "NO")],
        ["heartbeat gap, idle (baseline)", hb["idle_baseline"], "ms"],
        ["heartbeat gap, 4096^2 bank load", hb["bank_load"], "ms"],
        ["heartbeat gap, 2 s link stall", hb["link_stall"],
         "ms; target <= 25: " + ("yes" if tg["heartbeat_ok"] else "NO")],
        ["coalescing: packets / updates", co["packets"],
         f"/ {co['updates']}; max queue depth {co['max_queue_depth']}"],
    ]  # fmt: skip
    return table(["console", "", ""], rows, align="lrl")


def _main(args: argparse.Namespace) -> int:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    report = run_console_bench(bool(args.quick))
    write_json(report, args.json)
    print(format_table(report))
    return 0
