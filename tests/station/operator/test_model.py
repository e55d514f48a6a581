"""The operator model without Qt, on an in-process device: coalescing, scenes, errors,
recording, threads."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from protocol import commands as c
from station.aspect import Aspect
from station.compiler.metrics import error_stats
from station.controller import reference_for
from station.operator.events import (
    AspectRequested,
    ErrorComputed,
    LinkState,
    OperatorEvent,
    ReplayFinished,
    SceneFailed,
    SceneLoaded,
    SceneProgress,
    UpdateApplied,
    UpdateFailed,
)
from station.operator.mapping import Mode
from station.operator.model import OperatorError, OperatorModel
from station.physics.tone import ToneCurve
from station.scene.bundle import SceneBundle, build_scene
from station.sessions import Session, run_text
from station.transport.connect import DeviceConnection

from ..device_link import DeviceLink

START = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


@dataclass(frozen=True)
class Packet:
    dx: int = 0
    dy: int = 0
    left: bool = False
    middle: bool = False
    right: bool = False


@pytest.fixture(scope="module")
def bundle_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "small.npz"
    build_scene("synthetic:64x48:1").save(path)
    return path


@pytest.fixture
def scene(bundle_path: Path) -> SceneBundle:
    return SceneBundle.load(bundle_path)


class Events:
    """Every event published, with a way to wait for one kind."""

    def __init__(self) -> None:
        self.items: list[OperatorEvent] = []
        self._cond = threading.Condition()

    def __call__(self, event: OperatorEvent) -> None:
        with self._cond:
            self.items.append(event)
            self._cond.notify_all()

    def of(self, kind: type) -> list[OperatorEvent]:
        with self._cond:
            return [e for e in self.items if isinstance(e, kind)]

    def wait(self, kind: type, count: int = 1, timeout: float = 20.0) -> list[OperatorEvent]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while len([e for e in self.items if isinstance(e, kind)]) < count:
                left = deadline - time.monotonic()
                assert left > 0, f"no {kind.__name__} in {self.items!r}"
                self._cond.wait(left)
        return self.of(kind)


@pytest.fixture
def device() -> Iterator[DeviceLink]:
    link = DeviceLink()
    yield link
    link.close()


@pytest.fixture
def model(
    device: DeviceLink, scene: SceneBundle, bundle_path: Path
) -> Iterator[tuple[OperatorModel, Events]]:
    events = Events()
    m = OperatorModel(
        DeviceConnection(device), scene, START, scene_name=str(bundle_path), settle_s=0.05
    )
    m.subscribe(events)
    assert m.wait_idle()
    yield m, events
    m.close()


def test_the_first_aspect_is_shown_and_settles_into_an_error_view(
    model: tuple[OperatorModel, Events], device: DeviceLink
) -> None:
    m, events = model
    assert m.applied == START
    err = events.wait(ErrorComputed)[-1]
    assert isinstance(err, ErrorComputed)
    assert err.heatmap.shape == (48, 64) and err.heatmap.dtype == np.float32
    assert err.stats.max == pytest.approx(float(err.heatmap.max()), abs=1e-3)
    reference = reference_for(m.scene, START, ToneCurve())
    shown = device.device.frame()[:48, :64].astype(np.float64)
    assert err.stats == error_stats(shown, reference)  # the displayed frame, this aspect
    np.testing.assert_allclose(err.heatmap, np.abs(shown - reference).max(axis=2), atol=1e-4)
    assert not err.heatmap.flags.writeable


def test_the_error_view_reads_no_frame_back(
    model: tuple[OperatorModel, Events], device: DeviceLink
) -> None:
    m, events = model
    events.wait(ErrorComputed)
    m.change(sun_azimuth=200.0)
    events.wait(ErrorComputed, count=2)
    assert m.applied is not None and m.applied.sun_azimuth == pytest.approx(200.0)
    sent = [type(cmd) for cmd in device.commands]
    assert c.ReadFrame not in sent and c.Status in sent  # the CRC check, not a read-back
    assert "READ_FRAME" not in {e.opcode for e in m.protocol_log()}
    err = events.of(ErrorComputed)[-1]
    assert isinstance(err, ErrorComputed) and err.aspect == m.applied
    reference = reference_for(m.scene, m.applied, ToneCurve())
    shown = device.device.frame()[:48, :64].astype(np.float64)
    assert err.stats == error_stats(shown, reference)  # still the displayed frame


def test_mouse_packets_move_the_desired_aspect_and_the_device(
    model: tuple[OperatorModel, Events], device: DeviceLink
) -> None:
    m, events = model
    before = device.device.frame().tobytes()
    m.on_mouse(Packet(dx=40, dy=-20))
    assert events.of(AspectRequested)  # published at once
    assert m.wait_idle()
    az, el = m.aspect.sun()
    assert az == pytest.approx(315.0 + 40 * m.mapping.azimuth_deg)
    assert el == pytest.approx(45.0 - 20 * m.mapping.elevation_deg)
    assert m.applied == m.aspect
    assert device.device.frame().tobytes() != before
    m.on_mouse(Packet(right=True))
    assert m.mode is Mode.DATETIME
    m.on_key("c")
    assert m.wait_idle() and m.applied is not None and m.applied.monochrome
    with pytest.raises(OperatorError, match="cannot change the aspect"):
        m.change(visibility_km=-1.0)


def test_a_slow_applier_coalesces_to_the_latest_aspect(
    model: tuple[OperatorModel, Events],
) -> None:
    m, events = model
    gate, held = threading.Event(), threading.Event()

    def slow(event: OperatorEvent) -> None:  # the applier is stuck until the gate opens
        if isinstance(event, UpdateApplied) and not gate.is_set():
            held.set()
            gate.wait(20.0)

    m.subscribe(slow)
    updates0, requests0 = m.updates, m.requests
    m.change(sun_azimuth=0.0, sun_elevation=30.0)
    assert held.wait(20.0)  # the first update is out; its applier is busy
    depths = []
    for i in range(1, 100):
        m.change(sun_azimuth=float(i), sun_elevation=30.0)
        depths.append(m.queue_depth)
    last = m.aspect
    gate.set()
    assert m.wait_idle()
    assert m.requests - requests0 == 100
    assert m.updates - updates0 == 2  # the first, then only the latest
    assert m.applied == last == Aspect(sun_azimuth=99.0, sun_elevation=30.0)
    assert max(depths) == 1 and m.max_queue_depth == 1
    applied = [e for e in events.of(UpdateApplied) if isinstance(e, UpdateApplied)]
    assert [e.aspect for e in applied[-2:]] == [Aspect(sun_azimuth=0.0, sun_elevation=30.0), last]
    state = m.link_state()
    assert isinstance(state, LinkState) and state.queue_depth == 0
    assert state.bytes_sent > 0 and state.updates == m.updates


def test_a_failing_scene_keeps_the_previous_one(
    model: tuple[OperatorModel, Events], device: DeviceLink, tmp_path: Path
) -> None:
    m, events = model
    shown = device.device.frame().tobytes()
    name = m.scene_name
    m.open_scene(tmp_path / "missing.npz")
    (failed,) = events.wait(SceneFailed)
    assert isinstance(failed, SceneFailed) and "\n" not in failed.message and failed.message
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a bundle")
    m.open_scene(bad)
    events.wait(SceneFailed, 2)
    m.open_scene("synthetic:banana")
    events.wait(SceneFailed, 3)
    assert m.wait_idle()
    assert m.scene_name == name
    assert device.device.frame().tobytes() == shown
    m.change(sun_azimuth=10.0, sun_elevation=20.0)  # the old scene still works
    assert m.wait_idle() and m.applied == m.aspect
    assert not events.of(SceneLoaded)


def test_a_new_scene_is_built_in_the_worker_and_shown(
    model: tuple[OperatorModel, Events], device: DeviceLink
) -> None:
    m, events = model
    before = device.device.frame().tobytes()
    m.open_scene("synthetic:32x24:2")
    events.wait(SceneLoaded)
    progress = [e for e in events.of(SceneProgress) if isinstance(e, SceneProgress)]
    assert [p.fraction for p in progress] == [0.0, 0.5, 1.0]
    assert m.wait_idle()
    assert m.scene.shape == (24, 32)
    assert device.device.frame().tobytes() != before
    assert m.applied == m.aspect


def test_a_link_error_is_an_update_failed_and_the_applier_goes_on(
    model: tuple[OperatorModel, Events], device: DeviceLink
) -> None:
    m, events = model
    device.port.close()  # the cable is pulled
    m.change(sun_azimuth=200.0, sun_elevation=10.0)
    (failed,) = events.wait(UpdateFailed)
    assert isinstance(failed, UpdateFailed) and failed.message and "\n" not in failed.message
    assert m.applied == START
    m.reconnect()  # a new port to the same device; the picture comes back
    assert m.wait_idle()
    assert m.applied == m.aspect  # the update that failed is made after the reconnect
    assert m.link_state().connected


def test_recording_replays_to_the_same_frame_crcs(
    model: tuple[OperatorModel, Events], tmp_path: Path
) -> None:
    m, _ = model
    script = tmp_path / "rec.script"
    m.start_recording(script)
    assert m.recording
    m.on_mouse(Packet(dx=30, dy=12))
    assert m.wait_idle()
    m.on_mouse(Packet(dy=-40, left=True))  # haze
    assert m.wait_idle()
    m.on_mouse(Packet(right=True))  # date and time
    assert m.wait_idle()
    m.on_mouse(Packet(dx=25, dy=40))
    assert m.wait_idle()
    m.change(albedo="constant", colour=(0.8, 0.6, 0.4), method="multipass")
    assert m.wait_idle()
    assert m.stop_recording() == script
    text = script.read_text()
    assert text.count("expect frame crc=") == 5 and text.count("\napply") == 5
    assert "scene " in text and "haze " in text and "time " in text and "place " in text
    fresh = DeviceLink()
    try:
        session = Session(fresh, input_dir=tmp_path)
        result = run_text(text, session, out=None)  # stops at the first CRC that differs
        assert result is not None
        assert session.station.aspect == m.applied
    finally:
        fresh.close()


def test_replay_drives_the_device_and_the_model_goes_on_from_it(
    model: tuple[OperatorModel, Events], bundle_path: Path, tmp_path: Path, device: DeviceLink
) -> None:
    m, events = model
    script = tmp_path / "play.script"
    script.write_text(f"scene {bundle_path}\nsun 90 20\nhaze 5\napply\n")
    m.replay(script)
    events.wait(ReplayFinished)
    assert m.wait_idle()
    assert m.aspect.sun() == (90.0, 20.0) and m.aspect.visibility_km == 5.0
    assert m.applied == m.aspect
    bad = tmp_path / "bad.script"
    bad.write_text("frobnicate\n")
    m.replay(bad)
    (failed,) = events.wait(UpdateFailed)
    assert isinstance(failed, UpdateFailed) and "line 1" in failed.message


def test_close_joins_every_thread(device: DeviceLink, scene: SceneBundle) -> None:
    before = set(threading.enumerate())
    m = OperatorModel(DeviceConnection(device), scene, START)
    m.change(sun_azimuth=1.0, sun_elevation=2.0)
    m.open_scene("synthetic:16x12:1")
    m.close()
    m.close()
    assert not [t for t in set(threading.enumerate()) - before if t.is_alive()]
    with pytest.raises(OperatorError, match="closed"):
        m.reconnect()


def test_set_aspect_chooses_the_trackball_mode_from_how_the_sun_is_given(
    model: tuple[OperatorModel, Events],
) -> None:
    m, _ = model
    when = datetime(2026, 3, 21, 9, 0, tzinfo=UTC)
    m.set_aspect(Aspect(time=when, lat=46.9, lon=7.4))
    assert m.mode is Mode.DATETIME and m.state.when == when and m.state.place == (46.9, 7.4)
    m.on_mouse(Packet(dx=30))  # DATETIME: x is the time of day
    assert m.aspect.time == when + timedelta(minutes=30 * m.mapping.time_minutes)
    m.change(sun_azimuth=180.0, sun_elevation=40.0)
    assert m.state.mode is Mode.SUN and m.aspect.time is None
    assert m.wait_idle() and m.applied == m.aspect
