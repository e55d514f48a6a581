"""``station bench physics``: the sun's cost and accuracy, the reference renderer, deshading.

Every time is set against a baseline measured in the same run (the machines are shared and
noisy); where both are short, their samples are taken in turn and a ratio is the median of
the paired ratios, so it is not exactly the ratio of the medians:

- ``sun``: one :func:`~station.physics.sun.sun_position` call (microseconds, ``timeit``
  over a fixed list of instants and places) against one call of NREL's SPA as pvlib
  implements it (``spa_python`` on a one-instant index, the way a per-event caller would
  use it; pvlib's per-point cost on a long index is given beside it), and against a fixed
  pure-Python workload so the figure survives without pvlib. With pvlib the angle between
  the two sun directions is measured over a seeded grid (years 1900-2100, latitudes -70 to
  70, apparent elevations above 1 degree). pvlib is a test-only dependency: without it
  those figures are null.
- ``reference``: one float64 reference frame of the Jacksboro plan view
  (:func:`~station.physics.reference.render_reference`), clear and hazy, against the same
  frame computed directly in float32 NumPy, and against ``np.copyto`` of the frame.
- ``photo``: registration and deshading of the sample synthetic photograph
  (:func:`~station.scene.photo.albedo_from_photo`) with the photo's sun given and
  estimated: the pose errors against the transform the photograph was made with, the
  relative albedo error on the cells the photo shows (lit, unsaturated, covered terrain),
  and the run time; then the same on test photographs of each albedo kind
  (:data:`~station.scene.photo.ALBEDO_KINDS`: smooth, textured, patchy fields, fields with
  roads), each with its own sun and pose, with the correlation the build reports and the
  estimated sun's uncertainty beside the true errors.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from station.apps.bench.harness import (
    blas_note,
    environment,
    median,
    paired_ratio,
    per_call_us,
    table,
    take_turns,
    timed,
    write_json,
)
from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.reference import render_reference
from station.physics.sun import sun_position, sun_vector
from station.physics.tone import ToneCurve
from station.scene.orientation import horn_normals

if TYPE_CHECKING:
    from station.scene.photo import SamplePhoto

# pvlib, SciPy, scikit-image and the scene modules built on them are imported where used:
# ``station`` builds its whole parser (this module's ``add_parser`` included) for every
# command.

__all__ = [
    "PHOTO_CASES",
    "PHOTO_KINDS",
    "add_parser",
    "bench_photo",
    "bench_reference",
    "bench_sun",
    "format_table",
    "run",
]

SOURCE = "sample:jacksboro"
PHOTO_CASES: tuple[str, ...] = ("known_sun", "estimated_sun")
#: The test photographs of each albedo kind: (sun, shift, rotation_deg, scale).
PHOTO_KINDS: dict[str, tuple[tuple[float, float], tuple[float, float], float, float]] = {
    "smooth": ((250.0, 30.0), (-3.3, 2.1), -4.0, 0.97),
    "textured": ((60.0, 45.0), (2.0, 5.5), 1.5, 1.01),
    "fields": ((160.0, 35.0), (4.2, -3.1), 3.0, 1.03),
    "roads": ((320.0, 25.0), (-1.5, -4.0), -2.0, 0.99),
}
SUN = (135.0, 40.0)  # the reference frames' sun (azimuth, elevation)
VISIBILITY_KM = 20.0  # the hazy reference frame
_T0 = datetime(1900, 1, 1, tzinfo=UTC).timestamp()
_T1 = datetime(2100, 12, 31, 23, 59, tzinfo=UTC).timestamp()
_LATITUDES = (-70.0, 70.0)
_MIN_ELEVATION = 1.0  # degrees: SPA and the sun differ most in refraction near the horizon


def _times(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Per-repeat times (ms) of each function, taken in turn, so all see the same load."""
    return take_turns({name: timed(fn) for name, fn in fns.items()}, repeats)


# ------------------------------------------------------------------ sun


def _python_workload(when: datetime, lat: float, lon: float) -> float:
    """The pure-Python baseline: a timestamp and 30 scalar transcendental calls."""
    x = when.timestamp() * 1e-9 + lat * 1e-3
    acc = 0.0
    for k in range(10):
        acc += math.sin(x + k) + math.cos(lon * 1e-3 + k) + math.atan2(x, k + 1.0)
    return acc


def _instants(rng: np.random.Generator, count: int) -> list[datetime]:
    secs = np.round(rng.uniform(_T0, _T1, count))
    return [datetime.fromtimestamp(float(s), tz=UTC) for s in secs]


def _import_pvlib() -> Any | None:
    try:
        import pvlib
    except ImportError:
        return None
    return pvlib


def _spa(pvlib: Any, times: Any, lat: float, lon: float) -> Any:
    # 1010 hPa and 10 C: the standard atmosphere of Bennett's refraction, as sun_position.
    return pvlib.solarposition.spa_python(
        times, lat, lon, pressure=101000.0, temperature=10.0, delta_t=None
    )


def _angle_deg(az1: float, el1: float, az2: float, el2: float) -> float:
    dot = float(sun_vector(az1, el1) @ sun_vector(az2, el2))
    return math.degrees(math.acos(min(1.0, max(-1.0, dot))))


def spa_accuracy(pvlib: Any, latitudes: int, instants: int, seed: int = 1982) -> dict[str, Any]:
    """Angle between ``sun_position`` and SPA over a seeded grid of instants and places."""
    import pandas as pd

    rng = np.random.default_rng(seed)
    angles, d_el, d_az = [], [], []
    for lat in np.linspace(*_LATITUDES, latitudes):
        lon = float(rng.uniform(-180.0, 180.0))
        times = pd.DatetimeIndex(_instants(rng, instants))
        spa = _spa(pvlib, times, float(lat), lon)
        for t, az, el in zip(times, spa["azimuth"], spa["apparent_elevation"], strict=True):
            if el <= _MIN_ELEVATION:
                continue
            pos = sun_position(t.to_pydatetime(), float(lat), lon)
            angles.append(_angle_deg(pos.azimuth, pos.elevation, float(az), float(el)))
            d_el.append(abs(pos.elevation - float(el)))
            d_az.append(abs((pos.azimuth - float(az) + 180.0) % 360.0 - 180.0))
    a = np.asarray(angles)
    if a.size == 0:
        return {
            "points": 0,
            "angle_max_deg": None,
            "angle_rms_deg": None,
            "elevation_max_deg": None,
            "azimuth_max_deg": None,
        }
    return {
        "points": int(a.size),
        "latitudes": int(latitudes),
        "instants_per_latitude": int(instants),
        "seed": seed,
        "angle_max_deg": float(a.max()),
        "angle_rms_deg": float(np.sqrt(np.mean(a**2))),
        "elevation_max_deg": float(max(d_el)),
        "azimuth_max_deg": float(max(d_az)),  # large only near the zenith, where it is moot
    }


def bench_sun(
    quick: bool,
    *,
    calls: int | None = None,
    latitudes: int | None = None,
    instants: int | None = None,
    repeats: int | None = None,
    seed: int = 1982,
) -> dict[str, Any]:
    """Per-call cost of ``sun_position`` against SPA and a Python baseline; SPA accuracy."""
    rng = np.random.default_rng(seed)
    n = calls or (1000 if quick else 5000)
    whens = _instants(rng, n)
    lats = rng.uniform(-70.0, 70.0, n).tolist()
    lons = rng.uniform(-180.0, 180.0, n).tolist()
    inputs = list(zip(whens, lats, lons, strict=True))
    repeats = repeats or (7 if quick else 15)

    def ours() -> None:
        for w, la, lo in inputs:
            sun_position(w, la, lo)

    def python_baseline() -> None:
        for w, la, lo in inputs:
            _python_workload(w, la, lo)

    times = _times({"ours": ours, "baseline": python_baseline}, repeats)
    ours_us = median(times["ours"]) / n * 1e3
    base_us = median(times["baseline"]) / n * 1e3
    out: dict[str, Any] = {
        "calls": n,
        "sun_position_us": ours_us,
        "python_baseline_us": base_us,
        "python_baseline": "datetime.timestamp() + 30 math.sin/cos/atan2 calls",
        "vs_python_baseline": paired_ratio(times["ours"], times["baseline"]),
        "pvlib": None,
        "spa_us_per_call": None,
        "spa_us_per_point_vectorised": None,
        "vs_spa": None,
        "vs_spa_vectorised": None,
        "accuracy": None,
    }
    pvlib = _import_pvlib()
    if pvlib is None:
        return out
    import pandas as pd

    one = pd.DatetimeIndex([whens[0]])
    many = pd.DatetimeIndex(whens)
    spa_calls = 10 if quick else 40
    spa_us = per_call_us(lambda: _spa(pvlib, one, lats[0], lons[0]), spa_calls, repeats)
    spa_vec = per_call_us(lambda: _spa(pvlib, many, lats[0], lons[0]), 1, repeats) / n
    out.update(
        pvlib=str(pvlib.__version__),
        spa_us_per_call=spa_us,
        spa_us_per_point_vectorised=spa_vec,
        vs_spa=ours_us / spa_us,
        vs_spa_vectorised=ours_us / spa_vec,
        accuracy=spa_accuracy(pvlib, latitudes or 15, instants or (100 if quick else 400), seed),
    )
    return out


# ------------------------------------------------------------------ reference renderer


def _float32_frame(
    normals: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    sun: np.ndarray,
    direct: float,
    zk: np.ndarray | None,
    horizon: np.ndarray | None,
    gain: float,
) -> np.ndarray:
    """Equations (3)-(5) in float32 NumPy, constant white albedo: the baseline frame."""
    shade = normals @ sun
    np.clip(shade, 0.0, 1.0, out=shade)
    shade *= np.float32(direct)
    shade[~mask] = 0.0
    lit = np.repeat(shade[..., None], 3, axis=2)
    if zk is not None and horizon is not None:
        t = np.exp(depth[..., None] * -zk)  # sky: depth is +inf, t = 0
        lit -= horizon
        lit *= t
        lit += horizon
    lit *= np.float32(255.0 * gain)
    np.clip(lit, 0.0, 255.0, out=lit)
    return lit


def bench_reference(
    quick: bool, *, frames: int | None = None, source: str = SOURCE
) -> dict[str, Any]:
    """Per-frame time of the float64 reference renderer against a float32 NumPy frame."""
    from station.scene.bundle import build_scene

    attrs = build_scene(source, coding="paper44").attributes
    h, w = attrs.shape
    lighting = Lighting.from_sun(*SUN)
    tone = ToneCurve()
    repeats = frames or (10 if quick else 30)
    n32 = attrs.normals.astype(np.float32)
    d32 = np.where(attrs.mask, attrs.depth, np.inf).astype(np.float32)
    s32 = lighting.sun.astype(np.float32)
    scratch = np.empty((h, w, 3))
    frame64 = np.zeros((h, w, 3))

    def copy() -> None:
        np.copyto(scratch, frame64)

    copies: list[float] = []
    cases: dict[str, Any] = {}
    for name, atmosphere in (("clear", None), ("haze", Atmosphere.from_visibility(VISIBILITY_KM))):
        zk = hz = None
        if atmosphere is not None:
            zk = np.asarray(atmosphere.scattering, dtype=np.float32)
            hz = np.asarray(atmosphere.horizon, dtype=np.float32) * np.float32(lighting.sky)

        def ref(atmosphere: Atmosphere | None = atmosphere) -> np.ndarray:
            return render_reference(
                attrs.normals,
                None,
                attrs.depth,
                attrs.mask,
                lighting=lighting,
                atmosphere=atmosphere,
                tone=tone,
            )

        def f32(zk: np.ndarray | None = zk, hz: np.ndarray | None = hz) -> np.ndarray:
            return _float32_frame(n32, attrs.mask, d32, s32, lighting.direct, zk, hz, tone.gain)

        times = _times({"ref": ref, "f32": f32, "copy": copy}, repeats)
        copies += times["copy"]
        diff = np.abs(ref() - f32())
        cases[name] = {
            "reference_ms": median(times["ref"]),
            "float32_ms": median(times["f32"]),
            "vs_float32": paired_ratio(times["ref"], times["f32"]),
            "vs_copyto": paired_ratio(times["ref"], times["copy"]),
            "float32_max_diff_dn": float(diff.max()),  # the baseline computes the same frame
            "visibility_km": None if atmosphere is None else VISIBILITY_KM,
        }
    return {
        "source": source,
        "shape": [h, w],
        "sun": list(SUN),
        "frames": repeats,
        "copyto_ms": median(copies),
        "cases": cases,
    }


# ------------------------------------------------------------------ photo


def _photo_case(
    image: np.ndarray,
    normals: np.ndarray,
    mask: np.ndarray,
    truth: SamplePhoto,
    sun: tuple[float, float] | None,
    copy_ms: float,
) -> dict[str, Any]:
    from station.scene.photo import albedo_from_photo

    t = time.perf_counter()
    result = albedo_from_photo(image, normals, mask, sun=sun)
    run_ms = (time.perf_counter() - t) * 1e3
    reg, pose = result.registration, truth.transform
    used = mask & ~result.filled  # lit, unsaturated, covered terrain: what the photo shows
    rel = np.abs(result.albedo - truth.truth_albedo)[used] / truth.truth_albedo[used]
    sun_error = _angle_deg(*result.sun, *truth.sun)
    return {
        "run_ms": run_ms,
        "vs_copyto": run_ms / copy_ms,
        "sun": list(result.sun),
        "sun_estimated": bool(result.sun_estimated),
        "sun_error_deg": sun_error,
        "shift_error_px": float(
            math.hypot(reg.shift[0] - pose.shift[0], reg.shift[1] - pose.shift[1])
        ),
        "rotation_error_deg": abs(reg.rotation_deg - pose.rotation_deg),
        "scale_error": abs(reg.scale - pose.scale),
        "correlation": float(reg.correlation),
        "residual": float(reg.residual),
        "sun_uncertainty_deg": result.sun_uncertainty_deg,
        "albedo_rel_error_median": float(np.median(rel)) if rel.size else None,
        "albedo_rel_error_p95": float(np.percentile(rel, 95)) if rel.size else None,
        "albedo_cells": int(used.sum()),
        "albedo_cells_fraction": float(used.sum() / max(1, mask.sum())),
    }


def bench_photo(
    cases: Sequence[str] = PHOTO_CASES,
    sample: str = "jacksboro",
    kinds: Sequence[str] = tuple(PHOTO_KINDS),
) -> dict[str, Any]:
    """Registration and deshading error and time on the sample photograph, per case, and
    on the test photograph of each albedo kind in ``kinds``."""
    from station.scene.dem import load_dem
    from station.scene.photo import sample_photo

    unknown = [c for c in cases if c not in PHOTO_CASES]
    if unknown:
        raise ValueError(f"unknown photo cases {unknown}; known: {', '.join(PHOTO_CASES)}")
    unknown = [k for k in kinds if k not in PHOTO_KINDS]
    if unknown:
        raise ValueError(f"unknown albedo kinds {unknown}; known: {', '.join(PHOTO_KINDS)}")
    t = time.perf_counter()
    truth = sample_photo(sample)
    make_ms = (time.perf_counter() - t) * 1e3  # 0 when cached in-process
    dem = load_dem(f"sample:{sample}")
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    mask = ~dem.nodata
    scratch, frame = np.empty(normals.shape), np.zeros(normals.shape)
    copy_ms = median(_times({"copy": lambda: np.copyto(scratch, frame)}, 10)["copy"])
    pose = truth.transform
    out: dict[str, Any] = {
        "sample": sample,
        "photo_shape": [int(v) for v in truth.image.shape[:2]],
        "dem_shape": [int(v) for v in normals.shape[:2]],
        "truth": {
            "shift": list(pose.shift),
            "rotation_deg": pose.rotation_deg,
            "scale": pose.scale,
            "sun": list(truth.sun),
        },
        "make_photo_ms": make_ms,
        "copyto_ms": copy_ms,
        "cases": {},
    }
    for case in cases:
        sun = truth.sun if case == "known_sun" else None
        out["cases"][case] = _photo_case(truth.image, normals, mask, truth, sun, copy_ms)
    out["kinds"] = {}
    for kind in kinds:
        made = _kind_photo(kind, normals)
        out["kinds"][kind] = {
            "truth": {"sun": list(made.sun), "shift": list(made.transform.shift)}
            | {"rotation_deg": made.transform.rotation_deg, "scale": made.transform.scale},
            "cases": {
                case: _photo_case(
                    made.image,
                    normals,
                    mask,
                    made,
                    made.sun if case == "known_sun" else None,
                    copy_ms,
                )
                for case in cases
            },
        }
    return out


def _kind_photo(kind: str, normals: np.ndarray) -> SamplePhoto:
    """The test photograph of one albedo kind (:data:`PHOTO_KINDS`), noise 2 DN."""
    from station.scene.photo import SamplePhoto, albedo_kind, synthetic_photo
    from station.scene.registration import PhotoTransform

    sun, shift, rotation, scale = PHOTO_KINDS[kind]
    albedo = albedo_kind(normals.shape[:2], kind, seed=3)
    image = synthetic_photo(normals, albedo, sun, shift, rotation, scale, noise=2.0, seed=5)
    return SamplePhoto(image, sun, albedo, PhotoTransform(shift, rotation, scale))


# ------------------------------------------------------------------ report


def run(
    quick: bool,
    *,
    sun_calls: int | None = None,
    sun_repeats: int | None = None,
    latitudes: int | None = None,
    instants: int | None = None,
    frames: int | None = None,
    photo_cases: Sequence[str] = PHOTO_CASES,
    photo_kinds: Sequence[str] = tuple(PHOTO_KINDS),
) -> dict[str, Any]:
    """The whole physics benchmark as a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        Fewer calls, grid points and frames.
    sun_calls : int, optional
        ``sun_position`` calls per timing sample.
    sun_repeats : int, optional
        Timing samples of the sun figures (median).
    latitudes, instants : int, optional
        The SPA accuracy grid: latitudes from -70 to 70, random instants per latitude.
    frames : int, optional
        Reference frames per timing (median).
    photo_cases : sequence of {"known_sun", "estimated_sun"}
        Deshading runs; empty skips the photo part.
    photo_kinds : sequence of :data:`PHOTO_KINDS` names
        Albedo kinds whose test photographs are deshaded too (empty: only the sample).
    """
    t = time.perf_counter()
    report: dict[str, Any] = {
        "benchmark": "physics",
        "quick": bool(quick),
        "environment": environment(),
        "sun": bench_sun(
            quick, calls=sun_calls, latitudes=latitudes, instants=instants, repeats=sun_repeats
        ),
        "reference": bench_reference(quick, frames=frames),
    }
    report["photo"] = bench_photo(photo_cases, kinds=photo_kinds) if photo_cases else None
    report["elapsed_s"] = time.perf_counter() - t
    return report


def _v(value: float | None, fmt: str = ",.2f") -> str:
    return "n/a" if value is None else format(value, fmt)


def format_table(report: dict[str, Any]) -> str:
    """The report as readable tables."""
    s = report["sun"]
    parts = [
        table(
            ["", "us", "ratio", ""],
            [
                ["sun_position", _v(s["sun_position_us"]), "", ""],
                [
                    "pure-Python baseline",
                    _v(s["python_baseline_us"]),
                    _v(s["vs_python_baseline"]),
                    "",
                ],
                [
                    "pvlib SPA, one instant",
                    _v(s["spa_us_per_call"]),
                    _v(s["vs_spa"], ".4f"),
                    f"(pvlib {s['pvlib'] or 'not installed'})",
                ],
                [
                    "pvlib SPA, vectorised, per point",
                    _v(s["spa_us_per_point_vectorised"]),
                    _v(s["vs_spa_vectorised"]),
                    "",
                ],
            ],
            title=f"sun position, per call (median of {s['calls']}-call samples)",
            align="lrrl",
        )
    ]
    acc = s.get("accuracy")
    if acc and acc["points"]:
        parts.append(
            f"  against SPA over {acc['points']} points (1900-2100, lat -70..70, "
            f"el > 1 deg): angle max {acc['angle_max_deg']:.4f} deg, RMS "
            f"{acc['angle_rms_deg']:.4f} deg; elevation max "
            f"{acc['elevation_max_deg']:.4f} deg"
        )
    else:
        parts.append("  against SPA: n/a (pvlib not installed)")
    r = report["reference"]
    h, w = r["shape"]
    parts.append(
        table(
            ["case", "float64 ref ms", "float32 ms", "/float32", "/copyto", "max diff DN"],
            [
                [
                    name,
                    _v(c["reference_ms"], ".3f"),
                    _v(c["float32_ms"], ".3f"),
                    _v(c["vs_float32"]),
                    _v(c["vs_copyto"], ".1f"),
                    f"{c['float32_max_diff_dn']:.2e}",
                ]
                for name, c in r["cases"].items()
            ],
            title=f"reference renderer, {r['source']} {w}x{h}, per frame (median of "
            f"{r['frames']}); np.copyto of the frame {_v(r['copyto_ms'], '.3f')} ms",
        )
    )
    note = blas_note()
    if note is not None:
        parts.append(note)
    p = report.get("photo")
    if p:
        t = p["truth"]
        parts.append(
            table(
                [
                    "case",
                    "run ms",
                    "/copyto",
                    "shift px",
                    "rot deg",
                    "scale",
                    "sun deg",
                    "albedo med",
                    "p95",
                    "cells",
                ],
                [
                    [
                        name,
                        _v(c["run_ms"], ",.0f"),
                        _v(c["vs_copyto"], ",.0f"),
                        f"{c['shift_error_px']:.3f}",
                        f"{c['rotation_error_deg']:.3f}",
                        f"{c['scale_error']:.4f}",
                        f"{c['sun_error_deg']:.2f}",
                        _v(c["albedo_rel_error_median"], ".2%"),
                        _v(c["albedo_rel_error_p95"], ".1%"),
                        f"{c['albedo_cells_fraction']:.0%}",
                    ]
                    for name, c in p["cases"].items()
                ],
                title=f"photo registration and deshading, sample {p['sample']} "
                f"(truth: shift {t['shift'][0]:+.2f},{t['shift'][1]:+.2f} px, rotation "
                f"{t['rotation_deg']} deg, scale {t['scale']})",
            )
        )
        if p.get("kinds"):
            parts.append(_kinds_table(p["kinds"]))
    return "\n".join(parts)


def _kinds_table(kinds: dict[str, Any]) -> str:
    """Errors on the test photograph of each albedo kind; ``x known`` is the albedo median
    error against the same photo's with its sun given."""
    rows: list[list[object]] = []
    for kind, k in kinds.items():
        known = k["cases"].get("known_sun", {}).get("albedo_rel_error_median")
        for name, c in k["cases"].items():
            med = c["albedo_rel_error_median"]
            unc = c["sun_uncertainty_deg"]
            rows.append(
                [
                    kind,
                    name,
                    _v(c["run_ms"], ",.0f"),
                    f"{c['shift_error_px']:.3f}",
                    f"{c['rotation_error_deg']:.3f}",
                    f"{c['scale_error']:.4f}",
                    f"{c['sun_error_deg']:.2f}",
                    "" if unc is None else f"{unc:.2f}",
                    f"{c['correlation']:.2f}",
                    _v(med, ".2%"),
                    _v(c["albedo_rel_error_p95"], ".1%"),
                    "" if not (known and med is not None) else f"{med / known:.2f}",
                ]
            )
    return table(
        [
            "albedo",
            "case",
            "run ms",
            "shift px",
            "rot deg",
            "scale",
            "sun deg",
            "+-deg",
            "corr",
            "albedo med",
            "p95",
            "x known",
        ],
        rows,
        title="photo registration and deshading per albedo kind (Jacksboro DEM, noise 2 DN; "
        "sun deg: angle to the true sun, +-deg: the estimate's own uncertainty)",
        align="llrrrrrrrrrr",
    )


def _main(args: argparse.Namespace) -> int:
    report = run(args.quick, photo_cases=() if args.skip_photo else PHOTO_CASES)
    write_json(report, args.json)
    print(format_table(report))
    return 0


def add_parser(bench_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``physics`` to the ``station bench`` subcommands."""
    p = bench_subparsers.add_parser(
        "physics",
        help="sun position against SPA, reference renderer, photo deshading",
        description=(
            "Time sun_position per call against pvlib's SPA and a pure-Python baseline and "
            "measure its angular error against SPA (when pvlib is installed); time the "
            "float64 reference renderer against a float32 frame; measure registration and "
            "deshading error and time on the sample synthetic photograph."
        ),
    )
    p.add_argument("--quick", action="store_true", help="fewer calls, points and frames")
    p.add_argument("--skip-photo", action="store_true", help="no registration / deshading")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)
