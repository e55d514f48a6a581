"""``station shade`` and ``station scene build|info``: the scene pipeline on the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from station.apps import arguments as a
from station.apps.build_options import (
    add_build_options,
    add_cell_size,
    add_nodata,
    build_from_args,
    read_dem,
)
from station.apps.jsonout import dumps
from station.files.atomic import atomic_write
from station.files.images import save_image

if TYPE_CHECKING:  # the scene package (SciPy, scikit-image) is imported when a command runs
    from station.scene.dem import Dem

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``shade`` and ``scene`` (``build``, ``info``) to the station's subcommands."""
    shade = subparsers.add_parser(
        "shade",
        help="gdaldem-style hillshade of a DEM (Horn's method, float64 reference)",
        description="1 + 254 max(0, S.N) with the outer ring 0 (nodata) unless --compute-edges.",
    )
    shade.add_argument("--dem", required=True, help="DEM file or sample:jacksboro/topobathy")
    shade.add_argument(
        "--sun-az",
        "--az",
        dest="sun_az",
        type=a.AZIMUTH,
        default=315.0,
        help="sun azimuth, degrees clockwise from north (mod 360)",
    )
    shade.add_argument(
        "--sun-el",
        "--alt",
        dest="sun_el",
        type=a.ELEVATION,
        default=45.0,
        help="sun elevation, -90..90 degrees",
    )
    shade.add_argument(
        "--z",
        type=a.Z_FACTOR,
        default=1.0,
        help=f"vertical exaggeration, > 0 and at most {a.MAX_Z_FACTOR:g}",
    )
    shade.add_argument(
        "--compute-edges",
        action="store_true",
        help="shade the border cells too (extrapolated neighbours)",
    )
    add_cell_size(shade)
    add_nodata(shade)
    shade.add_argument(
        "--out", type=a.SHADE_FILE, required=True, help="FILE.npy (float64 0..255) or FILE.png"
    )
    shade.set_defaults(func=_cmd_shade)

    scene = subparsers.add_parser("scene", help="build or inspect a scene bundle")
    sub = scene.add_subparsers(dest="scene_command", required=True, metavar="ACTION")
    build = sub.add_parser("build", help="build a scene bundle from a DEM (and a photo)")
    build.add_argument("--dem", required=True, help="DEM file, sample:NAME or synthetic:WxH")
    build.add_argument(
        "--coding",
        default="paper44",
        choices=("paper44", "palette", "linear3", "pair88"),
        help="orientation coding of the bundle's normal banks",
    )
    build.add_argument(
        "--view",
        default="plan",
        choices=("plan", "perspective"),
        help="plan: the DEM raster itself; perspective: seen from --eye",
    )
    build.add_argument(
        "--albedo",
        default=None,
        choices=("constant", "photo"),
        help="albedo banks from the deshaded --photo, or none (constant); default photo "
        "when --photo is given, else constant",
    )
    add_build_options(build, given=False)
    build.add_argument(
        "--horizon",
        action="store_true",
        help="also the horizon banks (one per azimuth sector) and the sky-view bank, for "
        "render --shadows --skylight (a perspective view's per pixel, with the DEM kept for "
        "the reference)",
    )
    build.add_argument(
        "--out", type=a.SCENE_FILE, required=True, help="scene bundle file (.scene) to write"
    )
    build.set_defaults(func=_cmd_build)
    info = sub.add_parser("info", help="describe a scene bundle")
    info.add_argument("scene", nargs="?", help="scene bundle file (or sample:NAME)")
    info.add_argument(
        "--scene",
        dest="scene_option",
        metavar="SCENE",
        help="the same, as the other commands spell it",
    )
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=_cmd_info)
    quality = sub.add_parser("quality", help="measured error of every orientation coding")
    quality.add_argument("--dem", default="sample:jacksboro", help="DEM (plan view)")
    add_cell_size(quality)
    add_nodata(quality)
    quality.add_argument("--json", action="store_true", help="machine-readable output")
    quality.set_defaults(func=_cmd_quality)


def _read_dem(args: argparse.Namespace, command: str) -> Dem:
    """The ``--dem`` of a command, its warnings (e.g. no georeferencing) printed."""
    dem = read_dem(args)
    for line in dem.warnings:
        print(f"station {command}: warning: {line}", file=sys.stderr)
    return dem


def _cmd_shade(args: argparse.Namespace) -> int:
    from station.scene.orientation import hillshade_rows

    dem = _read_dem(args, "shade")
    out = Path(args.out)  # .npy or .png (arguments.SHADE_FILE)
    npy = out.suffix.lower() == ".npy"
    h, w = dem.elevation.shape
    blocks = hillshade_rows(
        dem.elevation,
        dem.cell_x,
        dem.cell_y,
        args.sun_az,
        args.sun_el,
        args.z,
        compute_edges=args.compute_edges,
        # float64 for the unrounded .npy; float32 is exact enough for an 8-bit picture
        dtype=np.float64 if npy else np.float32,
    )
    if npy:  # written as it is shaded: no picture-sized array in memory
        with atomic_write(out) as f:
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64))}
            np.lib.format.write_array_header_1_0(
                f, {**header, "fortran_order": False, "shape": (h, w)}
            )
            for r0, r1, rows in blocks:
                np.putmask(rows, dem.nodata[r0:r1], 0.0)
                f.write(rows.data)
    else:
        picture = np.empty((h, w), dtype=np.uint8)
        for r0, r1, rows in blocks:
            np.putmask(rows, dem.nodata[r0:r1], 0.0)
            np.rint(rows, out=rows)
            picture[r0:r1] = np.clip(rows, 0, 255, out=rows)
        save_image(out, picture)
    print(f"{out}: {w}x{h} hillshade az {args.sun_az} alt {args.sun_el}")
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    dem = _read_dem(args, "scene build")
    bundle = build_from_args(
        dem, args, coding=args.coding, view=args.view, albedo=args.albedo, horizon=args.horizon
    )
    for line in bundle.warnings[len(dem.warnings) :]:  # the DEM's were printed already
        print(f"station scene build: warning: {line}", file=sys.stderr)
    path = bundle.save(args.out)
    m = bundle.manifest()
    print(f"{path}: {_summary_line(m)}")
    if m["albedo"].get("correlation") is not None:
        print(f"  {_photo_line(m['albedo'])}")
    return 0


def _photo_line(albedo: dict[str, Any]) -> str:
    """The photo's registration and sun as a build reports them."""
    az, el = albedo["sun"]
    source = albedo.get("photo_sun_source", "given")
    sun = f"sun {az:.1f}, {el:.1f} ({source}"
    if albedo.get("sun_uncertainty_deg") is not None:
        sun += f", +-{albedo['sun_uncertainty_deg']:.1f} deg"
    if albedo.get("photo_time"):
        lat, lon = albedo["photo_place"]
        sun += f" at {albedo['photo_time']}, {lat:.4f}, {lon:.4f}"
    return (
        f"photo registration: correlation {albedo['correlation']:.2f}, residual "
        f"{albedo['residual']:.2f}; {sun})"
    )


def _summary_line(m: dict[str, Any]) -> str:
    w, h = m["size"]
    names = [b for b in m["banks"] if not b.startswith("horizon_")]
    sectors = len(m["banks"]) - len(names)
    if sectors:  # one name for the run of sector banks
        names.insert(len(names) - ("skyview" in names), f"horizon_00..{sectors - 1:02d}")
    return (
        f"{w}x{h} {m['geometry']['view']} view, orientation {m['orientation']}, "
        f"albedo {m['albedo']['mode']}, banks {', '.join(names)}"
    )


def _cmd_info(args: argparse.Namespace) -> int:
    from station.scene.bundle import load_scene

    if (args.scene is None) == (args.scene_option is None):
        raise ValueError("give the scene once: station scene info SCENE (or --scene SCENE)")
    args.scene = args.scene or args.scene_option
    bundle = load_scene(args.scene)
    m = bundle.manifest()
    info = {
        "scene": args.scene,
        "format": m["format"],
        "version": m["version"],
        "size": m["size"],
        "view": m["geometry"],
        "orientation": m["orientation"],
        "albedo": m["albedo"],
        "banks": {
            name: {
                "coding": _coding_json(m["codings"][name]),
                "summary": _coding_summary(m["codings"][name]),
            }
            for name in m["banks"]
        },
        "terrain_fraction": float(bundle.attributes.mask.mean()),
        "provenance": m["provenance"],
        "dem": m.get("dem", {}),
    }
    if args.json:
        sys.stdout.write(dumps(info, indent=1, sort_keys=True) + "\n")
        return 0
    print(f"{args.scene}: {m['format']} v{m['version']}, {_summary_line(m)}")
    g = m["geometry"]
    if g["view"] == "plan":
        print(
            f"  view: plan, cell {g['cell'][0]:.2f} x {g['cell'][1]:.2f} m, "
            f"observer {', '.join(f'{v:.0f}' for v in g['observer'])} m"
        )
    else:
        c = g["camera"]
        print(
            f"  view: perspective, eye {', '.join(f'{v:.0f}' for v in c['eye'])} m, "
            f"look az {c['azimuth']:.1f} pitch {c['pitch']:.1f}, fov {c['fov']:.1f}, "
            f"sky {100 * g.get('sky_fraction', 0):.1f}%"
        )
    for name, desc in info["banks"].items():
        print(f"  bank {name:<10} {desc['summary']}")
    p = m["provenance"]
    print(
        f"  source {p['source']}, photo {p.get('photo') or '-'}, built {p['built']}, "
        f"{p['software']}"
    )
    return 0


def _cmd_quality(args: argparse.Namespace) -> int:
    from station.scene.quality import DEFAULT_SUNS, coding_error_table, format_table

    rows = coding_error_table(_read_dem(args, "scene quality"))
    if args.json:
        sys.stdout.write(dumps(rows, indent=1) + "\n")
    else:
        print(f"{args.dem}: Lambert error 255 max(0, S.N) over {len(DEFAULT_SUNS)} suns")
        print(format_table(rows))
    return 0


def _coding_json(c: dict[str, Any]) -> dict[str, Any]:
    """The coding as stored, with a palette's 256 codewords counted rather than listed."""
    if "codebook" in c:
        return {**{k: v for k, v in c.items() if k != "codebook"}, "codewords": len(c["codebook"])}
    return c


def _coding_summary(c: dict[str, Any]) -> str:
    t = str(c["type"])
    if t in ("paper44", "pair88"):
        return (
            f"{t}: p in [{c['p_range'][0]:.3f}, {c['p_range'][1]:.3f}], "
            f"q in [{c['q_range'][0]:.3f}, {c['q_range'][1]:.3f}]"
        )
    if t == "palette":
        return "palette: 256 unit normals"
    if t == "component":
        return f"n{c['component']} in [{c['lo']:.4f}, {c['hi']:.4f}] (8 bits uniform)"
    if t == "albedo":
        return f"albedo {c['channel']}: {c['scale']}"
    if t == "depth":
        sky = f", sky code {c['sky_code']}" if c.get("sky_code") is not None else ""
        return f"depth: log-uniform {c['lo']:.0f}..{c['hi']:.0f} m{sky}"
    if t == "horizon":
        half = 180.0 / float(c["sectors"])
        return (
            f"horizon: azimuth {c['azimuth']:.2f} +- {half:.2f} deg, "
            f"{c['lo']:.2f}..{c['hi']:.2f} deg uniform, highest {c['top']:.2f} deg"
        )
    if t == "skyview":
        return f"sky-view factor: {c['lo']:.3f}..{c['hi']:.3f} uniform"
    return t
