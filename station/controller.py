"""The incremental controller: show an aspect on the device, sending only what changed.

``Station`` keeps two states: the program it wants (compiled from the aspect) and a mirror
of what the device holds.  An update loads only banks whose content changed, sends only
changed LUT slices (entries some pixel reaches), selectors, ALU, routing and display, then
one COMMIT per configuration step, then only the passes whose inputs changed: each bank
carries a signature (of its scene content, or of the pass configuration and input
signatures that wrote it), so a haze change re-runs only the haze passes, a sun move on a
constant-albedo scene sends one 256-entry input LUT, and an unchanged aspect sends nothing.

A double-buffered colour program (two display sets, see ``DeviceProgram.on_display_set``)
is atomic: when the picture changes, every pass writes into the set not on the screen (the
mirror's display says which set is), and one last commit switches the display to it, so no
frame mixes old and new channels. The set not shown holds the picture of two updates ago,
so its banks' signatures decide which passes run (going back to the previous aspect only
switches the display).

The station also keeps a *shadow* of the device: the display processor's own model
(``dpmodel``), fed every state-changing command the station sends.  So it knows the frame it
programmed bit for bit, and ``verify`` checks it against the CRC of the displayed frame that
STATUS reports (about 40 bytes on the line) instead of reading the frame back (786 KB at
512 x 512); the error against the float64 reference is then computed on the predicted
frame, which the CRC has shown to be the device's.  The shadow allocates only the banks
the station loaded or its passes wrote.  ``frame`` still reads the frame back, when asked.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dpmodel import Device
from protocol import commands as c
from station.aspect import Aspect
from station.compiler.build import compile_aspect, frame_for
from station.compiler.diff import DeviceMirror, Diff, diff_step
from station.compiler.metrics import ErrorStats, error_stats
from station.compiler.program import DeviceProgram, PassSpec, Plan, Step
from station.errors import LinkError
from station.physics.reference import render_reference
from station.physics.tone import ToneCurve
from station.scene.bundle import SceneBundle
from station.scene.horizon import add_horizon, has_horizon
from station.transport.link import Link
from station.transport.video import VideoReader

__all__ = [
    "Station",
    "UpdateReport",
    "WireCost",
    "LineCount",
    "FrameMismatchError",
    "BAUD_RATES",
    "line_json",
    "classify_change",
]

VIDEO_TIMEOUT_S = 1.0
STATUS_TIMEOUT_S = 2.0
#: Line rates a report converts byte counts to (10 bits a byte: start, 8 data, stop).
BAUD_RATES = (9600, 115200, 1_000_000)

U8 = npt.NDArray[np.uint8]
Floats = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WireCost:
    """What an update sent: bytes both ways, LUT slices, banks loaded, passes run."""

    bytes: int
    luts: int
    banks: int
    passes: int
    commits: int = 0
    bytes_sent: int = 0

    def to_json(self) -> dict[str, int]:
        return {
            "bytes": self.bytes,
            "bytes_sent": self.bytes_sent,
            "luts": self.luts,
            "banks": self.banks,
            "passes": self.passes,
            "commits": self.commits,
        }


@dataclass(frozen=True)
class LineCount:
    """Bytes on the line each way (as the link's port wrote and read them)."""

    sent: int = 0
    received: int = 0

    def __add__(self, other: LineCount) -> LineCount:
        return LineCount(self.sent + other.sent, self.received + other.received)

    def __sub__(self, other: LineCount) -> LineCount:
        return LineCount(self.sent - other.sent, self.received - other.received)

    @property
    def total(self) -> int:
        return self.sent + self.received

    def seconds(self, baud: int) -> float:
        """Time the busier direction needs at ``baud`` (10 bits a byte, full duplex)."""
        return max(self.sent, self.received) * 10 / baud

    def to_json(self) -> dict[str, object]:
        return {
            "sent": self.sent,
            "received": self.received,
            "seconds": {str(b): round(self.seconds(b), 6) for b in BAUD_RATES},
        }


def line_json(parts: Mapping[str, LineCount]) -> dict[str, object]:
    """A whole-line account: each part (update, verification, read-back) and their total."""
    total = LineCount()
    for part in parts.values():
        total = total + part
    return {**{name: part.to_json() for name, part in parts.items()}, "total": total.to_json()}


class _DeviceChanged(Exception):
    """The session check found the device changed by someone else: rebuild it."""


class FrameMismatchError(LinkError):
    """The device's frame CRC is not that of the frame the station programmed."""


@dataclass(frozen=True)
class UpdateReport:
    """What one ``Station.apply`` did: which part changed, what it sent, how long it took."""

    change: str
    wire: WireCost
    update_ms: float
    frame: int
    plan: Plan
    compile_ms: float = 0.0
    line: LineCount = LineCount()  #: the update's bytes each way (``wire`` in full)

    def to_json(self) -> dict[str, object]:
        return {
            "change": self.change,
            "wire": self.wire.to_json(),
            "update_ms": round(self.update_ms, 3),
            "compile_ms": round(self.compile_ms, 3),
            "frame": self.frame,
            "plan": self.plan.to_json(),
            "line": self.line.to_json(),
        }


def classify_change(old: Aspect | None, new: Aspect) -> str:
    """Which parts of the aspect changed: sun, time, haze, albedo, shading, shadows,
    skylight, method ("+"-joined)."""
    if old is None:
        return "scene"
    parts = []
    if (old.sun_azimuth, old.sun_elevation) != (new.sun_azimuth, new.sun_elevation):
        parts.append("sun")
    if (old.time, old.lat, old.lon) != (new.time, new.lat, new.lon):
        parts.append("time")
    if old.visibility_km != new.visibility_km:
        parts.append("haze")
    if (old.albedo, old.colour, old.monochrome) != (new.albedo, new.colour, new.monochrome):
        parts.append("albedo")
    if old.shading != new.shading:
        parts.append("shading")
    if old.shadows != new.shadows:
        parts.append("shadows")
    if old.skylight != new.skylight:
        parts.append("skylight")
    if old.method != new.method:
        parts.append("method")
    return "+".join(parts) if parts else "none"


def _hash(*parts: str) -> str:
    return hashlib.blake2b("|".join(parts).encode(), digest_size=12).hexdigest()


def _fingerprint(program: DeviceProgram) -> str:
    """Everything of a compiled program that decides the device's final state: two programs
    with the same fingerprint leave the device showing the same picture."""
    parts = [repr(program.frame), repr(program.region), repr(program.display_sets)]
    parts += [f"{i}={d}" for i, d in sorted(program.bank_digest.items())]
    for step in program.steps:
        for p, cfg in sorted(step.processors.items()):
            parts.append(f"{p}:{cfg.signature()}:{cfg.route}:{cfg.channel}:{cfg.bank}")
        parts += [repr((q.processor, q.bank, q.reads, q.cascade)) for q in step.passes]
        parts.append(repr(step.display))
    parts.append(repr(program.display))
    return _hash(*parts)


class Station:
    """Shows aspects of one scene on the device behind ``link`` (see the module docstring).

    Parameters
    ----------
    link : Link
        An open, identified link.
    scene : SceneBundle
    tone : ToneCurve
        Radiance to DN; the output LUTs and the reference use the same curve.
    video : VideoReader, optional
        Used to wait until the new picture is in the video output; without it STATUS says
        when the update is on screen (and its frame CRC verifies it at once).
    readback : bool
        On a CRC mismatch, read the frame back and say which pixels differ.

    Attributes
    ----------
    line : dict of str to LineCount
        Bytes each way so far, by purpose: ``update``, ``verify`` and ``readback``.
    """

    def __init__(
        self,
        link: Link,
        scene: SceneBundle,
        tone: ToneCurve | None = None,
        video: VideoReader | None = None,
        *,
        readback: bool = False,
    ) -> None:
        self.link = link
        self.scene = scene
        self.tone = tone or ToneCurve()
        self.video = video
        base = link.profile
        if base is None:
            raise LinkError("the link has not identified the device")
        h, w = frame_for(scene, base)
        self.profile = base if (h, w) == (base.height, base.width) else base.with_size(w, h)
        self.aspect: Aspect | None = None
        self.program: DeviceProgram | None = None
        self._mirror: DeviceMirror | None = None
        #: the fingerprint of the last program the device completed, and that program as sent
        self._applied: tuple[str, DeviceProgram] | None = None
        self._shadow: Device | None = None
        self.readback = readback
        self.last_report: UpdateReport | None = None
        self.line: dict[str, LineCount] = {
            "update": LineCount(),
            "verify": LineCount(),
            "readback": LineCount(),
        }
        self._check_due = False  #: the session check has not travelled yet this update
        self._check_line = LineCount()  #: bytes of a session check made on its own
        self._target = -1  #: the frame that shows the last update
        self._status: c.StatusReply | None = None  #: STATUS once the last update is shown
        self._verified = False
        # One update, verification or prediction at a time: the shadow's engine is not
        # thread-safe, and an error computed from another thread must see a whole update.
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ updates

    def apply(self, aspect: Aspect) -> UpdateReport:
        """Show ``aspect``: compile, send the difference, commit, run passes, wait for video."""
        with self._lock:
            return self._apply(aspect)

    def _apply(self, aspect: Aspect) -> UpdateReport:
        t0 = time.perf_counter()
        if aspect == self.aspect and self.program is not None and self._mirror is not None:
            report = UpdateReport(
                "none",
                WireCost(0, 0, 0, 0),
                (time.perf_counter() - t0) * 1e3,
                self.last_report.frame if self.last_report else -1,
                self.program.plan,
            )
            self.last_report = report
            return report
        if (aspect.shadows or aspect.skylight) and not has_horizon(self.scene.banks):
            # a sample scene gets its banks now; SceneError says how to build any other
            add_horizon(self.scene)
        program = compile_aspect(self.scene, self.profile, aspect, self.tone)
        t_compile = time.perf_counter()
        change = classify_change(self.aspect, aspect)
        seq0 = self._video_seq()
        line0 = self._count()
        self._verified, self._status = False, None
        try:
            wire, target, program = self._update(program)
        except BaseException:
            self.invalidate()  # unknown device state: the next update starts from a reset
            raise
        self.aspect, self.program = aspect, program
        self._target = max(target, self._target) if wire.bytes == 0 else target
        line = self._count() - line0
        self._tally("update", line)
        frame_no = self._wait_for_frame(target, seq0, wire.bytes > 0)
        update_ms = (time.perf_counter() - t0) * 1e3
        report = UpdateReport(
            change, wire, update_ms, frame_no, program.plan, (t_compile - t0) * 1e3, line
        )
        self.last_report = report
        return report

    def invalidate(self) -> None:
        """Forget what the device holds (someone else drove it): the next update resets it."""
        self._mirror = None
        self._shadow = None
        self._applied = None
        self._verified, self._status = False, None

    def reconnect(self, link: Link | None = None) -> UpdateReport | None:
        """Go on after the device went away: use ``link`` (default: ``self.link``
        reconnected to the same port) and restore the current aspect from scratch.

        The restored picture is a clean render of the aspect (reset, every bank and LUT
        loaded again), so it is bit-identical to what a fresh station would show.  Returns
        the update's report, or ``None`` when no aspect was applied yet.
        """
        if link is None:
            self.link.reconnect()
        else:
            self.link = link
        self.invalidate()
        aspect, self.aspect, self.program = self.aspect, None, None
        return None if aspect is None else self.apply(aspect)

    def _update(self, program: DeviceProgram) -> tuple[WireCost, int, DeviceProgram]:
        """Send the difference between ``program`` and the mirrored device state (returns
        the program as sent: on the display set it wrote).

        The mirror is trusted only after a session check (one STATUS, SPEC.md 2.6), which
        travels in front of the update's first commands instead of costing a round trip of
        its own (``Link.update``): when it finds the device changed by someone else, what
        was sent with it does not matter, since the device is then reset and rebuilt.
        """
        stats = self.link.stats
        sent0, recv0 = stats.bytes_sent, stats.bytes_received
        self._check_due = self._mirror is not None
        self._check_line = LineCount()
        try:
            counts, target, program = self._update_once(program)
        except _DeviceChanged:
            self.invalidate()  # another host, a reset or a restart: the mirror is wrong
            counts, target, program = self._update_once(program)
        # the session check is not the update's, alone or in the update's burst
        wire_sent = stats.bytes_sent - sent0 - self._check_line.sent
        received = stats.bytes_received - recv0 - self._check_line.received
        wire = WireCost(wire_sent + received, *counts, wire_sent)
        return wire, target, program

    def _checked(self) -> None:
        """Make the session check now if it is still due (before a bank load or a pass,
        which cannot travel behind it; raises ``_DeviceChanged``)."""
        if self._check_due:
            self._check_due = False
            line0 = self._count()
            changed = self.link.device_changed()
            self._check_line = self._check_line + (self._count() - line0)
            if changed:
                raise _DeviceChanged

    def _update_once(
        self, program: DeviceProgram
    ) -> tuple[tuple[int, int, int, int], int, DeviceProgram]:
        """One try at ``_update``: (LUT slices, banks, passes, commits), target, program."""
        if self._mirror is None:
            base = self.link.profile
            if base is None or (self.profile.width, self.profile.height) != (
                base.width,
                base.height,
            ):
                self.link.reset(self.profile.width, self.profile.height)
            else:
                self.link.reset()
            self._mirror = DeviceMirror.after_reset(self.profile)
            self._shadow = Device(self.profile, threads=1)  # the reset device
        m, shadow = self._mirror, self._shadow
        assert shadow is not None
        fingerprint = _fingerprint(program)
        if self._applied is not None and self._applied[0] == fingerprint:
            # The device already shows what this program makes (a night sun move, say):
            # re-running its passes would only rebuild the same picture.
            self._checked()
            return (0, 0, 0, 0), -1, self._applied[1]
        self._applied = None
        banks = luts = passes = commits = 0
        target = -1
        for idx, data in program.banks.items():
            sig = "scene:" + program.bank_digest[idx]
            if m.bank_sig.get(idx) != sig:
                self._checked()
                raw = np.ascontiguousarray(data).reshape(-1)
                self.link.load_bank(idx, raw)
                shadow.execute(c.LoadBank(idx, 0, raw.tobytes()))
                m.bank_sig[idx] = sig
                banks += 1
        program = self._pick_display_set(program, m)
        defer = program.display_sets is not None  # switch the display after the last pass
        last = len(program.steps) - 1
        for si, step in enumerate(program.steps):
            run, sigs = self._passes_to_run(step, m.bank_sig)
            if not run and si != last:
                continue
            involved = {
                q
                for p in run
                for q in ((p.processor - 1, p.processor) if p.cascade else (p.processor,))
            }
            if si == last and step.display is not None and step.display.mode == c.DisplayMode.LIVE:
                p = step.display.processor
                involved |= {p}
                cfg = step.processors.get(p)
                if cfg is not None and any(path.source == c.Source.PREVIOUS for path in cfg.paths):
                    involved |= {p - 1}
            ops = diff_step(step, m, only=involved, display=si == last and not defer)
            if ops:
                frame, done = self._send(ops, commit=True)
                luts += ops.lut_slices
                target = max(target, frame)
                commits += done
            for spec in run:
                self._checked()
                target = max(target, self.link.trigger_pass(spec.processor))
                shadow.execute(c.TriggerPass(spec.processor))
                m.bank_sig[spec.bank] = sigs[id(spec)]
                passes += 1
        if defer:
            ops = diff_step(Step({}, [], program.display), m)
            if ops:
                frame, done = self._send(ops, commit=True)
                target = max(target, frame)
                commits += done
        self._checked()  # nothing was sent: still make sure the device shows our state
        self._applied = (fingerprint, program)
        return (luts, banks, passes, commits), target, program

    def _pick_display_set(self, program: DeviceProgram, m: DeviceMirror) -> DeviceProgram:
        """The display set an update writes: the shown one if its picture stays (nothing to
        send), else the other one (the whole picture goes there, then the display switches).
        """
        sets = program.display_sets
        if sets is None:
            return program
        shown = m.display.banks if m.display.mode == c.DisplayMode.BANKS else ()
        if shown in sets:
            front = sets.index(shown)
            keep = program.on_display_set(front)
            if not self._display_writes(keep, m):
                return keep
            return program.on_display_set(1 - front)
        for which in (0, 1):  # another program's picture: write banks it does not show
            if not set(sets[which]) & set(shown):
                return program.on_display_set(which)
        return program

    def _display_writes(self, program: DeviceProgram, m: DeviceMirror) -> bool:
        """Whether an update to ``program`` would run a pass into one of its display banks."""
        bank_sig = dict(m.bank_sig)
        shown = set(program.display.banks)
        for step in program.steps:
            run, sigs = self._passes_to_run(step, bank_sig)
            for spec in run:
                if spec.bank in shown:
                    return True
                bank_sig[spec.bank] = sigs[id(spec)]
        return False

    def _passes_to_run(
        self, step: Step, have: dict[int, str]
    ) -> tuple[list[PassSpec], dict[int, str]]:
        """Passes whose output would differ from what their bank holds (simulated in order;
        ``have``: what each bank holds, by signature)."""
        bank_sig = dict(have)
        run: list[PassSpec] = []
        sigs: dict[int, str] = {}
        for p in step.passes:
            cfgs = [step.processors[p.processor]]
            if p.cascade:
                cfgs.insert(0, step.processors[p.processor - 1])
            sig = _hash(
                *(cfg.signature() for cfg in cfgs),
                str(cfgs[-1].channel),
                *(f"{b}={bank_sig.get(b, '')}" for b in p.reads),
            )
            if bank_sig.get(p.bank) != sig:
                run.append(p)
                sigs[id(p)] = sig
                bank_sig[p.bank] = sig
        return run, sigs

    def _send(self, diff: Diff, *, commit: bool) -> tuple[int, int]:
        """Send the commands of a diff, pipelined, then COMMIT; (first frame showing it,
        COMMITs made).

        Every command of a diff writes staged state at a distinct place, so their order does
        not matter until the COMMIT that follows: they go out as one burst, behind the
        session check if it is still due and, when that cannot tear the picture, with the
        COMMIT (``Link.update``: one round trip for a sun move instead of three).
        """
        m, shadow = self._mirror, self._shadow
        assert m is not None and shadow is not None
        check, self._check_due = self._check_due, False
        done = self.link.update(diff.commands, check=check, commit=commit)
        self._check_line = self._check_line + LineCount(*done.check_bytes)
        if done.changed:
            raise _DeviceChanged
        for command in diff.commands:
            m.apply(command)
            shadow.execute(command)
        for _ in range(done.commits):
            shadow.execute(c.Commit())
        return (-1 if done.frame is None else done.frame), done.commits

    # ------------------------------------------------------------------ line accounting

    def _count(self) -> LineCount:
        stats = self.link.stats
        return LineCount(stats.bytes_sent, stats.bytes_received)

    def _tally(self, part: str, count: LineCount) -> None:
        self.line[part] = self.line[part] + count

    # ------------------------------------------------------------------ video

    def _video_seq(self) -> int | None:
        if self.video is None:
            return None
        try:
            return int(self.video.sequence())
        except (LinkError, OSError, ValueError):
            return None

    def _wait_for_frame(self, target: int, seq0: int | None, changed: bool) -> int:
        """Block until the video output (without one: STATUS) shows frame ``target``."""
        if self.video is None:
            if not changed and self._status is not None:
                return int(self._status.frame)
            return int(self._settled_status().frame)
        deadline = time.perf_counter() + VIDEO_TIMEOUT_S
        while True:  # the header only: copying a whole frame per poll starves other threads
            frame = self.video.frame_number()
            seq = self._video_seq()
            if frame is not None and frame >= target and (not changed or seq != seq0):
                return frame
            if time.perf_counter() > deadline:
                return frame if frame is not None else target
            time.sleep(0.0002)

    def _settled_status(self) -> c.StatusReply:
        """STATUS once the last update is on screen (counted as verification: its frame
        CRC is what ``verify`` compares)."""
        line0 = self._count()
        deadline = time.monotonic() + STATUS_TIMEOUT_S
        try:
            while True:
                reply = self.link.status()
                if (
                    reply.frame >= self._target and not reply.committing and not reply.pending
                ) or time.monotonic() > deadline:
                    self._status = reply
                    return reply
                time.sleep(0.001)
        finally:
            self._tally("verify", self._count() - line0)

    # ------------------------------------------------------------------ pictures

    def verify(self) -> c.StatusReply:
        """Check that the device shows the frame the station programmed: the CRC-32 of the
        shadow's frame against STATUS's ``frame_crc`` (one STATUS, none if the update's
        wait already asked).  Raises ``FrameMismatchError`` (with ``readback``, after
        reading the frame back to say which pixels differ)."""
        with self._lock:
            return self._verify()

    def _verify(self) -> c.StatusReply:
        if self._shadow is None or self.aspect is None:
            raise ValueError("no aspect applied yet")
        status = self._status if self._status is not None else self._settled_status()
        want = self._shadow.frame_crc()
        got = int(status.frame_crc)
        if got != want:
            self._verified = False
            detail = ""
            if self.readback:
                detail = "; " + self._diagnose()
            self.invalidate()  # the device holds something else: start again from a reset
            raise FrameMismatchError(
                f"the device shows frame crc=0x{got:08X}, the station programmed "
                f"crc=0x{want:08X}{detail}"
            )
        self._verified = True
        return status

    @property
    def verified(self) -> bool:
        """Whether the last update's frame was verified by CRC."""
        return self._verified

    def _diagnose(self) -> str:
        """Read the frame back and describe where it differs from the prediction."""
        assert self._shadow is not None
        predicted = np.asarray(self._shadow.frame())
        line0 = self._count()
        try:
            got = self.link.read_frame()
        finally:
            self._tally("readback", self._count() - line0)
        differ = np.any(got != predicted, axis=-1)
        n = int(differ.sum())
        if not n:
            return "the frame read back equals the prediction (it changed meanwhile)"
        y, x = (int(v) for v in np.argwhere(differ)[0])
        return (
            f"read back: {n} of {differ.size} pixels differ, the first at (row {y}, "
            f"column {x}): {got[y, x].tolist()} instead of {predicted[y, x].tolist()}"
        )

    def predicted_frame(self) -> U8:
        """The frame the station programmed (the shadow's), cropped to the scene (H, W, 3).

        Bit for bit the device's once ``verify`` passed.
        """
        with self._lock:
            if self._shadow is None:
                raise ValueError("no aspect applied yet")
            h, w = self.scene.shape
            return np.ascontiguousarray(self._shadow.frame()[:h, :w])

    def frame(self) -> U8:
        """The displayed frame read back over the link, cropped to the scene (H, W, 3)."""
        line0 = self._count()
        try:
            full = self.link.read_frame()
        finally:
            self._tally("readback", self._count() - line0)
        h, w = self.scene.shape
        return np.ascontiguousarray(full[:h, :w])

    def reference(self, aspect: Aspect | None = None) -> Floats:
        """The float64 reference (DN) of an aspect (default: the current one)."""
        aspect = aspect or self.aspect
        if aspect is None:
            raise ValueError("no aspect applied yet")
        return reference_for(self.scene, aspect, self.tone)

    def error(self, frame: U8 | None = None) -> ErrorStats:
        """Error of the displayed (or given) frame against the reference of the aspect.

        Without ``frame``: the predicted frame, verified by CRC first (``verify``; no
        read-back), so it is the displayed one.
        """
        with self._lock:
            aspect = self.aspect
            if frame is None:
                if not self._verified:
                    self.verify()
                frame = self.predicted_frame()
        if aspect is None:
            raise ValueError("no aspect applied yet")
        return error_stats(frame, self.reference(aspect))


def reference_for(scene: SceneBundle, aspect: Aspect, tone: ToneCurve) -> Floats:
    """render_reference for what the aspect means (monochrome photo: the green albedo;
    ``shading`` False: case 2, the albedo unshaded)."""
    attrs = scene.attributes
    albedo = None
    if aspect.albedo == "photo":
        albedo = np.asarray(attrs.albedo)
        if aspect.monochrome:
            albedo = np.repeat(albedo[..., 1:2], 3, axis=2)
    return render_reference(
        attrs.normals,
        albedo,
        attrs.depth,
        attrs.mask,
        lighting=aspect.lighting(),
        atmosphere=aspect.atmosphere(),
        tone=tone,
        constant_albedo=None if albedo is not None else aspect.albedo_colour(),
        shading=aspect.shading,
        **_light(scene, aspect),
    )


def _light(scene: SceneBundle, aspect: Aspect) -> dict[str, Floats | None]:
    """Cast shadows and sky light of the reference (``station.scene.horizon``), if asked."""
    if not (aspect.shadows or aspect.skylight):
        return {}
    from station.scene.horizon import reference_light

    vis, svf = reference_light(scene, aspect)
    return {"sun_visible": vis, "sky_view": svf}
