"""``station bench shadows``: the figures of cast shadows and sky light (issue 11).

- **Shadow mask**: wrong-side pixels of the device's shadow test (the sun's visible share as
  the compiled LUTs compute it from the two horizon banks either side of the sun,
  ``DeviceProgram.sun_visible``) against the exact reference (marched along the sun's own
  azimuth), for a sun at 10 degrees on Jacksboro at azimuths across every bracket of two
  sector centres: at a centre, a quarter, half (the nearest-sector edge) and three quarters
  of the way to the next (``--quick``: every fourth bracket, three azimuths each).
- **Radiance error**: paper44 monochrome on gmr270, RMS against the float64 reference with
  shadows and sky light and without them, over the same suns, on a device (``connect``).
- **Wire**: a sun move within a bracket (bytes, banks) and a move into the next bracket,
  with shadows alone and with shadows and sky light, by cascade and by multipass; and
  whether the two methods show the same bytes.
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
#: Where in a bracket the mask is measured: shares of the way from one centre to the next.
OFFSETS = (0.0, 0.25, 0.5, 0.75)
QUICK_OFFSETS = (0.0, 0.5, 0.75)
#: The wire's sun moves at 64 sectors (5.625 degrees): 300 -> 301.5 stays between the
#: centres 298.125 and 303.75, 306 is in the next bracket.
START, WITHIN, ACROSS = (300.0, 10.0), (301.5, 11.0), (306.0, 11.0)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "shadows",
        help="cast shadows and sky light: shadow mask, radiance error, wire, preprocessing",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--quick", action="store_true", help="fewer suns, a 1024^2 DEM (about 20 s)")
    p.add_argument(
        "--sectors",
        type=int,
        default=None,
        metavar="N",
        help="horizon sectors of the scene measured (default: the scene build's)",
    )
    p.add_argument("--json", type=JSON_FILE, metavar="FILE", help="write the results here")
    p.set_defaults(func=_main)


def _scene(sectors: int | None) -> Any:
    from station.scene.bundle import load_scene
    from station.scene.horizon import SECTORS, add_horizon

    scene = load_scene("sample:jacksboro")  # shared in the process: one sector count a run
    add_horizon(scene, sectors=sectors or SECTORS)
    if scene.meta["horizon"]["sectors"] != (sectors or SECTORS):
        raise ValueError("one sector count per process: the sample scene has its banks")
    return scene


def _mask_figures(quick: bool, sectors: int | None) -> dict[str, Any]:
    from protocol.profile import get_profile
    from station.aspect import Aspect
    from station.compiler import compile_aspect
    from station.compiler.metrics import wrong_side_share
    from station.physics.shadows import sun_visibility

    scene = _scene(sectors)
    z = scene.attributes.elevation
    assert z is not None
    cx, cy = scene.meta["geometry"]["cell"]
    mask = scene.attributes.mask
    n = scene.meta["horizon"]["sectors"]
    width = 360.0 / n
    step, offsets = (4, QUICK_OFFSETS) if quick else (1, OFFSETS)
    rows = []
    for k in range(0, n, step):
        for off in offsets:
            az = (k + off) * width
            aspect = Aspect(sun_azimuth=az, sun_elevation=SUN_ELEVATION, shadows=True)
            program = compile_aspect(scene, get_profile("gmr270"), aspect)
            ref = sun_visibility(z, cx, cy, az, SUN_ELEVATION)
            sp = program.plan.shadow
            assert sp is not None
            rows.append(
                {
                    "azimuth": round(az, 3),
                    "offset": off,
                    "banks": list(sp.banks) if sp.banks else None,
                    "weight": round(sp.weight, 3),
                    "wrong_side_share": wrong_side_share(program.sun_visible(), ref, mask),
                    "shadowed_share": float(((ref < 0.5) & mask).sum() / mask.size),
                }
            )
    shares = [r["wrong_side_share"] for r in rows]
    return {
        "sun_elevation": SUN_ELEVATION,
        "sectors": n,
        "suns": rows,
        "worst": max(shares),
        "mean": float(np.mean(shares)),
    }


def _device_figures(quick: bool, sectors: int | None) -> dict[str, Any]:
    from station.aspect import Aspect
    from station.controller import Station
    from station.transport.connect import connect

    scene = _scene(sectors)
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
        for light, sky in (("shadows", False), ("shadows+skylight", True)):
            lit = Aspect(sun_azimuth=START[0], sun_elevation=START[1], shadows=True, skylight=sky)
            for method in ("cascade", "multipass"):
                a0 = lit.with_(method=method)
                steps = st.apply(a0).plan.steps
                within = st.apply(a0.with_(sun_azimuth=WITHIN[0], sun_elevation=WITHIN[1])).wire
                across = st.apply(a0.with_(sun_azimuth=ACROSS[0], sun_elevation=ACROSS[1])).wire
                out["wire"][f"{light}/{method}"] = {
                    "steps": steps,
                    "within_bracket": {"bytes": within.bytes, "banks": within.banks},
                    "next_bracket": {"bytes": across.bytes, "banks": across.banks},
                }
            out[f"bytes_identical/{light}"] = _same_bytes(st, lit)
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


def run_shadow_bench(quick: bool = False, sectors: int | None = None) -> dict[str, Any]:
    """All figures (see the module docstring); ``sectors``: the scene's horizon sectors."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return {
        "environment": environment(),
        "quick": quick,
        "mask": _mask_figures(quick, sectors),
        "device": _device_figures(quick, sectors),
        "preprocessing": _preprocessing(quick),
    }


def _main(args: argparse.Namespace) -> int:
    report = run_shadow_bench(bool(args.quick), args.sectors)
    m, d, p = report["mask"], report["device"], report["preprocessing"]
    print(
        f"shadow mask at {m['sun_elevation']:g} deg, {m['sectors']} sectors, the horizon "
        "interpolated between the two centres either side of the sun:"
    )
    print(
        table(
            ["azimuth", "of the bracket", "banks", "weight", "wrong side %", "shadowed %"],
            [
                [
                    r["azimuth"],
                    r["offset"],
                    "+".join(b.removeprefix("horizon_") for b in r["banks"] or ["none"]),
                    r["weight"],
                    100 * r["wrong_side_share"],
                    100 * r["shadowed_share"],
                ]
                for r in m["suns"]
            ],
        )
    )
    print(
        f"wrong side: worst {100 * m['worst']:.3f} %, mean {100 * m['mean']:.3f} % "
        "(target <= 0.5 % at every azimuth)"
    )
    for r in d["rms"]:
        print(
            f"sun {r['sun']}: rmse {r['without']['rmse']:.3f} DN without, "
            f"{r['with']['rmse']:.3f} DN with shadows + sky light (x{r['ratio']:.2f}, "
            "target <= 1.3)"
        )
    for key, w in d["wire"].items():
        print(
            f"{key} ({w['steps']} step(s)): sun move within a bracket "
            f"{w['within_bracket']['bytes']} bytes, {w['within_bracket']['banks']} banks; "
            f"into the next bracket {w['next_bracket']['banks']} bank(s), "
            f"{w['next_bracket']['bytes']} bytes"
        )
    for light in ("shadows", "shadows+skylight"):
        print(f"{light}: multipass and cascade frames identical: {d[f'bytes_identical/{light}']}")
    print(
        f"horizon + sky view of {p['size']}^2 ({p['sectors']} sectors): {p['horizon_s']} s "
        f"({p['axis_sector_s']} s an axis sector alone, {p['oblique_sector_s']} s an "
        f"oblique one; {p['ratio_to_normals']}x Horn's normals of the same grid, "
        f"{p['normals_s']} s; target <= 10 s)"
    )
    if args.json:
        write_json(report, Path(args.json))
    return 0
