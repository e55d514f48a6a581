"""``station bench accuracy``: what an aspect change costs beside the error it leaves.

Every case of the paper (``CASES``) x orientation coding x method x device profile and frame
size (``TARGETS``) is shown through the real link to a local ``devicesim serve``
(``connect()``), twice: with fast timing for the times (first full load, a sun move, a haze
change: median and p99), the wire (bytes, LUT slices, banks, passes per update; seconds on
a serial line at 9600, 115200 and 1 Mbaud) and the error against the unrounded float64
reference (on the station's prediction of the frame, verified by the device's frame CRC);
and with faithful timing for the same updates in video frames. A configuration the planner
cannot build (a ``PlanError``: pair88 on gmr270, colour linear3 on eight banks) is a row
that says why.

In the same run: the scene builds, the device's frame time (``python -m
devicesim.bench_frame``), software baselines on the same scene and aspects (the float64
reference renderer, a float32 NumPy renderer of equations 3-5, matplotlib's
``LightSource.shade``, which rescales its hillshade and so has an error against the Lambert
reference), and for each case the incremental update beside a naive one that reprograms
everything (reset, every bank, LUT and pass) on each change. The planner's skips are
checked and listed (``skips``): no depth bank or haze pass without haze, no albedo bank with
a constant albedo, one channel when monochrome, nothing sent when the sun moves below the
fade zone, no bank reloaded by an update.

The moves are to new values each time (azimuth +3 degrees, visibility x0.95), never back
and forth: a double-buffered display already holds the picture of two updates ago.

Beyond the paper, the cases with cast shadows and sky light (``Case.shadows``,
``Case.skylight``) take a low sun (``LOW_SUN``) over a scene with horizon banks: their rows
also give the error of the same configuration at that sun without them, the sun moves that
stay within a sector apart from those that load another sector's bank, and the share of
pixels whose shadow test lands on the wrong side (``station render``'s ``shadow``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from station.apps.arguments import JSON_FILE, PNG_FILE, Integer
from station.apps.bench.harness import (
    device_bench,
    environment,
    median,
    paired_ratio,
    percentile,
    take_turns,
    timed,
    write_json,
)
from station.apps.progress import Tracker, progress
from station.aspect import Aspect
from station.controller import BAUD_RATES, Station, UpdateReport, reference_for
from station.errors import PlanError, SceneError, StationError
from station.physics.tone import ToneCurve
from station.transport.connect import DeviceConnection, connect

if TYPE_CHECKING:  # SciPy, scikit-image and matplotlib load when a scene is built or drawn
    from station.scene.bundle import SceneBundle

__all__ = [
    "CASES",
    "CODINGS",
    "FULL",
    "METHODS",
    "QUICK",
    "TARGETS",
    "Case",
    "Settings",
    "Target",
    "add_parser",
    "pareto",
    "row_name",
    "run",
]

Floats = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

SOURCE = "sample:jacksboro"
SUN = (315.0, 45.0)  #: azimuth, elevation of the first aspect
#: The first sun of the shadow cases: low, so the ridges cast long shadows. Its first move
#: passes the sector centre at 292.5 degrees (of 32 or 64 sectors: the horizon is
#: interpolated between the two centres either side, so that move loads a bank), the next
#: stays between the same two centres.
LOW_SUN = (290.0, 15.0)
VISIBILITY_KM = 10.0  #: visibility of the hazy cases' first aspect
AZIMUTH_STEP = 3.0  #: each sun move turns the sun by this much (degrees)
HAZE_FACTOR = 0.95  #: each haze change multiplies the visibility by this
NIGHT = (-5.0, -8.0)  #: elevations of the night move, below the fade zone (-1 degree)
FRAME_BENCH_TIMEOUT_S = 600.0

CODINGS = ("paper44", "palette", "linear3", "pair88")
METHODS = ("multipass", "cascade")
NO_CODING = "-"  #: the coding of a case-2 row: no orientation bank is read


@dataclass(frozen=True)
class Case:
    """One case of the paper: which equations and banks an aspect uses."""

    key: str  #: short name (plot labels, ``--case``)
    label: str
    albedo: str  #: "constant" or "photo"
    hazy: bool
    mono: bool
    shading: bool = True
    shadows: bool = False  #: cast shadows (beyond the paper; needs horizon banks)
    skylight: bool = False  #: sky light by the sky-view factor (a bank too)

    @property
    def lit(self) -> bool:
        """Whether the case needs the scene's horizon banks (shadows or sky light)."""
        return self.shadows or self.skylight

    @property
    def sun(self) -> tuple[float, float]:
        """The first sun: ``LOW_SUN`` with shadows or sky light, else ``SUN``."""
        return LOW_SUN if self.lit else SUN

    def aspect(self, method: str) -> Aspect:
        """The case's first aspect (sun ``sun``, visibility ``VISIBILITY_KM`` if hazy)."""
        return Aspect(
            sun_azimuth=self.sun[0],
            sun_elevation=self.sun[1],
            visibility_km=VISIBILITY_KM if self.hazy else math.inf,
            albedo=self.albedo,
            monochrome=self.mono,
            method=method,
            shading=self.shading,
            shadows=self.shadows,
            skylight=self.skylight,
        )


CASES = (
    Case("illum", "illumination (Fig. 4)", "constant", False, False),
    Case("axs-mono", "albedo x shading, mono (Fig. 5)", "photo", False, True),
    Case("axs-col", "albedo x shading, colour", "photo", False, False),
    Case("case2-mono", "visibility alone (case 2), mono", "photo", True, True, False),
    Case("case2-col", "visibility alone (case 2), colour", "photo", True, False, False),
    Case("eq5-mono", "eq. 5: albedo x shading + haze, mono (Fig. 6)", "photo", True, True),
    Case("eq5-col", "eq. 5: albedo x shading + haze, colour", "photo", True, False),
    Case("shadow-mono", "low sun, cast shadows, mono", "constant", False, True, shadows=True),
    Case(
        "shadow-sky-mono",
        "low sun, cast shadows + sky light, mono",
        "constant",
        False,
        True,
        shadows=True,
        skylight=True,
    ),
    Case(
        "shadow-sky-axs-col",
        "low sun, albedo x shading + shadows + sky light, colour",
        "photo",
        False,
        False,
        shadows=True,
        skylight=True,
    ),
)


@dataclass(frozen=True)
class Target:
    """A device profile at a frame size (``size`` x ``size``)."""

    profile: str
    size: int

    @property
    def name(self) -> str:
        return f"{self.profile}:{self.size}"

    @classmethod
    def parse(cls, text: str) -> Target:
        """``PROFILE:SIZE`` (argparse type)."""
        profile, _, size = text.partition(":")
        known = {t.name: t for t in TARGETS}
        if text not in known:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected one of {', '.join(known)} (profile:frame size)"
            )
        return cls(profile, int(size))


TARGETS = (Target("gmr270", 512), Target("extended", 512), Target("extended", 1024))


@dataclass(frozen=True)
class Settings:
    """What a run covers and how often it samples."""

    cases: tuple[Case, ...] = CASES
    codings: tuple[str, ...] = CODINGS
    methods: tuple[str, ...] = METHODS
    targets: tuple[Target, ...] = TARGETS
    moves: int = 11  #: sun moves and haze changes per configuration, fast timing
    faithful_moves: int = 3  #: the same under faithful timing (counted in video frames)
    faithful_methods: tuple[str, ...] = METHODS  #: the methods measured in video frames
    baseline_repeats: int = 15
    naive_moves: int = 5  #: naive and incremental updates each, per case and kind
    naive_methods: tuple[str, ...] = METHODS
    frame_bench: bool = True
    quick: bool = False


FULL = Settings()
QUICK = Settings(
    # one shadow case, without sky light: the reference's dense sky-view integration takes
    # about 10 s on Jacksboro
    cases=tuple(c for c in CASES if c.key in ("illum", "eq5-mono", "case2-col", "shadow-mono")),
    codings=("paper44", "linear3"),
    methods=("cascade",),
    targets=TARGETS[:1],
    moves=2,
    faithful_moves=1,
    faithful_methods=("cascade",),
    baseline_repeats=3,
    naive_moves=1,
    naive_methods=("cascade",),
    quick=True,
)


# ------------------------------------------------------------------ scenes


class Scenes:
    """The scene of each (coding, albedo), built once (it times its own stages).

    ``spec`` is a sample (``sample:NAME``: built per coding, its photograph deshaded for the
    photo cases), a DEM (a file ``load_dem`` reads, or ``synthetic:WxH``: built per coding,
    constant albedo only) or a scene bundle (``.scene``: its own coding and albedo only).
    The shadow cases get scenes of their own, built with horizon banks (``lit``), so the
    other cases' scenes stay as they are (a shared sample scene is not given the banks).
    """

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.bundle: SceneBundle | None = None
        self.built: dict[tuple[str, str, bool], SceneBundle | str] = {}
        self.build_ms: dict[tuple[str, str, bool], float] = {}
        self._references: list[SceneBundle] = []
        if spec.endswith(".scene"):
            from station.scene.bundle import SceneBundle

            t = time.perf_counter()
            self.bundle = SceneBundle.load(spec)
            self.load_ms = (time.perf_counter() - t) * 1e3

    @property
    def sample(self) -> bool:
        return self.spec.startswith("sample:")

    def get(self, coding: str, albedo: str, lit: bool = False) -> SceneBundle | str:
        """The scene (``lit``: with horizon banks), or why there is none (a one-line reason)."""
        key = (coding, albedo, lit)
        if key not in self.built:
            self.built[key] = self._build(coding, albedo, lit)
        return self.built[key]

    def _build(self, coding: str, albedo: str, lit: bool) -> SceneBundle | str:
        from station.scene.horizon import has_horizon

        if self.bundle is not None:
            own = str(self.bundle.meta.get("orientation", ""))
            if coding not in (own, NO_CODING):
                return f"the bundle holds coding {own} only (give its DEM to compare codings)"
            if lit and not has_horizon(self.bundle.banks):
                return (
                    "the bundle has no horizon banks (build it with station scene build --horizon)"
                )
            self.build_ms[(coding, albedo, lit)] = self.load_ms
            return self.bundle
        from station.scene.bundle import build_scene, load_scene

        if albedo == "photo" and not self.sample:
            return "a DEM has no photograph to deshade: no albedo banks (photo cases need one)"
        try:
            if self.sample and not lit:  # built once per process (load_scene's cache)
                scene = load_scene(self.spec, coding=coding, albedo=albedo)
            else:
                photo = "sample" if self.sample and albedo == "photo" else None
                scene = build_scene(
                    self.spec, coding=coding, photo=photo, albedo=albedo, horizon=lit
                )
        except SceneError as exc:
            if not self.built:
                raise  # the first build: the scene itself is unusable
            return f"scene unavailable: {exc}"
        if scene.timings is not None:  # the build timed itself (a cached one too)
            self.build_ms[(coding, albedo, lit)] = scene.timings.total * 1e3
        return scene

    def reference_scene(self, scene: SceneBundle, aspect: Aspect) -> SceneBundle:
        """A scene whose float64 reference of ``aspect`` is ``scene``'s: the first one seen
        with the same DEM, normals, mask and depth (and albedo, for a photo aspect).

        The reference does not depend on the orientation coding, and the scenes of one DEM
        then share the dense sky-view integration that sky light needs (about 10 s on
        Jacksboro), done once per scene object.
        """
        a = scene.attributes
        for other in self._references:
            b = other.attributes
            same = all(
                x is not None and y is not None and np.array_equal(x, y)
                for x, y in (
                    (getattr(a, "elevation", None), getattr(b, "elevation", None)),
                    (a.normals, b.normals),
                    (a.mask, b.mask),
                    (a.depth, b.depth),
                )
            )
            cells = (scene.meta.get("geometry") or {}).get("cell") == (
                other.meta.get("geometry") or {}
            ).get("cell")
            albedo = aspect.albedo != "photo" or np.array_equal(a.albedo, b.albedo)
            if same and cells and albedo:
                return other
        self._references.append(scene)
        return scene

    def elevation(self) -> tuple[Floats, float, float] | None:
        """The DEM (elevation, cell_x, cell_y) for matplotlib's hillshade, if there is one."""
        if self.bundle is not None:
            return None
        from station.scene.dem import load_dem

        dem = load_dem(self.spec)
        return np.asarray(dem.elevation, dtype=np.float64), dem.cell_x, dem.cell_y

    def builds(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for (coding, albedo, lit), scene in self.built.items():
            if isinstance(scene, str):
                out.append(
                    dict(coding=coding, albedo=albedo, horizon=lit, build_ms=None, note=scene)
                )
                continue
            stages = scene.timings.stages if scene.timings is not None else {}
            out.append(
                dict(
                    coding=coding,
                    albedo=albedo,
                    horizon=lit,
                    build_ms=self.build_ms.get((coding, albedo, lit)),
                    stages_ms={k: v * 1e3 for k, v in stages.items()},
                    shape=list(scene.shape),
                    banks=sorted(scene.banks),
                    note="loaded from the bundle" if self.bundle is not None else "",
                )
            )
        return out


def _scene_coding(case: Case, coding: str) -> str:
    """The coding of the scene a case uses (case 2 reads no orientation bank: paper44)."""
    return coding if case.shading else "paper44"


def _configurations(s: Settings) -> Iterator[tuple[Case, str, str]]:
    """(case, coding, method) of a run; one coding ``-`` for case 2."""
    for case in s.cases:
        for coding in s.codings if case.shading else (NO_CODING,):
            for method in s.methods:
                yield case, coding, method


# ------------------------------------------------------------------ measuring updates


def _moves(first: Aspect, kind: str, count: int) -> list[Aspect]:
    """``count`` new aspects after ``first``, each a new value of the sun or the haze."""
    out = []
    for i in range(1, count + 1):
        if kind == "sun":
            assert first.sun_azimuth is not None
            out.append(first.with_(sun_azimuth=(first.sun_azimuth + AZIMUTH_STEP * i) % 360.0))
        else:
            out.append(first.with_(visibility_km=first.visibility_km * HAZE_FACTOR**i))
    return out


def _wire(reps: Sequence[UpdateReport]) -> dict[str, Any]:
    """Median wire figures of a kind of update, and its line seconds."""
    sent = [max(r.line.sent, r.line.received) for r in reps]
    return {
        "bytes": int(median([r.wire.bytes for r in reps])),
        "luts": int(median([r.wire.luts for r in reps])),
        "banks": max(r.wire.banks for r in reps),
        "passes": int(median([r.wire.passes for r in reps])),
        "commits": int(median([r.wire.commits for r in reps])),
        "line_s": {str(b): median(sent) * 10 / b for b in BAUD_RATES},
    }


def _error(station: Station, scene: SceneBundle | None = None) -> dict[str, float]:
    """RMS, p99, max and share of channel values more than 1 DN off, against float64
    (the reference of the station's aspect on ``scene``, by default the station's own)."""
    station.verify()
    frame = station.predicted_frame().astype(np.float64)
    aspect = station.aspect
    assert aspect is not None
    reference = reference_for(scene or station.scene, aspect, station.tone)
    d = np.abs(frame - reference).reshape(-1)
    return {
        "rmse": float(np.sqrt(np.mean(d * d))),
        "p99": float(np.percentile(d, 99)),
        "max": float(d.max()),
        "share_gt1": float(np.mean(d > 1.0)),
    }


def _plan(rep: UpdateReport) -> dict[str, Any]:
    p = rep.plan
    return {
        "method": p.method,
        "evaluations": list(p.evaluations),
        "passes": list(p.passes),
        "scene_banks": sorted(p.scene_banks),
        "banks_used": p.banks_used,
        "per_channel": p.per_channel,
        "display": p.display.mode.name.lower(),
        "double_buffered": p.display_sets is not None,
        "aliased": list(p.aliased),
    }


def _shadow(station: Station) -> dict[str, Any]:
    """The device's shadow mask against the exact reference, as ``station render`` reports
    it (its ``shadow``: wrong-side share, the bank and sector loaded)."""
    from station.apps.render import shadow_json

    assert station.aspect is not None and station.program is not None
    return shadow_json(station.scene, station.aspect, station.program)


def _sun_split(reps: Sequence[UpdateReport]) -> dict[str, Any]:
    """The sun moves of a shadow case that kept their banks (``within``: within the sector)
    apart from those that loaded another sector's (``across``); None for a kind not seen."""
    within = [r for r in reps if r.wire.banks == 0]
    across = [r for r in reps if r.wire.banks > 0]
    out: dict[str, Any] = {}
    for key, group in (("within", within), ("across", across)):
        out[key] = None
        if group:
            sectors = {r.plan.shadow.sector for r in group if r.plan.shadow is not None}
            out[key] = _wire(group) | {
                "moves": len(group),
                "ms": median([r.update_ms for r in group]),
                "sectors": sorted(k for k in sectors if k is not None),
            }
    return out


def _measure_fast(
    station: Station,
    first: Aspect,
    case: Case,
    moves: int,
    frame: dict[str, float],
    reference: SceneBundle | None = None,
) -> dict[str, Any]:
    """Load, error, sun moves, haze changes and a night move of one configuration; for a
    shadow case also the wrong-side share, the sun moves within and across sectors and the
    error without shadows and sky light at the same sun (``reference``: the scene whose
    reference is this one's, ``Scenes.reference_scene``)."""
    load = station.apply(first)
    row: dict[str, Any] = {
        "ok": True,
        "note": "",
        "plan": _plan(load),
        "error": _error(station, reference),
        "load_ms": load.update_ms,
        "load_bytes": load.wire.bytes,
        "load_wire": _wire([load]),
    }
    row["frame_ms"] = frame.get(
        "cascade_ms" if load.plan.cascade and row["plan"]["display"] == "live" else "fast_ms"
    )
    if case.lit:
        row["shadow"] = _shadow(station) if case.shadows else None
        row["load_banks"] = load.wire.banks
    update_ms: dict[str, float | None] = {}
    update_p99: dict[str, float | None] = {}
    update_bytes: dict[str, int | None] = {}
    wires: dict[str, Any] = {}
    last = first
    for kind in ("sun", "haze"):
        if kind == "haze" and not case.hazy:
            update_ms[kind] = update_p99[kind] = update_bytes[kind] = wires[kind] = None
            continue
        reps = [station.apply(a) for a in _moves(last, kind, moves)]
        assert station.aspect is not None
        last = station.aspect
        times = [r.update_ms for r in reps]
        update_ms[kind], update_p99[kind] = median(times), percentile(times, 99)
        wires[kind] = _wire(reps)
        update_bytes[kind] = wires[kind]["bytes"]
        wires[kind]["compile_ms"] = median([r.compile_ms for r in reps])
        wires[kind]["changes"] = sorted({r.change for r in reps})
        if kind == "sun" and case.lit:
            row["sun_sectors"] = _sun_split(reps)
    night = [station.apply(last.with_(sun_elevation=el)) for el in NIGHT]
    station.apply(last.with_(sun_azimuth=(last.sun_azimuth or 0.0) + 15.0, sun_elevation=NIGHT[1]))
    night_move = station.last_report
    assert night_move is not None
    if case.lit:  # the same configuration and sun, the paper's light: what they cost
        station.apply(first.with_(shadows=False, skylight=False))
        row["error_plain"] = _error(station)
    row.update(
        update_ms=update_ms,
        update_p99_ms=update_p99,
        update_bytes=update_bytes,
        update_wire=wires,
        night={
            "into_bytes": night[0].wire.bytes,
            "move_bytes": night_move.wire.bytes,
            "move_passes": night_move.wire.passes,
        },
    )
    return row


def _frames(dev: DeviceConnection, station: Station, aspect: Aspect) -> tuple[int, float]:
    """One update under faithful timing: video frames from the request to the new picture."""
    assert dev.video is not None
    before = dev.video.frame_number()
    rep = station.apply(aspect)
    start = before if before is not None else rep.frame
    return max(0, rep.frame - start), rep.update_ms


def _measure_faithful(
    dev: DeviceConnection, station: Station, first: Aspect, case: Case, moves: int
) -> dict[str, Any]:
    load_frames, load_ms = _frames(dev, station, first)
    frames: dict[str, float | None] = {"load": float(load_frames)}
    ms: dict[str, float | None] = {"load": load_ms}
    last = first
    for kind in ("sun", "haze"):
        if kind == "haze" and not case.hazy:
            frames[kind] = ms[kind] = None
            continue
        got = [_frames(dev, station, a) for a in _moves(last, kind, moves)]
        assert station.aspect is not None
        last = station.aspect
        frames[kind] = median([f for f, _ in got])
        ms[kind] = median([m for _, m in got])
    return {"update_frames": frames, "faithful_ms": ms}


def _device(target: Target, timing: str) -> DeviceConnection:
    dev = connect(profile=target.profile, timing=timing)
    try:
        profile = dev.link.profile
        assert profile is not None
        if (profile.width, profile.height) != (target.size, target.size):
            dev.link.reset(target.size, target.size)
    except BaseException:
        dev.close()
        raise
    return dev


def _row_head(case: Case, coding: str, method: str, target: Target) -> dict[str, Any]:
    return {
        "case": case.key,
        "case_label": case.label,
        "shadows": case.shadows,
        "skylight": case.skylight,
        "sun": list(case.sun),
        "coding": coding,
        "method": method,
        "profile": target.profile,
        "size": target.size,
    }


def _failed(row: dict[str, Any], note: str) -> dict[str, Any]:
    row.update(
        ok=False,
        note=note,
        error=None,
        update_ms={"sun": None, "haze": None},
        update_bytes={"sun": None, "haze": None},
    )
    return row


def measure_target(
    target: Target,
    s: Settings,
    scenes: Scenes,
    frame: dict[str, float],
    bar: Tracker,
    naive: list[dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Every configuration on one profile and frame size: fast timing, then faithful
    (and, given a ``naive`` list, the naive comparison on the fast device, into it)."""
    rows: list[dict[str, Any]] = []
    stations: list[tuple[dict[str, Any], SceneBundle, Aspect, Case]] = []
    with _device(target, "fast") as dev:
        for case, coding, method in _configurations(s):
            bar.note(f"{target.name} {case.key} {coding} {method}")
            row = _row_head(case, coding, method, target)
            rows.append(row)
            scene = scenes.get(_scene_coding(case, coding), case.albedo, case.lit)
            if isinstance(scene, str):
                _failed(row, scene)
                bar.advance()
                continue
            key = (_scene_coding(case, coding), case.albedo, case.lit)
            row["build_ms"] = scenes.build_ms.get(key)
            first = case.aspect(method)
            reference = scenes.reference_scene(scene, first) if case.lit else None
            try:
                station = Station(dev.link, scene, video=dev.video)
                row.update(_measure_fast(station, first, case, s.moves, frame, reference))
            except PlanError as exc:
                _failed(row, f"PlanError: {exc}")
            else:
                if method in s.faithful_methods:
                    stations.append((row, scene, first, case))
            bar.advance()
        if naive is not None:
            naive += measure_naive(dev, s, scenes, target, bar)
    with _device(target, "faithful") as dev:
        for row, scene, first, case in stations:
            bar.note(f"{target.name} {case.key} {row['coding']} {row['method']} (faithful)")
            station = Station(dev.link, scene, video=dev.video)
            row.update(_measure_faithful(dev, station, first, case, s.faithful_moves))
            bar.advance()
    return rows


# ------------------------------------------------------------------ naive updates


def _first_scene(s: Settings, scenes: Scenes, case: Case) -> tuple[str, SceneBundle | None]:
    """The first coding (paper44 first) with a scene for ``case``, and that scene."""
    for coding in sorted(s.codings, key=lambda c: c != "paper44"):
        scene = scenes.get(_scene_coding(case, coding), case.albedo, case.lit)
        if not isinstance(scene, str):
            photo = any(b.startswith("albedo_") for b in scene.banks)
            if case.albedo != "photo" or photo:
                return coding, scene
    return "", None


def measure_naive(
    dev: DeviceConnection, s: Settings, scenes: Scenes, target: Target, bar: Tracker
) -> list[dict[str, Any]]:
    """Per case and kind of update: incremental beside naive (reset, everything again).

    The two take turns on one station (an incremental move, then a naive one, each to a
    new value), so both see the same load; the time ratio is the median of the pairs'.
    """
    out: list[dict[str, Any]] = []
    for case in s.cases:
        coding, scene = _first_scene(s, scenes, case)
        if scene is None:
            continue
        for method in s.naive_methods:
            bar.note(f"naive {case.key} {method}")
            station = Station(dev.link, scene, video=dev.video)
            first = case.aspect(method)
            try:
                station.apply(first)
            except PlanError:
                continue
            for kind in ("sun", "haze") if case.hazy else ("sun",):
                inc: list[UpdateReport] = []
                naive: list[UpdateReport] = []
                for i, aspect in enumerate(_moves(first, kind, 2 * s.naive_moves)):
                    if i % 2:
                        station.invalidate()  # forget the device: reset, reload it all
                        naive.append(station.apply(aspect))
                    else:
                        inc.append(station.apply(aspect))
                inc_b = round(median([r.wire.bytes for r in inc]))
                naive_b = round(median([r.wire.bytes for r in naive]))
                out.append(
                    {
                        "case": case.key,
                        "coding": coding if case.shading else NO_CODING,
                        "method": method,
                        "profile": target.profile,
                        "size": target.size,
                        "update": kind,
                        "incremental_bytes": inc_b,
                        "naive_bytes": naive_b,
                        "bytes_ratio": naive_b / inc_b if inc_b else None,
                        "incremental_ms": median([r.update_ms for r in inc]),
                        "naive_ms": median([r.update_ms for r in naive]),
                        "ms_ratio": paired_ratio(
                            [r.update_ms for r in naive], [r.update_ms for r in inc]
                        ),
                        "incremental_passes": median([r.wire.passes for r in inc]),
                        "naive_passes": median([r.wire.passes for r in naive]),
                        "naive_banks": median([r.wire.banks for r in naive]),
                    }
                )
            bar.advance()
    return out


# ------------------------------------------------------------------ skips


def check_skips(rows: Sequence[dict[str, Any]], cases: Sequence[Case]) -> list[dict[str, Any]]:
    """The planner's skips, checked on every configuration that was built."""
    checks: dict[str, Callable[[Case, dict[str, Any]], bool | None]] = {
        "no depth bank or haze pass without haze": lambda c, r: (
            None
            if c.hazy
            else "depth" not in r["plan"]["scene_banks"]
            and not any(e.startswith("haze") for e in r["plan"]["evaluations"])
        ),
        "no albedo bank with a constant albedo": lambda c, r: (
            None
            if c.albedo != "constant"
            else not any(b.startswith("albedo") for b in r["plan"]["scene_banks"])
        ),
        "one channel when monochrome": lambda c, r: (
            None
            if not c.mono
            else not r["plan"]["per_channel"]
            and sum(b.startswith("albedo") for b in r["plan"]["scene_banks"]) <= 1
        ),
        "no orientation bank without shading (case 2)": lambda c, r: (
            None
            if c.shading
            else not {"orient", "nx", "ny", "nz", "n_hi", "n_lo"} & set(r["plan"]["scene_banks"])
        ),
        "a sun move below the fade zone sends nothing": lambda c, r: r["night"]["move_bytes"] == 0,
        "no bank reloaded by a sun move or haze change": lambda c, r: all(
            w is None or w["banks"] == 0
            for w in (
                [r["sun_sectors"]["within"], r["update_wire"]["haze"]]
                if c.lit
                else r["update_wire"].values()
            )
        ),
        "no horizon bank without shadows or sky light": lambda c, r: (
            None
            if c.lit
            else not any(
                b.startswith("horizon") or b == "skyview" for b in r["plan"]["scene_banks"]
            )
        ),
        "a sun move into another sector loads one bank": lambda c, r: (
            None
            if not c.shadows or r["sun_sectors"]["across"] is None
            else r["sun_sectors"]["across"]["banks"] == 1
        ),
    }
    by_key = {c.key: c for c in cases}
    out = []
    for name, check in checks.items():
        applies, failed = 0, []
        for r in rows:
            if not r.get("ok"):
                continue
            verdict = check(by_key[r["case"]], r)
            if verdict is None:
                continue
            applies += 1
            if not verdict:
                failed.append(row_name(r))
        out.append({"check": name, "configurations": applies, "ok": not failed, "failed": failed})
    return out


def row_name(r: dict[str, Any]) -> str:
    """A row's name in the report: case, coding, method, profile:size."""
    return f"{r['case']} {r['coding']} {r['method']} {r['profile']}:{r['size']}"


# ------------------------------------------------------------------ software baselines


def _albedo(scene: SceneBundle, aspect: Aspect) -> Floats:
    """The (H, W, 3) albedo a case's reference uses (mono: the green channel)."""
    h, w = scene.shape
    if aspect.albedo != "photo":
        return np.broadcast_to(np.asarray(aspect.albedo_colour()), (h, w, 3))
    albedo = np.asarray(scene.attributes.albedo, dtype=np.float64)
    if aspect.monochrome:
        albedo = np.repeat(albedo[..., 1:2], 3, axis=2)
    return albedo


class Float32Renderer:
    """Equations (3)-(5) directly in float32 NumPy, to 8 bits: the software baseline.

    The inputs are converted once (as a renderer would keep them); a frame is the shading,
    the haze and the tone curve, rounded to uint8.
    """

    def __init__(self, scene: SceneBundle, aspect: Aspect, tone: ToneCurve) -> None:
        a = scene.attributes
        self.mask = np.asarray(a.mask, dtype=bool)
        self.normals = np.asarray(a.normals, dtype=np.float32)
        self.albedo = _albedo(scene, aspect).astype(np.float32)
        self.depth = np.where(self.mask, a.depth, np.inf).astype(np.float32)[..., None]
        lighting = aspect.lighting()
        self.sun = np.asarray(lighting.sun, dtype=np.float32)
        self.direct = np.float32(lighting.direct)
        self.shading = aspect.shading
        atm = aspect.atmosphere()
        self.hazy = atm is not None and not atm.is_clear
        self.zk = np.asarray(atm.scattering if atm else (0.0, 0.0, 0.0), dtype=np.float32)
        horizon = atm.horizon if atm else (0.0, 0.0, 0.0)
        self.horizon = np.asarray(horizon, dtype=np.float32) * np.float32(lighting.sky)
        self.gain = np.float32(tone.gain)
        self.inv_gamma = 1.0 / tone.gamma

    def __call__(self) -> U8:
        if self.shading:
            shade = self.normals @ self.sun
            np.clip(shade, 0.0, 1.0, out=shade)
            shade *= self.direct
            lit = self.albedo * shade[..., None]
        else:
            lit = self.albedo.copy()
        lit[~self.mask] = 0.0
        if self.hazy:
            t = np.exp(self.depth * -self.zk)
            lit -= self.horizon
            lit *= t
            lit += self.horizon
        lit *= self.gain
        np.clip(lit, 0.0, 1.0, out=lit)
        if self.inv_gamma != 1.0:
            np.power(lit, np.float32(self.inv_gamma), out=lit)
        lit *= np.float32(255.0)
        out: U8 = np.rint(lit).astype(np.uint8)
        return out


def _light_source(
    elevation: Floats, cell_x: float, cell_y: float, aspect: Aspect, tone: ToneCurve
) -> Callable[[], U8]:
    """matplotlib's ``LightSource.shade`` of the DEM in grey, to 8 bits through ``tone``.

    The blend keeps the hillshade intensity alone (a grey surface): what is compared is the
    shading, which matplotlib stretches to the full 0..1 range.
    """
    from matplotlib import colormaps
    from matplotlib.colors import LightSource

    az, el = aspect.sun()
    source = LightSource(azdeg=az, altdeg=el)
    grey = colormaps["gray"]

    def intensity_only(rgb: Floats, intensity: Floats) -> Floats:
        return np.broadcast_to(intensity, rgb.shape)

    def shade() -> U8:
        rgba = source.shade(
            elevation,
            cmap=grey,
            vert_exag=1.0,
            dx=cell_x,
            dy=cell_y,
            blend_mode=intensity_only,
        )
        out: U8 = np.rint(tone.apply(np.asarray(rgba[..., :3]))).astype(np.uint8)
        return out

    return shade


def _stats(frame: U8, reference: Floats) -> dict[str, float]:
    d = np.abs(np.asarray(frame, dtype=np.float64) - reference).reshape(-1)
    return {
        "rmse": float(np.sqrt(np.mean(d * d))),
        "p99": float(np.percentile(d, 99)),
        "max": float(d.max()),
        "share_gt1": float(np.mean(d > 1.0)),
    }


def measure_baselines(s: Settings, scenes: Scenes, bar: Tracker) -> list[dict[str, Any]]:
    """Time and error of the software renderers on each case's scene and first aspect."""
    tone = ToneCurve()
    out: list[dict[str, Any]] = []
    dem = scenes.elevation()
    for case in s.cases:
        bar.note(f"baselines {case.key}")
        _, scene = _first_scene(s, scenes, case)
        if scene is None:
            continue
        aspect = case.aspect("auto")
        if case.lit:  # the float32 renderer has neither shadows nor sky light
            scene = scenes.reference_scene(scene, aspect)
        renderers: dict[str, Callable[[], object]] = {
            "float64 reference": partial(reference_for, scene, aspect, tone)
        }
        if not case.lit:
            renderers["float32 NumPy"] = Float32Renderer(scene, aspect, tone)
        lambert = case.key == "illum" and dem is not None and dem[0].shape == scene.shape
        if lambert and dem is not None:
            renderers["matplotlib LightSource.shade"] = _light_source(*dem, aspect, tone)
        samples = take_turns({k: timed(f) for k, f in renderers.items()}, s.baseline_repeats)
        ref = reference_for(scene, aspect, tone)
        for name, render in renderers.items():
            frame = render()
            if name == "float64 reference":
                frame = np.rint(np.asarray(frame)).astype(np.uint8)  # its rounding floor
            assert isinstance(frame, np.ndarray)
            out.append(
                {
                    "name": name,
                    "case": case.key,
                    "ms": median(samples[name]),
                    "p99_ms": percentile(samples[name], 99),
                    "error": _stats(frame, ref),
                    "against": "Lambert reference" if "LightSource" in name else "float64",
                }
            )
        bar.advance()
    return out


# ------------------------------------------------------------------ device frame time


def frame_times(sizes: Sequence[int], quick: bool) -> dict[str, dict[str, float]]:
    """The device's frame figures per size (``python -m devicesim.bench_frame``, a separate
    program: the station never imports the device)."""
    options = ["--sizes", *(str(n) for n in sizes), *(["--quick"] if quick else [])]
    frames = device_bench(options, "frame", FRAME_BENCH_TIMEOUT_S, "frame benchmark")
    keys = ("fast_ms", "cascade_ms", "pass_ms", "copy_ms", "float32_ms")
    return {n: {k: float(v[k]) for k in keys if k in v} for n, v in frames.items()}


# ------------------------------------------------------------------ Pareto front


def update_time(row: dict[str, Any]) -> float | None:
    """The time a row is plotted at: its sun move (case 2, which the sun leaves alone: its
    haze change)."""
    ms = row.get("update_ms") or {}
    value = ms.get("sun") if row.get("coding") != NO_CODING else ms.get("haze")
    return None if value is None else float(value)


def pareto(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows no other row beats in both update time and RMS error (fastest first)."""
    points = [
        r for r in rows if r.get("ok") and update_time(r) is not None and r.get("error") is not None
    ]
    points.sort(key=lambda r: (update_time(r), r["error"]["rmse"]))
    front: list[dict[str, Any]] = []
    best = math.inf
    for r in points:
        if r["error"]["rmse"] < best - 1e-9:
            front.append(r)
            best = r["error"]["rmse"]
    return front


def recommendations(rows: Sequence[dict[str, Any]]) -> dict[str, str | None]:
    """Which configuration to pick for what (over the shading cases)."""
    ok = [r for r in rows if r.get("ok") and r.get("error") and update_time(r) is not None]

    def pick(cands: list[dict[str, Any]], key: Callable[[dict[str, Any]], Any]) -> str | None:
        return row_name(min(cands, key=key)) if cands else None

    shaded = [r for r in ok if r["coding"] != NO_CODING and not r.get("shadows", False)]
    shaded = [r for r in shaded if not r.get("skylight", False)]
    mono = [r for r in shaded if r["case"].endswith("mono")]
    colour = [r for r in shaded if r["case"].endswith("col")]

    def balanced(r: dict[str, Any]) -> float:  # error and time equally, both on a log scale
        t = update_time(r) or 1.0
        return math.log(max(r["error"]["rmse"], 0.29)) + math.log(t)

    return {
        "fastest": pick(shaded, lambda r: update_time(r)),
        "most_accurate": pick(shaded, lambda r: (r["error"]["rmse"], update_time(r))),
        "best_mono": pick(mono, balanced),
        "best_colour": pick(colour, balanced),
    }


# ------------------------------------------------------------------ the run


def run(settings: Settings = FULL, scene: str = SOURCE) -> dict[str, Any]:
    """The whole benchmark as a JSON-ready dict (see the module docstring)."""
    t0 = time.perf_counter()
    scenes = Scenes(scene)
    first = next(_configurations(settings))  # an unusable scene fails here, at once
    got = scenes.get(_scene_coding(first[0], first[1]), "constant")
    if isinstance(got, str):
        raise SceneError(f"{scene}: {got}")
    sizes = sorted({t.size for t in settings.targets})
    frames = frame_times(sizes, settings.quick) if settings.frame_bench else {}
    configs = len(list(_configurations(settings)))
    faithful = sum(m in settings.faithful_methods for _, _, m in _configurations(settings))
    steps = (configs + faithful) * len(settings.targets) + len(settings.cases) * (
        1 + len(settings.naive_methods)
    )
    rows: list[dict[str, Any]] = []
    with progress("bench accuracy", steps) as bar:
        naive: list[dict[str, Any]] = []
        for i, target in enumerate(settings.targets):
            frame = frames.get(str(target.size), {})
            rows += measure_target(target, settings, scenes, frame, bar, None if i else naive)
        baselines = measure_baselines(settings, scenes, bar)
    by_case = {c.key: pareto([r for r in rows if r["case"] == c.key]) for c in settings.cases}
    return {
        "benchmark": "accuracy",
        "quick": settings.quick,
        "scene": scene,
        "environment": environment(),
        "sun": list(SUN),
        "low_sun": list(LOW_SUN),
        "visibility_km": VISIBILITY_KM,
        "moves": {"fast": settings.moves, "faithful": settings.faithful_moves},
        "device_frame": frames,
        "scene_builds": scenes.builds(),
        "rows": rows,
        "baselines": baselines,
        "naive": naive,
        "skips": check_skips(rows, settings.cases),
        "pareto": {k: [row_name(r) for r in front] for k, front in by_case.items()},
        "recommendations": recommendations(rows),
        "elapsed_s": time.perf_counter() - t0,
    }


# ------------------------------------------------------------------ output


def _settings(args: argparse.Namespace) -> Settings:
    s = QUICK if args.quick else FULL
    if args.case:
        known = {c.key: c for c in CASES}
        s = replace(s, cases=tuple(known[k] for k in args.case))
    if args.coding:
        s = replace(s, codings=tuple(args.coding))
    if args.method:
        methods = tuple(args.method)
        kept = tuple(m for m in s.faithful_methods if m in methods) or methods
        s = replace(s, methods=methods, naive_methods=methods, faithful_methods=kept)
    if args.target:
        s = replace(s, targets=tuple(args.target))
    if args.moves:
        s = replace(s, moves=args.moves)
    if args.skip_frame:
        s = replace(s, frame_bench=False)
    return s


def _main(args: argparse.Namespace) -> int:
    if args.replot is not None:
        try:
            report = json.loads(args.replot.read_text())
            rows_ok = isinstance(report, dict) and report.get("benchmark") == "accuracy"
        except (OSError, ValueError) as exc:
            raise StationError(f"cannot read {args.replot}: {exc}") from None
        if not rows_ok:
            raise StationError(f"{args.replot} is not a report of station bench accuracy")
    else:
        report = run(_settings(args), args.scene)
    write_json(report, args.json)
    if args.png is not None:
        from station.apps.bench.accuracy_plot import plot

        plot(report, args.png)
    from station.apps.bench.accuracy_table import format_table

    print(format_table(report))
    return 0


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``accuracy`` to the ``station bench`` subcommands."""
    p = bench_subparsers.add_parser(
        "accuracy",
        help="time per update against error, every case x coding x method x profile",
        description=(
            "Show every case of the paper x orientation coding x method x profile and frame "
            "size through a local devicesim, with fast timing (update times, wire bytes, "
            "error against the float64 reference) and faithful timing (video frames); time "
            "the software baselines and a naive update beside the incremental one; print "
            "the tables, write --json and draw --png (time per update against RMS error)."
        ),
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="CI-sized: three cases, paper44 and linear3, cascade, gmr270 at 512^2, few moves",
    )
    p.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    p.add_argument("--png", type=PNG_FILE, metavar="FILE", help="draw time against error here")
    p.add_argument(
        "--scene",
        default=SOURCE,
        metavar="FILE|sample:NAME",
        help=f"the scene (default {SOURCE}): a sample, a DEM file or synthetic:WxH (built "
        "for each coding; photo cases need a sample) or a .scene bundle (its coding only)",
    )
    p.add_argument(
        "--case",
        action="append",
        choices=[c.key for c in CASES],
        help="only this case (repeatable; default all)",
    )
    p.add_argument(
        "--coding", action="append", choices=CODINGS, help="only this coding (repeatable)"
    )
    p.add_argument(
        "--method", action="append", choices=METHODS, help="only this method (repeatable)"
    )
    p.add_argument(
        "--target",
        action="append",
        type=Target.parse,
        metavar="PROFILE:SIZE",
        help="only this profile and frame size (repeatable): " + ", ".join(t.name for t in TARGETS),
    )
    p.add_argument(
        "--moves",
        type=Integer("a number of moves in 1..200", 1, 200),
        help="sun moves and haze changes per configuration (default 11, quick 3)",
    )
    p.add_argument("--skip-frame", action="store_true", help="no device frame benchmark")
    p.add_argument(
        "--replot",
        type=Path,
        metavar="FILE",
        help="measure nothing: print the tables and draw --png from a saved --json report",
    )
    p.set_defaults(func=_main)
