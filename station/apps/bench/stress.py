"""``station bench stress``: the inputs where numerics break, through the device.

A matrix of cases, each one scene, coding, method and aspect rendered by the display
processor's model (``dpmodel``, its staged engine, in this process: the large sweeps) or by
a device over the pty (``station.transport.connect``: a sample of every axis), and checked:

- ``nan_or_inf``: a non-finite value reached a LUT builder (the builders clip NaN to 0, so
  it would otherwise go unseen) or the float64 reference;
- ``unplanned_saturation``: pixels whose ALU result was clipped although no input held the
  LUT extreme the compiler uses to force a clip (sky, exact zero); a linear shading's clip
  to the bottom is its ``max(0, S.N)`` and counts as planned (counted per pass by the
  staged engine, ``dpmodel.reference.ReferenceEngine.saturation``);
- ``error``: RMS, p99 and max against the float64 reference, within the coding's bound
  (``station.scene.codings.ERROR_BOUND_DN``);
- ``monotone``: the physics' monotonicities on device frames, within 1 DN: a lower
  visibility moves every pixel toward the horizon colour; over flat terrain a higher sun is
  never darker; a sun below the direct-light fade zone gives the night frame (that of a sun
  at -90 degrees); an azimuth and the same azimuth plus or minus 360 give the same frame.

Inputs the station refuses (a 2x2 DEM, an elevation of 1e30, a date before 1900) are cases
too: ``ok`` when the refusal is a station error or an input's own check, in one line that
names what the case varies (``handled``). Terrain beyond what a coding is made for (a polar
grid whose cells are 0.2 m wide) may exceed the coding's bound when the render says so
(``warned``). The pty sample renders as ``station render`` does; its frame, verified by the
device's CRC, must equal the in-process one bit for bit.

Output: JSON (``cases``, ``worst`` per axis, ``heat``), a table of the worst cases and a PNG
of the RMS error over (sun azimuth, elevation) per coding and over visibility.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from dpmodel import Device
from dpmodel.reference import ReferenceEngine, Saturation
from protocol import commands as c
from protocol.profile import Profile, get_profile
from station.apps.arguments import JSON_FILE, PNG_FILE
from station.apps.bench.harness import environment, table, write_json
from station.aspect import Aspect
from station.compiler import luts as L
from station.compiler.build import compile_aspect, frame_for
from station.compiler.diff import DeviceMirror, diff_step
from station.compiler.metrics import error_stats
from station.compiler.program import DeviceProgram, ProcessorConfig, Step
from station.controller import Station, reference_for
from station.errors import StationError
from station.physics.atmosphere import DEFAULT_HORIZON, Atmosphere
from station.physics.lighting import DIRECT_FADE
from station.physics.tone import ToneCurve

if TYPE_CHECKING:
    from station.scene.bundle import SceneBundle

__all__ = [
    "AXES",
    "CODINGS",
    "METHODS",
    "Case",
    "add_parser",
    "error_bound",
    "format_table",
    "run",
    "run_program",
]

U8 = npt.NDArray[np.uint8]
Floats = npt.NDArray[np.float64]

AXES = ("sun", "date", "visibility", "depth", "albedo", "haze_colour", "dem")
CODINGS = ("paper44", "palette", "linear3", "pair88")
METHODS = ("multipass", "cascade")
MONOTONE_DN = 1.0  #: slack of every monotonicity check (the output's rounding)
SIDE = 48  #: rows and columns of the synthetic scenes (small: the staged engine, many cases)
CELL_M = 30.0

#: Sun elevations of the sweep: the extremes, and the fade zone of the direct light in
#: quarter degrees.
ELEVATIONS = (
    -90.0,
    -10.0,
    *(DIRECT_FADE[0] + 0.25 * k for k in range(int((DIRECT_FADE[1] - DIRECT_FADE[0]) / 0.25) + 1)),
    5.0,
    45.0,
    89.99,
    90.0,
)
AZIMUTHS = tuple(float(a) for a in range(0, 360, 30))
#: Azimuths that must give the frame of their value modulo 360.
WRAPPED = {-30.0: 330.0, 360.0: 0.0, 720.0: 0.0, -360.0: 0.0}
VISIBILITIES_KM = (
    math.inf,
    1000.0,
    100.0,
    10.0,
    1.0,
    0.1,
    0.01,
    0.001,
    5e-324,
)


def error_bound(coding: str) -> float:
    """The RMS error (DN) a frame of ``coding`` must stay within (the render's warning)."""
    from station.scene.codings import ERROR_BOUND_DN

    return float(ERROR_BOUND_DN[coding])


# ------------------------------------------------------------------ running a program


class _CountingDevice(Device):
    """The staged device model that also counts the ALU clips of each evaluation."""

    def __init__(self, profile: Profile) -> None:
        super().__init__(profile, engine="staged", threads=1)
        self._counter = ReferenceEngine()

    def clips(self, processor: int) -> dict[int, Saturation]:
        """What evaluating ``processor`` now (on the live state) clips, per processor."""
        return self._counter.saturation(self._state, processor)


@dataclass(frozen=True)
class Clip:
    """The clipped pixels of one evaluation of a processor in a program."""

    label: str
    saturation: Saturation

    @property
    def unplanned(self) -> int:
        """Clips no guard forced; a linear shading's bottom clip is its ``max(0, S.N)``."""
        linear = self.label in ("shade", "final")
        s = self.saturation
        return s.high_unforced + (0 if linear else s.low_unforced)


def run_program(program: DeviceProgram, profile: Profile) -> tuple[U8, list[Clip]]:
    """Run ``program`` on a fresh staged device model: the displayed frame (H, W, 3) of
    the program's region and the ALU clips of every pass and of the live display."""
    dev = _CountingDevice(profile.with_size(program.frame[1], program.frame[0]))
    mirror = DeviceMirror.after_reset(dev.profile)
    clips: list[Clip] = []
    for idx, data in program.banks.items():
        dev.execute(c.LoadBank(idx, 0, np.ascontiguousarray(data).tobytes()))
    prog = program.on_display_set(0) if program.display_sets is not None else program

    def count(step: Step, processor: int) -> None:
        for p, sat in dev.clips(processor).items():
            cfg = step.processors.get(p)
            clips.append(Clip(cfg.label if cfg is not None else f"p{p}", sat))

    for step in prog.steps:
        whole = Step({p: _whole(cfg) for p, cfg in step.processors.items()}, step.passes)
        for command in diff_step(whole, mirror, display=False).commands:
            mirror.apply(command)
            dev.execute(command)
        dev.execute(c.Commit())
        for spec in step.passes:
            count(step, spec.processor)
            dev.execute(c.TriggerPass(spec.processor))
    final = Step({}, [], prog.display)
    for command in diff_step(final, mirror).commands:
        dev.execute(command)
    dev.execute(c.Commit())
    if prog.display.mode == c.DisplayMode.LIVE:
        count(prog.steps[-1], prog.display.processor)
    h, w = program.region
    frame = np.ascontiguousarray(dev.frame()[:h, :w])
    dev.close()
    return frame, clips


def _whole(cfg: ProcessorConfig) -> ProcessorConfig:
    """``cfg`` with every LUT entry cared for: a fresh device takes whole LUTs in a few
    commands (the entries no pixel reaches change no frame)."""
    every_in = tuple(np.ones_like(care) for care in cfg.care_in)
    return replace(
        cfg, care_in=(every_in[0], every_in[1]), care_out=np.ones_like(cfg.care_out), _sig=None
    )


@contextmanager
def _lut_probe() -> Iterator[list[str]]:
    """Record every non-finite value handed to a LUT builder's final rounding (where NaN
    would silently become 0) while the block runs."""
    seen: list[str] = []
    to_lut, to_uint8 = L.Datapath.to_lut, L.to_uint8

    def checked_lut(self: L.Datapath, x: npt.ArrayLike) -> npt.NDArray[np.int16]:
        if not np.isfinite(np.asarray(x, dtype=np.float64)).all():
            seen.append("input LUT")
        return to_lut(self, x)

    def checked_uint8(x: npt.ArrayLike) -> U8:
        if not np.isfinite(np.asarray(x, dtype=np.float64)).all():
            seen.append("output LUT")
        return to_uint8(x)

    # An instrument for this run only: the two functions every LUT value passes through.
    L.Datapath.to_lut = checked_lut  # type: ignore[method-assign]
    L.to_uint8 = checked_uint8
    try:
        yield seen
    finally:
        L.Datapath.to_lut = to_lut  # type: ignore[method-assign]
        L.to_uint8 = to_uint8


# ------------------------------------------------------------------ scenes


def _hill(n: int = SIDE) -> Floats:
    """A smooth hill with a gentle ridge, metres."""
    y, x = np.mgrid[0:n, 0:n].astype(np.float64) / n
    z = 400.0 * np.exp(-((x - 0.45) ** 2 + (y - 0.55) ** 2) / 0.08)
    out: Floats = z + 80.0 * np.sin(6.0 * x + 2.0 * y) + 500.0
    return out


def _dems() -> dict[str, Callable[[], Any]]:
    """The DEM axis: name -> raw grid (what a user's file would hold)."""
    rng = np.random.default_rng(1982)
    n = SIDE

    def holes(share: float) -> Floats:
        z = _hill()
        z[rng.random(z.shape) < share] = np.nan
        return z

    def cliff() -> Floats:
        z = _hill()
        z[:, n // 2 :] += 5000.0
        return z

    def spike() -> Floats:
        z = _hill()
        z[n // 3, n // 3] += 5000.0
        return z

    return {
        "hill": _hill,
        "flat": lambda: np.zeros((n, n)),
        "constant": lambda: np.full((n, n), 1234.5),
        "cliff": cliff,
        "spike": spike,
        "holes10": lambda: holes(0.10),
        "holes99": lambda: holes(0.99),
        "row1xN": lambda: _hill()[:1],
        "colNx1": lambda: _hill()[:, :1],
        "2x2": lambda: _hill()[:2, :2],
        "pm32767": lambda: np.clip((_hill() - 700.0) * 200.0, -32767, 32767),
        "1e30": lambda: _hill() * 1e27,
        "int16": lambda: _hill().astype(np.int16),
        "uint8": lambda: np.clip(_hill() - 400.0, 0, 255).astype(np.uint8),
        "bool": lambda: _hill() > 600.0,
        "polar89.9": lambda: ("polar", _hill(), 89.5, 89.9),
        "polar90": lambda: ("polar", _hill(), 89.9, 90.0),
        "south-polar": lambda: ("polar", _hill(), -90.0, -89.6),
    }


def _write_dem(folder: Path, name: str, raw: Any) -> Path:
    """The raw grid as a file a user would give (``.npy``; ``.npz`` with its geography)."""
    if isinstance(raw, tuple) and raw and raw[0] == "polar":
        _, z, lat0, lat1 = raw
        path = folder / f"{name}.npz"
        np.savez(
            path,
            elevation=z,
            dx=0.001,
            dy=(lat1 - lat0) / z.shape[0],
            xmin=10.0,
            xmax=10.0 + 0.001 * z.shape[1],
            ymin=lat0,
            ymax=lat1,
        )
        return path
    path = folder / f"{name}.npy"
    np.save(path, np.asarray(raw))
    return path


class _Scenes:
    """Scene bundles by (DEM, coding, photo, depth), built once per run."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.raw = _dems()
        self._cache: dict[tuple[str, str, bool, str], SceneBundle | StationError] = {}
        self.build_s: dict[str, float] = {}

    def get(
        self, dem: str, coding: str, photo: bool = False, depth: str = "plan"
    ) -> SceneBundle | StationError:
        key = (dem, coding, photo, depth)
        if key not in self._cache:
            t0 = time.perf_counter()
            try:
                self._cache[key] = self._build(*key)
            except StationError as exc:
                self._cache[key] = exc
            self.build_s[f"{dem}/{coding}"] = time.perf_counter() - t0
        return self._cache[key]

    def _build(self, dem: str, coding: str, photo: bool, depth: str) -> SceneBundle:
        from station.scene.bundle import SceneBundle, build_scene
        from station.scene.codings import AlbedoCoding, DepthCoding
        from station.scene.dem import load_dem

        if (dem, coding, False, "plan") != (dem, coding, photo, depth):
            base = self.get(dem, coding)
            if isinstance(base, StationError):
                raise base
        else:
            path = _write_dem(self.folder, dem, self.raw[dem]())
            return build_scene(load_dem(str(path), cell_size=CELL_M), coding=coding)
        attrs, banks, codings = base.attributes, dict(base.banks), dict(base.codings)
        h, w = attrs.shape
        if photo:
            rng = np.random.default_rng(7)
            albedo = np.round(np.clip(0.1 + 0.8 * rng.random((h, w, 3)), 0, 1) * 255) / 255
            albedo[h // 2 : h // 2 + 3] = 0.0  # a black road: albedo 0
            albedo[:3, -3:] = 1.0  # full albedo
            for k, ch in enumerate("rgb"):
                ac = AlbedoCoding(ch)
                banks[f"albedo_{ch}"] = ac.encode(albedo[..., k])
                codings[f"albedo_{ch}"] = ac
            attrs = replace(attrs, albedo=albedo)
        if depth == "far":  # 1 km in front to 1000 km at the back, as a far perspective
            y = np.mgrid[0:h, 0:w][0] / max(h - 1, 1)
            d = 1000.0 * 1000.0**y
            dc = DepthCoding.fit(d, attrs.mask)
            banks["depth"], codings["depth"] = dc.encode(d, attrs.mask), dc
            attrs = replace(attrs, depth=d)
        meta = dict(base.meta)
        return SceneBundle(attributes=attrs, banks=banks, codings=codings, meta=meta)


# ------------------------------------------------------------------ cases


@dataclass(frozen=True)
class Case:
    """One cell of the matrix."""

    name: str
    axis: str
    dem: str
    coding: str
    aspect: Aspect | Callable[[], Aspect]  #: a callable when building it is part of the test
    photo: bool = False
    depth: str = "plan"
    group: str | None = None  #: cases checked against each other (monotonicity)
    order: float = 0.0  #: position in the group
    pty: bool = False  #: also through a device over the pty
    heat: tuple[float, float] | None = None  #: (azimuth, elevation) of the sun heat map
    terms: str | None = None  #: what a refusal must speak of to count as handled
    #: terrain beyond what the coding is made for (near-vertical cells): an error above the
    #: bound is handled by the render's warning, and reported as ``warned``
    warn_ok: bool = False

    @property
    def profile(self) -> str:
        return "extended" if self.coding == "pair88" else "gmr270"


def _sun_cases(quick: bool) -> list[Case]:
    out: list[Case] = []
    azimuths = AZIMUTHS[::3] if quick else AZIMUTHS
    elevations = (-90.0, -10.0, -1.0, 0.0, 1.0, 2.0, 45.0, 90.0) if quick else ELEVATIONS
    codings = CODINGS
    for coding in codings:
        for method in METHODS:
            photo = method == "multipass"  # the multipass chain multiplies by the albedo
            for az in azimuths:
                for el in elevations:
                    a = Aspect(
                        sun_azimuth=az,
                        sun_elevation=el,
                        method=method,
                        albedo=("photo" if photo else "constant"),
                        monochrome=photo and coding == "linear3",  # colour needs 10 banks
                    )
                    out.append(
                        Case(
                            f"sun az={az:g} el={el:g} {coding}/{method}",
                            "sun",
                            "hill",
                            coding,
                            a,
                            photo=photo,
                            group=f"night:{coding}:{method}:{az:g}",
                            order=el,
                            pty=(az, el) == (azimuths[1], 45.0) and method == "cascade",
                            heat=(az, el) if method == "cascade" else None,
                        )
                    )
            for same in sorted(set(WRAPPED.values())):
                group = f"wrap:{coding}:{method}:{same:g}"
                for az in (same, *(k for k, v in WRAPPED.items() if v == same)):
                    out.append(
                        Case(
                            f"sun az={az:g} el=30 {coding}/{method}",
                            "sun",
                            "hill",
                            coding,
                            Aspect(sun_azimuth=az, sun_elevation=30.0, method=method),
                            group=group,
                            order=0.0 if az == same else 1.0,
                        )
                    )
            if quick and method == "cascade":
                continue
            for el in elevations:  # over flat terrain a higher sun is never darker
                out.append(
                    Case(
                        f"flat sun el={el:g} {coding}/{method}",
                        "sun",
                        "flat",
                        coding,
                        Aspect(
                            sun_azimuth=135.0, sun_elevation=el, method=method, visibility_km=20.0
                        ),
                        group=f"rising:{coding}:{method}",
                        order=el,
                    )
                )
    return out


def _date_cases(quick: bool) -> list[Case]:
    """Dates 1800-2200, polar day and night, leap days: the sun from time and place."""
    places = [
        ("1800-01-01T12:00", 47.0, 8.0),
        ("2200-12-31T12:00", 47.0, 8.0),
        ("2024-02-29T10:00", 36.7, -84.4),
        ("2100-02-28T23:59", 36.7, -84.4),  # 2100 is not a leap year
        ("2024-06-21T00:00", 78.2, 15.6),  # polar day at midnight
        ("2024-12-21T12:00", 78.2, 15.6),  # polar night at noon
        ("2024-03-20T12:00", 90.0, 0.0),
        ("2024-09-23T00:00", -90.0, 359.9),
    ]
    if quick:
        places = places[:1] + places[4:6]
    out = []
    for coding in ("paper44", "linear3") if quick else CODINGS:
        for when, lat, lon in places:
            t = datetime.fromisoformat(when).replace(tzinfo=UTC)
            out.append(
                Case(
                    f"date {when} lat={lat:g} lon={lon:g} {coding}",
                    "date",
                    "hill",
                    coding,
                    Aspect(time=t, lat=lat, lon=lon, visibility_km=30.0),
                    pty=when.startswith("2024-06-21") and coding == "paper44",
                    terms="year",
                )
            )
    return out


def _visibility_cases(quick: bool) -> list[Case]:
    out = []
    vis = VISIBILITIES_KM[::2] if quick else VISIBILITIES_KM
    for coding in CODINGS:
        for method in METHODS if not quick else ("cascade",):
            for photo in (False, True):
                for v in vis:

                    def aspect(
                        v: float = v,
                        method: str = method,
                        photo: bool = photo,
                        coding: str = coding,
                    ) -> Aspect:
                        return Aspect(
                            sun_azimuth=200.0,
                            sun_elevation=35.0,
                            visibility_km=v,
                            method=method,
                            albedo="photo" if photo else "constant",
                            monochrome=photo and coding == "linear3",  # 10 banks in colour
                        )

                    out.append(
                        Case(
                            f"visibility {v:g} km {'photo' if photo else 'constant'} "
                            f"{coding}/{method}",
                            "visibility",
                            "hill",
                            coding,
                            aspect,
                            photo=photo,
                            group=f"vis:{coding}:{method}:{photo}",
                            order=-v,
                            pty=v == 1.0 and coding == "linear3" and photo,
                            terms="visibility",
                        )
                    )
    return out


def _depth_cases(quick: bool) -> list[Case]:
    out = []
    vis = (1000.0, 100.0, 10.0, 1.0) if not quick else (100.0, 1.0)
    for coding in CODINGS:
        for v in vis:
            out.append(
                Case(
                    f"depth 1-1000 km, visibility {v:g} km {coding}",
                    "depth",
                    "hill",
                    coding,
                    Aspect(sun_azimuth=100.0, sun_elevation=20.0, visibility_km=v),
                    depth="far",
                    group=f"far:{coding}",
                    order=-v,
                    pty=v == 100.0 and coding == "palette",
                )
            )
    return out


def _albedo_cases(quick: bool) -> list[Case]:
    out = []
    colours = [(0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (1.0, 0.0, 0.5)]
    for coding in CODINGS:
        for colour in colours:
            for v in (math.inf, 5.0):
                out.append(
                    Case(
                        f"albedo {colour} visibility {v:g} {coding}",
                        "albedo",
                        "hill",
                        coding,
                        Aspect(
                            sun_azimuth=300.0, sun_elevation=40.0, colour=colour, visibility_km=v
                        ),
                        pty=colour == (0.0, 0.0, 0.0) and coding == "pair88" and v == 5.0,
                    )
                )
        if not quick:
            out.append(
                Case(
                    f"albedo photo (0 and 1 inside) monochrome {coding}",
                    "albedo",
                    "hill",
                    coding,
                    Aspect(
                        sun_azimuth=300.0,
                        sun_elevation=40.0,
                        albedo="photo",
                        monochrome=True,
                        visibility_km=5.0,
                    ),
                    photo=True,
                )
            )
    return out


def _haze_colour_cases(quick: bool) -> list[Case]:
    """Horizon colours at the extremes: through the atmosphere the aspect makes, replaced."""
    out = []
    for coding in ("paper44", "linear3") if quick else CODINGS:
        for horizon in ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (1.0, 0.0, 0.0)):
            out.append(
                Case(
                    f"haze colour {horizon} {coding}",
                    "haze_colour",
                    "hill",
                    coding,
                    _Hazed(
                        sun_azimuth=60.0, sun_elevation=25.0, visibility_km=2.0, horizon=horizon
                    ),
                    order=sum(horizon),
                    pty=horizon == (1.0, 1.0, 1.0) and coding == "paper44",
                )
            )
    return out


def _dem_cases(quick: bool) -> list[Case]:
    out = []
    names = list(_dems())
    for name in names:
        for coding in CODINGS if not quick or name in ("cliff", "spike") else ("paper44",):
            out.append(
                Case(
                    f"dem {name} {coding}",
                    "dem",
                    name,
                    coding,
                    Aspect(sun_azimuth=315.0, sun_elevation=45.0, visibility_km=50.0),
                    pty=name == "cliff" and coding == "paper44",
                    terms="dem",
                    warn_ok=name.startswith(("polar", "south-polar")),
                )
            )
    return out


def cases(quick: bool) -> list[Case]:
    """The whole matrix (``quick``: a sample of every axis)."""
    return [
        *_sun_cases(quick),
        *_date_cases(quick),
        *_visibility_cases(quick),
        *_depth_cases(quick),
        *_albedo_cases(quick),
        *_haze_colour_cases(quick),
        *_dem_cases(quick),
    ]


@dataclass(frozen=True)
class _Hazed(Aspect):
    """An aspect whose haze has another horizon colour (the operator's tools cannot set one
    yet; the datapath must take any in 0..1)."""

    horizon: tuple[float, float, float] = DEFAULT_HORIZON

    def atmosphere(self) -> Atmosphere | None:
        atm = super().atmosphere()
        return None if atm is None else replace(atm, horizon=self.horizon)


# ------------------------------------------------------------------ one case


@dataclass
class Result:
    """What one case gave (``frame`` is kept for the monotonicity checks, not written)."""

    case: Case
    ok: bool = True
    handled: str | None = None  #: the refusal, when the station refused the input
    nan_or_inf: bool = False
    unplanned_saturation: int = 0
    saturation: dict[str, int] = field(default_factory=dict)
    error: dict[str, float] | None = None
    bound: float | None = None
    monotone: bool | None = None
    monotone_note: str | None = None
    warned: bool = False  #: above the bound, which the render warns of (``Case.warn_ok``)
    pty: bool | None = None  #: the pty device showed the same frame (None: not tried)
    problems: list[str] = field(default_factory=list)
    frame: U8 | None = None
    horizon_dn: Floats | None = None
    ms: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.case.name,
            "axis": self.case.axis,
            "dem": self.case.dem,
            "coding": self.case.coding,
            "ok": self.ok,
            "handled": self.handled,
            "nan_or_inf": self.nan_or_inf,
            "unplanned_saturation": self.unplanned_saturation,
            "saturation": self.saturation,
            "error": self.error,
            "bound_rmse": self.bound,
            "monotone": self.monotone,
            "monotone_note": self.monotone_note,
            "warned": self.warned,
            "pty": self.pty,
            "problems": self.problems,
            "ms": round(self.ms, 2),
        }


def _aspect(case: Case) -> Aspect:
    a = case.aspect
    return a if isinstance(a, Aspect) else a()


def _horizon_dn(aspect: Aspect, tone: ToneCurve) -> Floats | None:
    atm = aspect.atmosphere()
    if atm is None:
        return None
    sky = aspect.lighting().sky
    dn: Floats = tone.apply(np.asarray(atm.horizon) * sky)
    return dn


def _small_frame(scene: SceneBundle, profile: Profile) -> Profile:
    """The profile at the scene's own size (the staged engine's cost is per pixel)."""
    frame_for(scene, profile)  # refuses a scene larger than any frame of the profile
    h, w = scene.shape
    return profile.with_size(w, h)


def run_case(case: Case, scenes: _Scenes, tone: ToneCurve) -> Result:
    """Compile, run on the staged device model and check one case."""
    res = Result(case)
    t0 = time.perf_counter()
    try:
        aspect = _aspect(case)
        scene = scenes.get(case.dem, case.coding, case.photo, case.depth)
        if isinstance(scene, StationError):
            raise scene
        profile = _small_frame(scene, get_profile(case.profile))
        with _lut_probe() as seen:
            program = compile_aspect(scene, profile, aspect, tone)
        frame, clips = run_program(program, profile)
        ref = reference_for(scene, aspect, tone)
    except (StationError, ValueError) as exc:
        res.handled = f"{type(exc).__name__}: {exc}"
        res.ms = (time.perf_counter() - t0) * 1e3
        return res
    res.nan_or_inf = bool(seen) or not bool(np.isfinite(ref).all())
    if res.nan_or_inf:
        res.problems.append(f"non-finite values: {', '.join(sorted(set(seen))) or 'reference'}")
    for clip in clips:
        s = clip.saturation
        res.saturation[clip.label] = res.saturation.get(clip.label, 0) + s.high + s.low
        res.unplanned_saturation += clip.unplanned
    if res.unplanned_saturation:
        res.problems.append(f"{res.unplanned_saturation} pixels clipped by the ALU unplanned")
    err = error_stats(frame, ref)
    res.error = {**err.to_json(), "share_gt1": round(float(np.mean(np.abs(frame - ref) > 1)), 4)}
    res.bound = error_bound(case.coding) if aspect.shading else None
    if res.bound is not None and err.rmse > res.bound and case.warn_ok:
        res.warned = True
    elif res.bound is not None and err.rmse > res.bound:
        res.problems.append(f"RMS {err.rmse:.2f} DN above the bound {res.bound:g}")
    res.frame = frame
    res.horizon_dn = _horizon_dn(aspect, tone)
    res.ms = (time.perf_counter() - t0) * 1e3
    return res


def _handled_well(res: Result) -> bool:
    """A refusal is handled when it is a station error or an input's own check (one line),
    and speaks of what the case varies (``Case.terms``)."""
    if res.handled is None:
        return False
    kind, _, message = res.handled.partition(": ")
    terms = res.case.terms
    return kind in _REFUSALS and (terms is None or terms in message.lower())


_REFUSALS = {"SceneError", "PlanError", "StationError", "ValueError"}


# ------------------------------------------------------------------ monotonicity


def _check_groups(results: Sequence[Result]) -> None:
    """Set ``monotone`` on every case of a group (see the module docstring)."""
    groups: dict[str, list[Result]] = {}
    for r in results:
        if r.case.group is not None and r.frame is not None:
            groups.setdefault(r.case.group, []).append(r)
    for key, members in groups.items():
        kind = key.split(":")[0]
        members.sort(key=lambda r: r.case.order)
        if kind == "night":
            _night(members)
        elif kind == "rising":
            for lo, hi in zip(members, members[1:], strict=False):
                _verdict(hi, _darker(lo, hi), f"darker than at el={lo.case.order:g}")
        elif kind in ("vis", "far"):
            for clear, hazy in zip(members, members[1:], strict=False):
                _verdict(
                    hazy, _away(clear, hazy), f"further from the horizon than {clear.case.name}"
                )
        elif kind == "wrap":
            first = members[0]
            for other in members[1:]:
                assert first.frame is not None and other.frame is not None
                same = bool(np.array_equal(first.frame, other.frame))
                _verdict(other, 0 if same else 1, f"differs from {first.case.name}")


def _verdict(res: Result, bad: int, what: str) -> None:
    if res.monotone is False:
        return
    res.monotone = bad == 0
    if bad:
        res.monotone_note = f"{bad} pixels {what}"
        res.problems.append(res.monotone_note)


def _darker(lo: Result, hi: Result) -> int:
    assert lo.frame is not None and hi.frame is not None
    d = hi.frame.astype(np.int16) - lo.frame.astype(np.int16)
    return int(np.any(d < -MONOTONE_DN, axis=-1).sum())


def _away(clear: Result, hazy: Result) -> int:
    """Pixels the hazier frame shows further from the horizon colour than the clearer one."""
    assert clear.frame is not None and hazy.frame is not None and hazy.horizon_dn is not None
    h = hazy.horizon_dn
    a = np.abs(clear.frame.astype(np.float64) - h)
    b = np.abs(hazy.frame.astype(np.float64) - h)
    return int(np.any(b > a + MONOTONE_DN, axis=-1).sum())


def _night(members: list[Result]) -> None:
    """Below the fade zone every frame is the night frame (the sun at -90 degrees)."""
    night = members[0]
    assert night.frame is not None
    for r in members:
        assert r.frame is not None
        if r.case.order < DIRECT_FADE[0]:
            d = np.abs(r.frame.astype(np.int16) - night.frame.astype(np.int16))
            _verdict(r, int(np.any(d > MONOTONE_DN, axis=-1).sum()), "differ from the night frame")


# ------------------------------------------------------------------ the pty sample


def _through_pty(results: Sequence[Result], scenes: _Scenes, tone: ToneCurve) -> None:
    """Render the sampled cases on a device over the pty (one per profile), as ``station
    render`` does: the device's frame, verified by its CRC, must be the in-process one."""
    from station.transport.connect import connect

    by_profile: dict[str, list[Result]] = {}
    for r in results:
        if r.case.pty and r.frame is not None:
            by_profile.setdefault(r.case.profile, []).append(r)
    for name, members in by_profile.items():
        with connect(None, profile=name) as device:
            for r in members:
                scene = scenes.get(r.case.dem, r.case.coding, r.case.photo, r.case.depth)
                assert not isinstance(scene, StationError) and r.frame is not None
                station = Station(device.link, scene, tone)
                station.apply(_aspect(r.case))
                station.verify()  # the device's frame CRC is that of the station's shadow
                shown = station.predicted_frame()
                r.pty = bool(np.array_equal(shown, r.frame))
                if not r.pty:
                    n = int(np.any(shown != r.frame, axis=-1).sum())
                    r.problems.append(f"the pty device's frame differs in {n} pixels")


# ------------------------------------------------------------------ the whole run


def _finish(res: Result) -> None:
    if res.handled is not None:
        res.ok = _handled_well(res)
        if not res.ok:
            res.problems.append(f"refused obscurely: {res.handled}")
        return
    res.ok = not res.problems


def worst(results: Sequence[Result]) -> dict[str, dict[str, Any]]:
    """Per axis: the case of the largest RMS relative to its bound, and the counts."""
    out: dict[str, dict[str, Any]] = {}
    for axis in AXES:
        members = [r for r in results if r.case.axis == axis]
        if not members:
            continue
        rated = [(r.error["rmse"] / r.bound, r) for r in members if r.error and r.bound]
        top = max(rated, key=lambda pair: pair[0])[1] if rated else None
        out[axis] = {
            "cases": len(members),
            "failed": sum(not r.ok for r in members),
            "refused": sum(r.handled is not None for r in members),
            "warned": sum(r.warned for r in members),
            "worst": top.case.name if top else None,
            "error": top.error if top else None,
            "bound_rmse": top.bound if top else None,
            "max_unplanned_saturation": max(r.unplanned_saturation for r in members),
        }
    return out


def run(quick: bool = False, progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The matrix, its checks and the summary (the JSON report)."""
    tone = ToneCurve()
    t0 = time.perf_counter()
    matrix = cases(quick)
    with tempfile.TemporaryDirectory(prefix="stress-") as tmp:
        scenes = _Scenes(Path(tmp))
        results = []
        for i, case in enumerate(matrix):
            results.append(run_case(case, scenes, tone))
            if progress is not None:
                progress(i + 1, len(matrix))
        _check_groups(results)
        t_pty = time.perf_counter()
        _through_pty(results, scenes, tone)
        pty_s = time.perf_counter() - t_pty
    for r in results:
        _finish(r)
    report: dict[str, Any] = {
        "quick": quick,
        "cases": [r.to_json() for r in results],
        "worst": worst(results),
        "heat": _heat(results),
        "ok": all(r.ok for r in results),
        "seconds": {"total": round(time.perf_counter() - t0, 2), "pty": round(pty_s, 2)},
        "environment": environment(),
    }
    return report


def _heat(results: Sequence[Result]) -> dict[str, Any]:
    """RMS error over (sun azimuth, elevation) per coding, and over visibility."""
    sun: dict[str, dict[str, Any]] = {}
    for r in results:
        if r.case.heat is None or r.error is None:
            continue
        az, el = r.case.heat
        grid = sun.setdefault(r.case.coding, {"azimuth": [], "elevation": [], "rmse": {}})
        if az not in grid["azimuth"]:
            grid["azimuth"].append(az)
        if el not in grid["elevation"]:
            grid["elevation"].append(el)
        grid["rmse"][f"{az:g},{el:g}"] = r.error["rmse"]
    vis: dict[str, dict[str, float]] = {}
    for r in results:
        if r.case.axis == "visibility" and r.error is not None and not r.case.photo:
            v = _aspect(r.case).visibility_km
            vis.setdefault(r.case.coding, {})[f"{v:g}"] = r.error["rmse"]
    return {"sun": sun, "visibility": vis}


def format_table(report: dict[str, Any], limit: int = 12) -> str:
    """The worst case of every axis, then the worst cases overall (RMS over bound)."""
    rows = [
        [
            axis,
            w["cases"],
            w["failed"],
            w["refused"],
            w["worst"] or "-",
            w["error"]["rmse"] if w["error"] else None,
            w["error"]["max"] if w["error"] else None,
            w["bound_rmse"],
            w["max_unplanned_saturation"],
        ]
        for axis, w in report["worst"].items()
    ]
    parts = [
        table(
            [
                "axis",
                "cases",
                "failed",
                "refused",
                "worst case",
                "RMS",
                "max",
                "bound",
                "unpl. sat.",
            ],
            rows,
            title="station bench stress: worst case per axis (DN against the float64 reference)",
            align="lrrrlrrrr",
        )
    ]
    rated = [c for c in report["cases"] if c["error"] and c["bound_rmse"]]
    rated.sort(key=lambda c: -c["error"]["rmse"] / c["bound_rmse"])
    parts.append(
        table(
            ["case", "RMS", "p99", "max", "bound", "note"],
            [
                [
                    c["name"],
                    c["error"]["rmse"],
                    c["error"]["p99"],
                    c["error"]["max"],
                    c["bound_rmse"],
                    "warned" if c["warned"] else "",
                ]
                for c in rated[:limit]
            ],
            title=f"the {min(limit, len(rated))} cases nearest their bound (RMS / bound)",
            align="lrrrrl",
        )
    )
    bad = [c for c in report["cases"] if not c["ok"]]
    if bad:
        parts.append(
            table(
                ["failed case", "problems"],
                [[c["name"], "; ".join(c["problems"])[:110]] for c in bad[:limit]],
                title=f"{len(bad)} cases failed"
                + (f" (first {limit})" if len(bad) > limit else ""),
                align="ll",
            )
        )
    total = len(report["cases"])
    parts.append(
        f"{total - len(bad)} of {total} cases ok in {report['seconds']['total']:.1f} s "
        f"(pty sample {report['seconds']['pty']:.1f} s)"
    )
    return "\n".join(parts)


# ------------------------------------------------------------------ figure and command


def plot(report: dict[str, Any], path: Path) -> Path:
    """One PNG: RMS error over (sun azimuth, elevation) per coding, and over visibility."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from station.files.atomic import atomic_write

    sun = report["heat"]["sun"]
    vis = report["heat"]["visibility"]
    fig = Figure(figsize=(13.0, 8.0), dpi=100, layout="constrained")
    axes = list(fig.subplots(2, 3).ravel())
    for ax, (coding, grid) in zip(axes, sun.items(), strict=False):
        az, el = sorted(grid["azimuth"]), sorted(grid["elevation"])
        m = np.array([[grid["rmse"].get(f"{a:g},{e:g}", np.nan) for a in az] for e in el])
        image = ax.imshow(m, aspect="auto", origin="lower", cmap="magma", vmin=0.0)
        ax.set_xticks(range(len(az)), [f"{a:g}" for a in az], fontsize=7, rotation=90)
        ax.set_yticks(range(len(el)), [f"{e:g}" for e in el], fontsize=7)
        ax.set_xlabel("sun azimuth (deg)")
        ax.set_ylabel("sun elevation (deg)")
        bound = error_bound(coding)
        ax.set_title(f"{coding}: RMS error (DN), max {np.nanmax(m):.2f}, bound {bound:g}")
        fig.colorbar(image, ax=ax, shrink=0.85)
    ax = axes[len(sun)]
    order: list[str] = []
    for by_v in vis.values():
        order += [v for v in by_v if v not in order]
    order.sort(key=lambda v: -float(v))
    for coding, by_v in vis.items():
        ax.plot(range(len(order)), [by_v.get(v, np.nan) for v in order], "o-", label=coding)
    ax.set_xticks(range(len(order)), order, fontsize=8, rotation=45)
    ax.set_yscale("log")
    ax.set_xlabel("visibility (km; 4.94066e-324 is the smallest float)")
    ax.set_ylabel("RMS error (DN, log)")
    ax.set_title("haze sweep: sun az 200 el 35, constant albedo")
    for extra in axes[len(sun) + 1 :]:
        extra.set_axis_off()
    ax.legend(fontsize=8)
    FigureCanvasAgg(fig)
    with atomic_write(path) as f:
        fig.savefig(f, format="png")
    return path


def _main(args: argparse.Namespace) -> int:
    from station.apps.progress import progress

    matrix = len(cases(args.quick))
    with progress("stress cases", matrix) as bar:
        report = run(args.quick, progress=lambda done, total: bar.advance())
    write_json(report, args.json)
    if args.png is not None:
        plot(report, args.png)
    print(format_table(report))
    return 0 if report["ok"] else 1


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``station bench stress``."""
    p = bench_subparsers.add_parser(
        "stress",
        help="numerical stability: a matrix of suns, hazes, albedos and DEMs, every coding",
        description="Run the matrix of inputs where numerics break through the device model "
        "(and a sample of each axis through a device over the pty); check for NaN or "
        "infinity in the LUTs, unplanned ALU saturation, errors beyond the coding's bound and "
        "the physical monotonicities; exit 1 when a case fails.",
    )
    p.add_argument("--quick", action="store_true", help="a sample of every axis (CI-sized)")
    p.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    p.add_argument("--png", type=PNG_FILE, metavar="FILE", help="write the heat maps here")
    p.set_defaults(func=_main)
