"""The operator's model: the desired aspect, and the threads that put it on the device.

Nothing here blocks its caller. ``set_aspect``, ``change``, ``on_mouse`` and ``on_key``
only store the desired aspect and wake the *applier*, one thread that owns the link's
``Station``: it shows the latest desired aspect, so a trackball faster than the link never
grows a queue (at most one aspect waits; the ones in between are dropped, as an operator
expects). Scene changes, replays and reconnects are jobs for the same thread, so only one
thread ever drives the station's mirror of the device.

Two more workers keep slow work away from the applier: the *scene worker* builds or loads
a scene (the bundle has no progress hook, so it reports the start and the end), and the
*error worker*, once an aspect has settled (no request for ``settle_s``), compares the frame
the station programmed (verified by CRC against the device's STATUS, never read back) with
the float64 reference for the error view.

Subscribers get frozen events (``events``) from these threads; a GUI queues them to its own.
A recording is a session script (``station/sessions/FORMAT.md``): each update the applier
made is written as its aspect lines, ``apply`` and the device's frame CRC, so ``station
run`` replays it to the same frames.
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from station.aspect import Aspect
from station.compiler.metrics import error_stats
from station.controller import Station, UpdateReport
from station.errors import ScriptError, StationError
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
from station.operator.mapping import Mode, MouseLike, OperatorState, TrackballMapping
from station.operator.place import scene_place
from station.physics.tone import ToneCurve
from station.scene.bundle import SceneBundle, build_scene, load_scene
from station.sessions.api import Session
from station.sessions.runner import load_script, run_text
from station.sessions.writer import format_step
from station.transport.connect import DeviceConnection
from station.transport.stats import LogEntry

__all__ = ["OperatorModel", "OperatorError", "SETTLE_S"]

#: An aspect has settled when no new one was asked for this long (s).
SETTLE_S = 0.15
_STATUS_WAIT_S = 5.0
_JOIN_S = 10.0
_RTT_SHOWN = 128  # round trips in a LinkState (a strip chart's width)

Callback = Callable[[OperatorEvent], None]
_Job = Callable[[], None]


class OperatorError(StationError, ValueError):
    """A request the model cannot take (an invalid aspect field, no recording running)."""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    head = text[0] if text else ""
    return f"{type(exc).__name__}: {head}" if not isinstance(exc, StationError) else head


@dataclass
class _Recording:
    """A session script being written: the lines so far and the aspect they end with."""

    path: Path
    lines: list[str]
    last: Aspect | None = None  #: the aspect the script's pending fields describe
    fresh: bool = True  #: the next update must start from a reset (as a replay does)


class OperatorModel:
    """The operator's state and the threads that show it (see the module docstring).

    Parameters
    ----------
    connection : DeviceConnection
        The open device; the model does not close it.
    scene : SceneBundle
        The scene shown first.
    aspect : Aspect
        The aspect shown first (the applier sends it at once).
    mapping : TrackballMapping, optional
        The trackball's gains.
    tone : ToneCurve, optional
    scene_name : str, optional
        How ``scene`` is opened again (``sample:NAME`` or a bundle path): a recording names
        it; without one a recording saves the bundle beside the script.
    settle_s : float
        How long the aspect must stay unchanged before the error view is computed.
    place : (lat, lon), optional
        Where the date-time mode puts the observer (default: the aspect's, else the scene's
        centre when its DEM is geographic, else a fixed one; a new scene moves it there).
    """

    def __init__(
        self,
        connection: DeviceConnection,
        scene: SceneBundle,
        aspect: Aspect,
        *,
        mapping: TrackballMapping | None = None,
        tone: ToneCurve | None = None,
        scene_name: str | None = None,
        settle_s: float = SETTLE_S,
        place: tuple[float, float] | None = None,
    ) -> None:
        self.connection = connection
        self.mapping = mapping or TrackballMapping()
        self.tone = tone or ToneCurve()
        self.settle_s = float(settle_s)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._subscribers: list[Callback] = []
        self._state = OperatorState.of(aspect, place or scene_place(scene))
        self._pending = True  # the first aspect goes to the device at once
        self._jobs: list[_Job] = []
        self._closing = False
        self._requests = 0
        self._updates = 0
        self._max_depth = 0
        self._last_request = time.monotonic()
        self._applied: Aspect | None = None
        self._started = 0  # applies begun (the error worker drops a frame read during one)
        self._settle: tuple[int, Station, Aspect] | None = None
        self._scene_name = scene_name or _scene_label(scene)
        self._scene_spec = scene_name
        self._recording: _Recording | None = None
        self._busy = 0  # jobs and builds under way (wait_idle)
        self._applying = False  # the applier is in an update or a job
        self._station = Station(connection.link, scene, tone=self.tone, video=connection.video)
        self._scenes: queue.Queue[
            tuple[str | os.PathLike[str] | SceneBundle, dict[str, object]] | None
        ] = queue.Queue()
        self._threads = [
            threading.Thread(target=self._apply_loop, name="operator-applier", daemon=True),
            threading.Thread(target=self._error_loop, name="operator-error", daemon=True),
            threading.Thread(target=self._scene_loop, name="operator-scene", daemon=True),
        ]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ state

    @property
    def aspect(self) -> Aspect:
        """The desired aspect (what the device shows, or will show next)."""
        with self._lock:
            return self._state.aspect

    @property
    def state(self) -> OperatorState:
        with self._lock:
            return self._state

    @property
    def mode(self) -> Mode:
        return self.state.mode

    @property
    def applied(self) -> Aspect | None:
        """The aspect the device shows (the last update that succeeded)."""
        with self._lock:
            return self._applied

    @property
    def scene(self) -> SceneBundle:
        with self._lock:
            return self._station.scene

    @property
    def scene_name(self) -> str:
        with self._lock:
            return self._scene_name

    @property
    def queue_depth(self) -> int:
        """Aspects waiting for the applier: 0 or 1 (the latest wins)."""
        with self._lock:
            return int(self._pending)

    @property
    def max_queue_depth(self) -> int:
        with self._lock:
            return self._max_depth

    @property
    def requests(self) -> int:
        """Aspects asked for so far."""
        with self._lock:
            return self._requests

    @property
    def updates(self) -> int:
        """Updates the applier made so far (at most ``requests`` + scene changes)."""
        with self._lock:
            return self._updates

    @property
    def recording(self) -> bool:
        with self._lock:
            return self._recording is not None

    # ------------------------------------------------------------------ subscribers

    def subscribe(self, callback: Callback) -> Callable[[], None]:
        """Call ``callback(event)`` for every event (from the model's threads); returns a
        function that unsubscribes it."""
        with self._lock:
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)

        return unsubscribe

    def _publish(self, event: OperatorEvent) -> None:
        with self._lock:
            subscribers = list(self._subscribers)
        for callback in subscribers:
            try:
                callback(event)
            except Exception:  # noqa: BLE001 - a broken view must not stop the model
                pass

    # ------------------------------------------------------------------ requests

    def set_aspect(self, aspect: Aspect) -> None:
        """Ask for ``aspect`` (returns at once; the applier shows the latest one).

        A sun given by time and place puts the trackball in DATETIME mode, a direct sun in
        SUN mode. ``AspectRequested`` is published in the caller's thread.
        """
        with self._lock:
            state = self._state
            if aspect.time is not None and aspect.lat is not None and aspect.lon is not None:
                state = replace(
                    state,
                    aspect=aspect,
                    mode=Mode.DATETIME,
                    when=aspect.time,
                    place=(aspect.lat, aspect.lon),
                )
            else:
                state = replace(state, aspect=aspect, mode=Mode.SUN)
            self._request(state)
        self._publish(AspectRequested(aspect))

    def change(self, **fields: object) -> None:
        """Ask for the desired aspect with some fields changed (``Aspect.with_``)."""
        try:
            aspect = self.aspect.with_(**fields)
        except (TypeError, ValueError) as exc:
            raise OperatorError(f"cannot change the aspect: {exc}") from None
        self.set_aspect(aspect)

    def on_mouse(self, event: MouseLike) -> None:
        """A trackball packet (``protocol.trackball.MouseEvent``; from any thread)."""
        self._map(lambda s: self.mapping.mouse(s, event))

    def on_key(self, name: str) -> None:
        """A key press (``mapping.KEYS``); an unknown key raises ``UnknownKeyError``."""
        self._map(lambda s: self.mapping.key(s, name))

    def _map(self, fn: Callable[[OperatorState], OperatorState]) -> None:
        with self._lock:
            old = self._state
            new = fn(old)
            if new.aspect == old.aspect:
                self._state = new  # buttons and mode only
                return
            self._request(new)
        self._publish(AspectRequested(new.aspect))

    def _request(self, state: OperatorState) -> None:
        """Store the desired state and wake the applier (the lock is held)."""
        self._state = state
        self._requests += 1
        self._pending = True  # one flag, not a queue: the depth cannot pass 1
        self._max_depth = max(self._max_depth, int(self._pending))
        self._last_request = time.monotonic()
        self._wake.notify_all()

    # ------------------------------------------------------------------ jobs

    def _submit(self, job: _Job) -> None:
        with self._lock:
            if self._closing:
                raise OperatorError("the operator model is closed")
            self._jobs.append(job)
            self._busy += 1
            self._wake.notify_all()

    def open_scene(
        self, source: str | os.PathLike[str] | SceneBundle, **build_options: object
    ) -> None:
        """Open a scene in the scene worker: ``sample:NAME`` or a bundle (``.npz``) is
        loaded, anything else is built (``build_scene(source, **build_options)``).

        Progress comes as ``SceneProgress``; then ``SceneLoaded`` once the device shows
        it, or ``SceneFailed`` (one line) with the previous scene still shown.
        """
        with self._lock:
            if self._closing:
                raise OperatorError("the operator model is closed")
            self._busy += 1
        self._scenes.put((source, dict(build_options)))

    def reconnect(self) -> None:
        """Reconnect the link to the same port and restore the picture (applier thread)."""
        self._submit(self._do_reconnect)

    def replay(self, path: str | os.PathLike[str]) -> None:
        """Run a session script on the device (applier thread); the model then goes on from
        the aspect the script left (``ReplayFinished``, or ``UpdateFailed``)."""
        where = os.fspath(path)
        self._submit(lambda: self._do_replay(where))

    def link_state(self) -> LinkState:
        """A snapshot of the link's counters and of the model's coalescing."""
        link = self.connection.link
        stats = link.stats
        for _ in range(5):
            try:
                rtt = tuple(float(r) * 1e3 for r in list(stats.rtt)[-_RTT_SHOWN:])
                break
            except RuntimeError:  # the reader appended while we copied
                continue
        else:
            rtt = ()
        median = sorted(rtt)[len(rtt) // 2] if rtt else None
        with self._lock:
            requests, updates = self._requests, self._updates
            depth, max_depth = int(self._pending), self._max_depth
        return LinkState(
            port=link.url,
            connected=not link.closed,
            session=link.session,
            bytes_sent=stats.bytes_sent,
            bytes_received=stats.bytes_received,
            frames_sent=stats.frames_sent,
            frames_received=stats.frames_received,
            retries=stats.retries,
            errors=stats.errors,
            timeouts=stats.timeouts,
            rtt_ms=rtt,
            rtt_median_ms=median,
            requests=requests,
            updates=updates,
            queue_depth=depth,
            max_queue_depth=max_depth,
        )

    def protocol_log(self) -> list[LogEntry]:
        """The link's last frames each way, oldest first (a snapshot: never waits on the link)."""
        return self.connection.link.protocol_log()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until the device shows the desired aspect and no job or build is left
        (for tests and the screenshot; never call it from a subscriber)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._pending or self._jobs or self._busy or self._applying:
                left = deadline - time.monotonic()
                if left <= 0 or self._closing:
                    return False
                self._wake.wait(min(left, 0.05))
            return True

    # ------------------------------------------------------------------ recording

    def start_recording(self, path: str | os.PathLike[str]) -> None:
        """Record from now on, as a session script written to ``path`` by
        ``stop_recording``; the current aspect is sent again from a reset, as a replay
        starts."""
        target = Path(path)
        with self._lock:
            if self._closing:
                raise OperatorError("the operator model is closed")
            profile = self.connection.link.profile
            head = f"# operator session ({profile.name if profile else 'unknown'} profile)"
            self._recording = _Recording(target, [head])
            self._pending = True
            self._wake.notify_all()

    def stop_recording(self) -> Path | None:
        """Stop recording and write the script (atomically); ``None`` if none was running."""
        with self._lock:
            rec, self._recording = self._recording, None
        if rec is None:
            return None
        rec.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = rec.path.with_name(rec.path.name + ".tmp")
        tmp.write_text("\n".join(rec.lines) + "\n")
        os.replace(tmp, rec.path)
        return rec.path

    # ------------------------------------------------------------------ life cycle

    def close(self) -> None:
        """Stop the workers and join them (idempotent; the connection stays open)."""
        with self._lock:
            self._closing = True
            self._wake.notify_all()
        self._scenes.put(None)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(_JOIN_S)

    def __enter__(self) -> OperatorModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ applier thread

    def _apply_loop(self) -> None:
        while True:
            with self._lock:
                while not (self._closing or self._pending or self._jobs):
                    self._wake.wait()
                if self._closing:
                    return
                if self._jobs:
                    job: _Job | None = self._jobs.pop(0)
                    aspect = None
                else:
                    job = None
                    aspect = self._state.aspect
                    self._pending = False
                self._applying = True
            try:
                if job is not None:
                    self._run_job(job)
                elif aspect is not None:
                    self._apply(aspect)
            finally:
                with self._lock:
                    self._applying = False
                    if job is not None:
                        self._busy -= 1
                    self._wake.notify_all()

    def _run_job(self, job: _Job) -> None:
        try:
            job()
        except Exception as exc:  # noqa: BLE001 - the applier must go on
            self._publish(UpdateFailed(_one_line(exc)))

    def _apply(self, aspect: Aspect) -> None:
        """Show ``aspect`` (applier thread): report, record, schedule the error view."""
        with self._lock:
            station = self._station
            rec = self._recording
            self._started += 1
        try:
            if rec is not None and rec.fresh:
                station.invalidate()  # from a reset, as the replay's fresh station starts
            report = station.apply(aspect)
        except Exception as exc:  # noqa: BLE001 - errors become events, never a dead thread
            self._publish(UpdateFailed(_one_line(exc)))
            return
        crc_line = None
        if rec is not None:
            try:
                crc_line = self._record(rec, station, aspect, report)
            except Exception as exc:  # noqa: BLE001
                self._publish(UpdateFailed(f"recording: {_one_line(exc)}"))
        with self._lock:
            self._applied = aspect
            self._updates += 1
            if rec is not None and self._recording is rec:
                rec.fresh = False
                if crc_line:
                    rec.lines.extend(crc_line)
            self._settle = (self._started, station, aspect)
            self._wake.notify_all()
        self._publish(UpdateApplied(report, report.frame, aspect))
        self._publish(self.link_state())

    def _record(
        self, rec: _Recording, station: Station, aspect: Aspect, report: UpdateReport
    ) -> list[str]:
        """The script lines of an update: scene (when fresh), aspect edits, apply, CRC."""
        lines: list[str] = []
        if rec.fresh:
            lines.append(self._scene_line(station.scene, rec.path))
            rec.last = None
        lines.extend(_aspect_lines(rec.last, aspect))
        lines.append("apply")
        rec.last = aspect
        unsaid = [
            name
            for name, bad in (
                ("monochrome", aspect.monochrome),
                ("shading off", not aspect.shading),
            )
            if bad
        ]
        if unsaid:  # the script format has no command for these: no CRC to check
            lines.append(f"# not in the script format: {', '.join(unsaid)}; frame not checked")
            return lines
        crc = self._settled_crc(report.frame)
        lines.append(format_step("expect_frame", {"crc": crc}))
        return lines

    def _settled_crc(self, frame: int) -> int:
        link = self.connection.link
        deadline = time.monotonic() + _STATUS_WAIT_S
        while True:
            reply = link.status()
            if (reply.frame >= frame and not reply.committing) or time.monotonic() > deadline:
                return int(reply.frame_crc)
            time.sleep(0.002)

    def _scene_line(self, scene: SceneBundle, script: Path) -> str:
        with self._lock:
            spec = self._scene_spec
        if spec is None or not (spec.startswith("sample:") or Path(spec).is_file()):
            bundle = script.with_name(script.stem + ".scene.npz")
            scene.save(bundle)
            spec = bundle.name  # read from the script's folder on replay
            with self._lock:
                self._scene_spec = str(bundle.resolve())
        elif not spec.startswith("sample:"):
            spec = str(Path(spec).resolve())
        kwargs: dict[str, object] = {"spec": spec}
        if spec.startswith("sample:"):
            meta = scene.meta
            kwargs["coding"] = meta.get("orientation")
            geometry = meta.get("geometry")
            if isinstance(geometry, dict) and geometry.get("view"):
                kwargs["view"] = geometry.get("view")
        albedo = scene.meta.get("albedo")
        if isinstance(albedo, dict) and albedo.get("mode") == "photo":
            kwargs["albedo"] = "photo"
        return format_step("scene", kwargs)

    def _do_reconnect(self) -> None:
        with self._lock:
            station = self._station
            self._started += 1
        report = station.reconnect()
        with self._lock:
            self._applied = station.aspect
            if station.aspect is not None:
                self._settle = (self._started, station, station.aspect)
            if self._state.aspect != station.aspect:
                self._pending = True  # an update that failed while the link was down
                self._wake.notify_all()
        if report is not None:
            self._publish(UpdateApplied(report, report.frame, station.aspect))
        self._publish(self.link_state())

    def _do_replay(self, where: str) -> None:
        with self._lock:
            station = self._station
            self._started += 1
        text, folder = load_script(where)
        session = Session(
            self.connection.link,
            video=self.connection.video,
            tone=self.tone,
            input_dir=folder,
            output_dir=folder,
        )
        station.invalidate()  # the script drives the device directly
        try:
            run_text(text, session, out=None)
        finally:
            played = _station_of(session) if session.updates else None
            if played is not None and played.aspect is not None:
                played.invalidate()  # low-level lines may follow its last update
                with self._lock:
                    self._station = played
                    self._applied = None
                    self._state = OperatorState.of(played.aspect, self._state.place)
                    self._scene_spec = None
                    self._scene_name = _scene_label(played.scene)
                    self._pending = True  # show it again through the model's own station
                    self._wake.notify_all()
        self._publish(ReplayFinished(where, session.stats.commands))

    # ------------------------------------------------------------------ scene worker

    def _scene_loop(self) -> None:
        while True:
            item = self._scenes.get()
            if item is None:
                return
            source, options = item
            try:
                self._open(source, options)
            except Exception as exc:  # noqa: BLE001
                self._publish(SceneFailed(_one_line(exc)))
            finally:
                with self._lock:
                    self._busy -= 1
                    self._wake.notify_all()

    def _open(
        self, source: str | os.PathLike[str] | SceneBundle, options: dict[str, object]
    ) -> None:
        with self._lock:
            if self._closing:
                return
        if isinstance(source, SceneBundle):
            bundle, name, spec = source, _scene_label(source), None
        else:
            spec = os.fspath(source)
            name = spec
            loadable = spec.startswith("sample:") or spec.endswith(".npz")
            self._publish(SceneProgress("load" if loadable else "build", 0.0))
            opener: Callable[..., SceneBundle] = load_scene if loadable else build_scene
            bundle = opener(spec, **options)  # the options are the opener's own keywords
            if not loadable:
                spec = None
        self._publish(SceneProgress("send", 0.5))
        with self._lock:
            self._busy += 1
            self._jobs.append(lambda: self._swap(bundle, name, spec))
            self._wake.notify_all()

    def _swap(self, bundle: SceneBundle, name: str, spec: str | None) -> None:
        """Show ``bundle`` (applier thread); on failure put the previous scene back."""
        with self._lock:
            old = self._station
            aspect = self._state.aspect
            self._started += 1
        albedo = bundle.meta.get("albedo")
        photo = isinstance(albedo, dict) and albedo.get("mode") == "photo"
        if aspect.albedo == "photo" and not photo:
            aspect = aspect.with_(albedo="constant")
        try:
            station = Station(
                self.connection.link, bundle, tone=self.tone, video=self.connection.video
            )
            report = station.apply(aspect)
        except Exception as exc:  # noqa: BLE001
            self._publish(SceneFailed(_one_line(exc)))
            old.invalidate()
            previous = self.applied
            if previous is not None:
                try:
                    old.apply(previous)
                except Exception as again:  # noqa: BLE001
                    self._publish(UpdateFailed(_one_line(again)))
            return
        with self._lock:
            self._station = station
            self._scene_name = name
            self._scene_spec = spec
            self._state = replace(self._state, aspect=aspect)
            new_place = scene_place(bundle)
            if self._state.mode is Mode.SUN and new_place is not None:
                self._state = replace(self._state, place=new_place)  # the new scene's centre
            self._applied = aspect
            self._updates += 1
            if self._recording is not None:
                self._recording.fresh = True  # the scene line and its first update
                self._pending = True
            self._settle = (self._started, station, aspect)
            self._wake.notify_all()
        self._publish(UpdateApplied(report, report.frame, aspect))
        self._publish(SceneProgress("done", 1.0))
        self._publish(SceneLoaded(name))

    # ------------------------------------------------------------------ error worker

    def _error_loop(self) -> None:
        while True:
            with self._lock:
                while not self._closing:
                    if self._settle is not None:
                        quiet = time.monotonic() - self._last_request
                        if quiet >= self.settle_s and not self._pending and not self._applying:
                            break
                        self._wake.wait(max(0.005, self.settle_s - quiet))
                    else:
                        self._wake.wait()
                if self._closing:
                    return
                assert self._settle is not None
                started, station, aspect = self._settle
                self._settle = None
            event: ErrorComputed | UpdateFailed
            try:
                event = self._error_view(station, aspect)
            except Exception as exc:  # noqa: BLE001 - no error view this time
                event = UpdateFailed(f"error view: {_one_line(exc)}")
            with self._lock:  # an update or replay since then: its own view will follow
                current = self._started == started and not self._applying
            if current:
                self._publish(event)

    def _error_view(self, station: Station, aspect: Aspect) -> ErrorComputed:
        """Stats and heat map of the frame the station programmed, proved the displayed one
        by its CRC (one STATUS at most, no 786 KB read-back); a mismatch raises
        ``FrameMismatchError`` and the station starts over on the next update."""
        if not station.verified:
            station.verify()
        frame = station.predicted_frame()
        reference = station.reference(aspect)
        stats = error_stats(frame, reference)
        heat = np.abs(frame.astype(np.float64) - reference).max(axis=2).astype(np.float32)
        return ErrorComputed(stats, heat, aspect)


def _station_of(session: Session) -> Station | None:
    try:
        return session.station
    except ScriptError:
        return None


def _scene_label(scene: SceneBundle) -> str:
    prov = scene.meta.get("provenance")
    if isinstance(prov, dict):
        for key in ("sample", "source"):
            if prov.get(key):
                return str(prov[key])
    h, w = scene.shape
    return f"scene {w}x{h}"


def _aspect_lines(old: Aspect | None, new: Aspect) -> list[str]:
    """Script lines that turn a session's pending aspect ``old`` into ``new`` (``None``:
    a fresh scene, whose pending fields are unknown: say everything)."""
    lines: list[str] = []
    if new.sun_azimuth is not None and new.sun_elevation is not None:
        if old is None or (old.sun_azimuth, old.sun_elevation) != (
            new.sun_azimuth,
            new.sun_elevation,
        ):
            lines.append(
                format_step("sun", {"azimuth": new.sun_azimuth, "elevation": new.sun_elevation})
            )
    else:
        assert new.time is not None and new.lat is not None and new.lon is not None
        if old is None or (old.lat, old.lon) != (new.lat, new.lon):
            lines.append(format_step("place", {"lat": new.lat, "lon": new.lon}))
        if old is None or old.time != new.time or old.sun_azimuth is not None:
            lines.append(format_step("time", {"when": new.time}))
    if old is None or old.visibility_km != new.visibility_km:
        v = new.visibility_km
        lines.append(format_step("haze", {"visibility_km": math.inf if math.isinf(v) else v}))
    if old is None or old.method != new.method:
        lines.append(format_step("method", {"name": new.method}))
    if old is None or (old.albedo, old.colour) != (new.albedo, new.colour):
        if new.albedo == "photo":
            lines.append(format_step("albedo", {"source": "photo"}))
        else:
            lines.append(format_step("albedo", {"source": "constant", "colour": new.colour}))
    return lines
