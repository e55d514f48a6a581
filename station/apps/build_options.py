"""The options a scene is built with, declared once for every command that builds one.

``station scene build`` writes the scene to a bundle; ``station render --dem`` and ``station
console --dem`` build the same scene in memory. Both declare their options here, so a DEM's
scene is built the same way whichever command builds it. ``given=True`` declares them
without defaults, for a command where an option given without ``--dem`` is an error
(``given_build_options`` says which were given); the defaults are applied by
``build_from_args``.
"""

from __future__ import annotations

import argparse
from datetime import datetime
from typing import TYPE_CHECKING

from station.apps import arguments as a

if TYPE_CHECKING:  # the scene package (SciPy, scikit-image) is imported when a scene is built
    from station.scene.bundle import SceneBundle
    from station.scene.dem import Dem

__all__ = [
    "DEFAULT_FOV",
    "DEFAULT_SIZE",
    "DEFAULT_Z",
    "NODATA_HELP",
    "add_build_options",
    "add_cell_size",
    "add_nodata",
    "build_from_args",
    "given_build_options",
    "photo_time",
    "read_dem",
]

#: What a scene is built with when an option is not given (``build_scene``'s own defaults).
DEFAULT_FOV, DEFAULT_SIZE, DEFAULT_Z = 60.0, (512, 384), 1.0

NODATA_HELP = (
    "the DEM's nodata value, overriding the file's (as gdaldem -srcnodata); "
    "nan: only NaN cells (turns off the detection of -32768, -9999, 3.4e38...)"
)


def photo_time(text: str) -> datetime:
    """An argparse type: an ISO 8601 instant (a time without a zone is UTC)."""
    try:
        return datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected an ISO 8601 time such as 2024-06-21T10:30:00+02:00"
        ) from None


def add_cell_size(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--cell-size``: the cells of a DEM that carries no georeferencing."""
    p.add_argument(
        "--cell-size",
        type=a.CELL_SIZE,
        default=None,
        metavar="M",
        help="cell size in metres (1e-6..1e7) of a DEM without georeferencing (.npy, a "
        "bare TIFF); default: the file's own, else 1 m with a warning",
    )


def add_nodata(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--nodata``: the DEM's nodata value, overriding the file's."""
    p.add_argument("--nodata", type=float, default=None, metavar="V", help=NODATA_HELP)


def add_build_options(
    p: argparse.ArgumentParser | argparse._ArgumentGroup, *, given: bool, size: bool = True
) -> None:
    """The photo, view and DEM options of a scene build (``--coding`` and ``--view`` are the
    command's own). ``given``: no defaults, so that ``given_build_options`` can tell which
    were given; ``size=False`` leaves out ``--size`` for a program that has a ``--size`` of
    its own (the console's window)."""
    p.add_argument(
        "--photo",
        default=None,
        help="aerial photo deshaded into the albedo, or 'sample' for a sample DEM's own",
    )
    photo_sun = p.add_mutually_exclusive_group()
    photo_sun.add_argument(
        "--photo-sun",
        type=a.PHOTO_SUN,
        default=None,
        metavar="AZ,EL",
        help="sun of the photo (else --photo-time, else estimated from the photo)",
    )
    photo_sun.add_argument(
        "--photo-time",
        type=photo_time,
        default=None,
        metavar="ISO8601",
        help="when the photo was taken, e.g. 2024-06-21T10:30+02:00 (no zone: UTC); its "
        "sun comes from the sun model at the DEM's place or --photo-lat/--photo-lon",
    )
    p.add_argument(
        "--photo-lat",
        type=a.LATITUDE,
        default=None,
        metavar="DEG",
        help="latitude of the photo for --photo-time (default: the DEM's)",
    )
    p.add_argument(
        "--photo-lon",
        type=a.LONGITUDE,
        default=None,
        metavar="DEG",
        help="longitude (east) of the photo for --photo-time (default: the DEM's)",
    )
    p.add_argument(
        "--force",
        action="store_const",
        const=True,
        default=None if given else False,
        help="build even when the photo registers poorly to the DEM (warned)",
    )
    p.add_argument(
        "--eye",
        type=a.EYE,
        default=None,
        metavar="X,Y,Z",
        help="perspective eye, world metres (x east from the west column, y north from the "
        "south row, z elevation)",
    )
    p.add_argument(
        "--look",
        type=a.LOOK,
        default=None,
        metavar="AZ,PITCH",
        help="look azimuth and pitch (negative down), degrees",
    )
    p.add_argument(
        "--fov",
        type=a.FIELD_OF_VIEW,
        default=None if given else DEFAULT_FOV,
        help=f"horizontal field of view, (0, 179) degrees (default {DEFAULT_FOV:g})",
    )
    if size:
        p.add_argument(
            "--size",
            dest="scene_size",  # never the console's window --size
            type=a.SCENE_SIZE,
            default=None if given else DEFAULT_SIZE,
            metavar="WxH",
            help="perspective picture size (default {}x{}; at most {}x{}, the largest device "
            "frame)".format(*DEFAULT_SIZE, *a.MAX_PICTURE),
        )
    p.add_argument(
        "--observer",
        type=a.OBSERVER,
        default=None,
        metavar="X,Y,Z",
        help="plan view observer for depth (world metres)",
    )
    p.add_argument(
        "--z",
        type=a.Z_FACTOR,
        default=None if given else DEFAULT_Z,
        help=f"vertical exaggeration, > 0 and at most {a.MAX_Z_FACTOR:g} (default 1)",
    )
    add_cell_size(p)
    add_nodata(p)


#: The options ``add_build_options`` declares: attribute name -> flag.
BUILD_OPTIONS = {
    name: "--" + name.replace("_", "-")
    for name in (
        "photo",
        "photo_sun",
        "photo_time",
        "photo_lat",
        "photo_lon",
        "force",
        "eye",
        "look",
        "fov",
        "observer",
        "z",
        "cell_size",
        "nodata",
    )
} | {"scene_size": "--size"}


def given_build_options(args: argparse.Namespace) -> list[str]:
    """The build options given on the command line (declared with ``given=True``), as flags."""
    return [flag for name, flag in BUILD_OPTIONS.items() if getattr(args, name, None) is not None]


def read_dem(args: argparse.Namespace) -> Dem:
    """The DEM of ``--dem`` with ``--cell-size`` and ``--nodata`` (a SceneError if unusable)."""
    from station.scene.dem import load_dem

    return load_dem(args.dem, cell_size=args.cell_size, nodata=args.nodata)


def build_from_args(
    dem: Dem,
    args: argparse.Namespace,
    *,
    coding: str,
    view: str,
    albedo: str | None,
    horizon: bool = False,
) -> SceneBundle:
    """The scene of ``dem`` built with the options of ``add_build_options`` (their defaults
    where not given). ``albedo``: "photo", "constant", or None for photo exactly when a
    ``--photo`` is given; a photo albedo without ``--photo`` takes a sample DEM's own."""
    from station.scene.bundle import build_scene

    albedo = albedo or ("photo" if args.photo else "constant")
    photo = args.photo
    if albedo == "photo" and photo is None:
        photo = "sample"

    return build_scene(
        dem,
        coding=coding,
        view=view,
        photo=photo,
        photo_sun=args.photo_sun,
        photo_time=args.photo_time,
        photo_place=(args.photo_lat, args.photo_lon),
        force_photo=bool(args.force),
        albedo=albedo,
        eye=args.eye,
        look=args.look,
        fov=DEFAULT_FOV if args.fov is None else args.fov,
        size=getattr(args, "scene_size", None) or DEFAULT_SIZE,
        observer=args.observer,
        z_factor=DEFAULT_Z if args.z is None else args.z,
        nodata=args.nodata,
        horizon=horizon,
    )
