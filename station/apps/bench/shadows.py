"""``station bench shadows``: the figures of cast shadows and sky light (issue 11).

- **Shadow mask**: wrong-side pixels of the device's shadow test (the share of the sun each
  horizon code lets through, as the compiled input LUT holds it, at every pixel's code)
  against the exact reference (marched along the sun's own azimuth), for a sun at 10
  degrees on Jacksboro at azimuths across every sector: each sector's centre and edge.
- **Radiance error**: paper44 monochrome on gmr270, RMS against the float64 reference with
  shadows and sky light and without them, over the same suns, on a device (``connect``).
- **Wire**: a sun move within a sector (bytes, banks) and a move into the next sector.
- **Preprocessing**: horizon and sky-view banks of a synthetic DEM (4096^2; ``--quick``
  1024^2), all sectors, and one axis and one oblique sector alone, with Horn's normals of
  the same grid timed in the same run as the baseline.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from station.apps.arguments import JSON_FILE
from station.apps.bench.harness import environment, table, write_json

__all__ = ["add_parser", "run_shadow_bench"]

SUN_ELEVATION = 10.0
RMS_SUNS = ((300.0, 10.0), (135.0, 20.0), (220.0, 35.0))


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "shadows",
        help="cast shadows and sky light: shadow mask, radiance error, wire, preprocessing",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--quick", action="store_true", help="fewer suns, a 1024^2 DEM (minutes)")
    p.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)


def _mask_figures(quick: bool) -> dict[str, Any]:
    from protocol.profile import get_profile
    from station.aspect import Aspect
    from station.compiler import compile_aspect
    from station.physics.shadows import sun_visibility
    from station.scene.bundle import load_scene
    from station.scene.horizon import add_horizon, sector_bank

    scene = load_scene("sample:jacksboro")
    add_horizon(scene)
    z = scene.attributes.elevation
    assert z is not None
    cx, cy = scene.meta["geometry"]["cell"]
    mask = scene.attributes.mask
    sectors = scene.meta["horizon"]["sectors"]
    width = 360.0 / sectors
    step = 4 if quick else 1
    azimuths = [k * width + off for k in range(0, sectors, step) for off in (0.0, width / 2)]
    rows = []
    for az in azimuths:
        aspect = Aspect(sun_azimuth=az, sun_elevation=SUN_ELEVATION, shadows=True)
        program = compile_aspect(scene, get_profile("gmr270"), aspect)
        ref = sun_visibility(z, cx, cy, az, SUN_ELEVATION) >= 0.5
        if program.shadow_factor is None:
            dev = np.ones(mask.shape, dtype=bool)
        else:
            name, factor = program.shadow_factor
            dev = factor[np.asarray(scene.banks[name])] >= 0.5
            sp = program.plan.shadow
            assert sp is not None and sp.sector is not None and name == sector_bank(sp.sector)
        wrong = (dev != ref) & mask
        rows.append(
            {
                "azimuth": round(az, 3),
                "wrong_side_share": float(wrong.sum() / mask.size),
                "shadowed_share": float((~ref & mask).sum() / mask.size),
            }
        )
    worst = max(r["wrong_side_share"] for r in rows)
    return {"sun_elevation": SUN_ELEVATION, "sectors": sectors, "suns": rows, "worst": worst}


def _device_figures(quick: bool) -> dict[str, Any]:
    from station.aspect import Aspect
    from station.controller import Station
    from station.scene.bundle import load_scene
    from station.scene.horizon import add_horizon
    from station.transport.connect import connect

    scene = load_scene("sample:jacksboro")
    add_horizon(scene)
    suns = RMS_SUNS[:1] if quick else RMS_SUNS
    out: dict[str, Any] = {"rms": [], "wire": {}}
    with connect(None, profile="gmr270") as device:
        st = Station(device.link, scene, video=device.video)
        for az, el in suns:
            base = Aspect(sun_azimuth=az, sun_elevation=el, monochrome=True)
            errs = {}
            for name, aspect in (
                ("without", base),
                ("with", base.with_(shadows=True, skylight=True)),
            ):
                st.apply(aspect)
                errs[name] = st.error().to_json()
            out["rms"].append(
                {
                    "sun": [az, el],
                    "without": errs["without"],
                    "with": errs["with"],
                    "ratio": errs["with"]["rmse"] / max(errs["without"]["rmse"], 1e-9),
                }
            )
        lit = Aspect(sun_azimuth=300.0, sun_elevation=10.0, shadows=True, skylight=True)
        for method in ("cascade", "multipass"):
            a0 = lit.with_(method=method)
            st.apply(a0)
            within = st.apply(a0.with_(sun_azimuth=301.5, sun_elevation=11.0)).wire
            across = st.apply(a0.with_(sun_azimuth=312.0, sun_elevation=11.0)).wire
            out["wire"][method] = {
                "within_sector": {"bytes": within.bytes, "banks": within.banks},
                "next_sector": {"bytes": across.bytes, "banks": across.banks},
            }
        out["bytes_identical"] = _same_bytes(st, lit)
    return out


def _same_bytes(st: Any, aspect: Any) -> bool:
    """Multipass and cascade show the same frame, byte for byte."""
    frames = []
    for method in ("cascade", "multipass"):
        st.apply(aspect.with_(method=method))
        st.verify()
        frames.append(st.predicted_frame())
    return bool(np.array_equal(frames[0], frames[1]))


def _preprocessing(quick: bool) -> dict[str, Any]:
    """Horizon and sky-view preprocessing of a synthetic DEM against Horn's normals.

    The full ``horizon_banks`` (every sector and the sky view, the sectors two at a time in
    threads) is timed, and one axis and one oblique sector alone (one thread) for the cost
    per sector; Horn's normals of the same grid, timed in the same run, are the baseline.
    """
    from station.scene.horizon import SECTORS, horizon_angles, horizon_banks
    from station.scene.orientation import horn_normals
    from station.scene.synthetic import synthetic_dem

    side = 1024 if quick else 4096
    dem = synthetic_dem(f"synthetic:{side}x{side}:3")
    z = dem.elevation
    t0 = time.perf_counter()
    normals = horn_normals(z, dem.cell_x, dem.cell_y)
    t_normals = time.perf_counter() - t0
    width = 360.0 / SECTORS
    timed: dict[str, float] = {}
    for kind, az in (("axis", 0.0), ("oblique", 3 * width)):
        t0 = time.perf_counter()
        horizon_angles(z, dem.cell_x, dem.cell_y, [az])
        timed[kind] = time.perf_counter() - t0
    t0 = time.perf_counter()
    horizon_banks(z, dem.cell_x, dem.cell_y, normals, sectors=SECTORS)
    t_all = time.perf_counter() - t0
    return {
        "size": side,
        "sectors": SECTORS,
        "axis_sector_s": round(timed["axis"], 3),
        "oblique_sector_s": round(timed["oblique"], 3),
        "horizon_s": round(t_all, 3),
        "measured": "the full horizon_banks (every sector and the sky view)",
        "normals_s": round(t_normals, 3),
        "ratio_to_normals": round(t_all / max(t_normals, 1e-9), 1),
    }


def run_shadow_bench(quick: bool = False) -> dict[str, Any]:
    """All figures (see the module docstring)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return {
        "environment": environment(),
        "quick": quick,
        "mask": _mask_figures(quick),
        "device": _device_figures(quick),
        "preprocessing": _preprocessing(quick),
    }


def _main(args: argparse.Namespace) -> int:
    report = run_shadow_bench(bool(args.quick))
    m, d, p = report["mask"], report["device"], report["preprocessing"]
    print(f"shadow mask at {m['sun_elevation']:g} deg, {m['sectors']} sectors:")
    print(
        table(
            ["azimuth", "wrong side %", "shadowed %"],
            [
                [r["azimuth"], 100 * r["wrong_side_share"], 100 * r["shadowed_share"]]
                for r in m["suns"]
            ],
        )
    )
    print(f"worst wrong side: {100 * m['worst']:.3f} % (target <= 0.5 %)")
    for r in d["rms"]:
        print(
            f"sun {r['sun']}: rmse {r['without']['rmse']:.3f} DN without, "
            f"{r['with']['rmse']:.3f} DN with shadows + sky light (x{r['ratio']:.2f})"
        )
    for method, w in d["wire"].items():
        print(
            f"{method}: sun move within a sector {w['within_sector']['bytes']} bytes, "
            f"{w['within_sector']['banks']} banks; into the next sector "
            f"{w['next_sector']['banks']} bank(s), {w['next_sector']['bytes']} bytes"
        )
    print(f"multipass and cascade frames identical: {d['bytes_identical']}")
    print(
        f"horizon + sky view of {p['size']}^2 ({p['sectors']} sectors): {p['horizon_s']} s "
        f"({p['axis_sector_s']} s an axis sector alone, {p['oblique_sector_s']} s an "
        f"oblique one; {p['ratio_to_normals']}x Horn's normals of the same grid, "
        f"{p['normals_s']} s; target <= 10 s)"
    )
    if args.json:
        write_json(report, Path(args.json))
    return 0
