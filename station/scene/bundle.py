"""The scene bundle: banks, their codings and the float attributes in one file.

A bundle is one ``.npz`` archive (as ``np.savez_compressed`` writes it): ``bank_<name>``
uint8 (H, W) arrays, the float64 attributes (``attr_normals``, ``attr_albedo``,
``attr_depth``, ``attr_mask``) and ``manifest``, a JSON document (as uint8 bytes) with
``format: "aspect-scene"``, ``version: 1``, the per-bank codings, the geometry (cell size,
view parameters) and the provenance (source, sample, photo, date built, software version).

``SceneBundle.load`` validates all of it, so a wrong, truncated or tampered file is a
:class:`SceneError` in one line naming what is wrong, not a crash or a garbage picture. It
trusts none of the sizes the file declares: the manifest's picture size is checked against
a limit, and every array's header against the shape and dtype the manifest implies, before
anything is decompressed or allocated (``station.files.arrays``). Then the values: the
manifest holds no NaN or infinity, normals are finite and of unit length, depth finite and
non-negative, albedo finite in 0..1, every coding range finite with ``lo < hi``. A file is
written whole or not at all (``station.files.atomic``), and never with a non-finite number.

``build_scene`` records one line per doubtful result in ``SceneBundle.warnings`` (stored
in the manifest, so a loaded bundle has them too): a nodata sentinel guessed in the DEM,
an orientation coding whose predicted error on this scene is far above its usual level
(``station.scene.quality.coding_warning``).

``build_scene`` times its own stages and returns them with the bundle
(``SceneBundle.timings``, see :data:`BUILD_STAGES`).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import threading
import time
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from station.errors import SceneError
from station.files.arrays import ArrayFileError, NpzArchive
from station.files.atomic import atomic_write
from station.scene.attributes import SceneAttributes
from station.scene.codings import (
    AlbedoCoding,
    BankCoding,
    DepthCoding,
    OrientationKind,
    coding_from_json,
    fit_orientation,
)
from station.scene.dem import Dem, load_dem
from station.scene.grid import MAX_CELLS
from station.scene.horizon import add_horizon  # also registers the horizon bank codings
from station.scene.orientation import horn_normals
from station.scene.photo import (
    albedo_from_photo,
    photo_sun_from_time,
    read_photo,
    sample_photo,
)
from station.scene.quality import _WARN_PIXELS as WARN_PIXELS
from station.scene.quality import coding_warning
from station.scene.views import Camera, default_camera, perspective_view, plan_view

__all__ = [
    "BUILD_STAGES",
    "FORMAT",
    "MAX_MANIFEST_BYTES",
    "VERSION",
    "BuildTimings",
    "SceneBundle",
    "build_scene",
    "load_scene",
]

FORMAT = "aspect-scene"
VERSION = 1
#: Largest manifest accepted, bytes (a palette coding makes it about 20 kB).
MAX_MANIFEST_BYTES = 1 << 24
_ATTRS = ("normals", "albedo", "depth", "mask")

#: The stages of :func:`build_scene`, in order; a build records those it runs:
#: ``read_dem`` (reading or synthesising the DEM; ~0 for a :class:`Dem` passed in),
#: ``orientation`` (Horn's normals), ``constant_albedo`` or ``photo_albedo`` (reading,
#: registering and deshading the photograph), ``view`` (plan or perspective attributes),
#: ``coding_fit`` and ``coding_encode`` (the orientation coding and its banks),
#: ``albedo_banks`` (photo albedo only), ``depth_coding`` (fit and bank), ``manifest``
#: (metadata and provenance) and ``write`` (only with ``out``: the bundle file).
BUILD_STAGES = (
    "read_dem",
    "orientation",
    "constant_albedo",
    "photo_albedo",
    "view",
    "coding_fit",
    "coding_encode",
    "albedo_banks",
    "depth_coding",
    "manifest",
    "write",
)


def _software_version() -> str:
    try:
        return version("aspect-station")
    except PackageNotFoundError:  # not installed as a distribution (running from a source tree)
        return "unknown"


@dataclass(frozen=True)
class BuildTimings:
    """Where the time of one :func:`build_scene` call went.

    Attributes
    ----------
    stages : dict of str to float
        Wall-clock seconds per stage (names from :data:`BUILD_STAGES`), in pipeline order.
        The stages follow one another with no gap, so they add up to ``total``.
    total : float
        Wall-clock seconds of the whole build.
    """

    stages: dict[str, float]
    total: float


class _Laps:
    """A lap timer: each ``lap(name)`` charges the time since the previous lap to ``name``."""

    def __init__(self) -> None:
        self._start = self._last = time.perf_counter()
        self._stages: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self._stages[name] = self._stages.get(name, 0.0) + (now - self._last)
        self._last = now

    def result(self) -> BuildTimings:
        return BuildTimings(stages=dict(self._stages), total=self._last - self._start)


@dataclass
class SceneBundle:
    """A scene ready for the compiler: banks (uint8 (H, W)), their codings, attributes, meta.

    ``meta`` keys: ``format``, ``version``, ``orientation`` (the coding's name, as stored;
    :attr:`orientation_kind` is what the banks hold), ``albedo``
    (``{"mode": "constant"|"photo", ...}``), ``geometry`` (view, cell size, observer or
    camera), ``dem`` (what was read), ``provenance`` (source, sample, photo, built, software),
    ``warnings`` (one-line warnings about the result, optional), ``horizon`` (with horizon
    banks: their sectors; a perspective view's also ``dem_shape``). ``timings`` are the
    stage times of the build that made it (None for a loaded bundle); they are not stored in
    the file. ``dem_elevation`` is the DEM grid (metres) of a perspective scene with horizon
    banks, for their exact reference (a plan view's is ``attributes.elevation``).
    """

    attributes: SceneAttributes
    banks: dict[str, np.ndarray]
    codings: dict[str, BankCoding]
    meta: dict[str, Any] = field(default_factory=dict)
    timings: BuildTimings | None = field(default=None, compare=False, repr=False)
    dem_elevation: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.attributes.shape

    @property
    def warnings(self) -> tuple[str, ...]:
        """One line per doubtful result of the build (a nodata sentinel guessed, a coding
        far worse than usual on this scene), for the programs to print; () when none."""
        return tuple(str(w) for w in self.meta.get("warnings", ()))

    @property
    def orientation_kind(self) -> OrientationKind:
        """Which banks hold the normal (from the bank names; SceneError if none do)."""
        return OrientationKind.of_banks(self.banks)

    def manifest(self) -> dict[str, Any]:
        """The JSON manifest stored in the file."""
        m = dict(self.meta)
        m["format"] = FORMAT
        m["version"] = VERSION
        m["size"] = [self.shape[1], self.shape[0]]
        m["banks"] = list(self.banks)
        m["codings"] = {name: c.to_json() for name, c in self.codings.items()}
        return m

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the bundle as one compressed archive at ``path``, atomically."""
        arrays: dict[str, np.ndarray] = {
            f"bank_{k}": np.ascontiguousarray(v, dtype=np.uint8) for k, v in self.banks.items()
        }
        for name in _ATTRS:
            arrays[f"attr_{name}"] = getattr(self.attributes, name)
        if self.attributes.elevation is not None:  # with horizon banks (station.scene.horizon)
            arrays["attr_elevation"] = self.attributes.elevation
        if self.dem_elevation is not None:  # a perspective view's, with horizon banks
            if not np.isfinite(self.dem_elevation).all():
                raise SceneError(f"scene {str(path)!r}: not written: the DEM is not finite")
            arrays["dem_elevation"] = np.asarray(self.dem_elevation, dtype=np.float64)
        try:
            text = json.dumps(self.manifest(), indent=1, sort_keys=True, allow_nan=False)
        except ValueError:
            raise SceneError(
                f"scene {str(path)!r}: not written: the manifest holds a NaN or infinite number"
            ) from None
        arrays["manifest"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
        out = Path(path)
        # What np.savez_compressed writes: one deflated .npy member per array.
        with atomic_write(out) as f, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, array in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
        return out

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, max_cells: int = MAX_CELLS) -> SceneBundle:
        """Read and validate a bundle; any problem is a :class:`SceneError` naming it.

        Parameters
        ----------
        path : str or path
            The ``.scene`` file.
        max_cells : int
            Largest picture (pixels) accepted, checked from the manifest before any array
            is read.
        """
        p = Path(path)
        where = repr(str(p))
        if not p.is_file():
            raise SceneError(f"scene {where}: no such file")
        if not zipfile.is_zipfile(p):
            raise SceneError(
                f"scene {where}: not a scene bundle (not an .npz archive), or truncated"
            )
        try:
            with NpzArchive(p) as npz:
                if "manifest" not in npz:
                    raise SceneError(f"scene {where}: not a scene bundle (no manifest)")
                manifest = _read_manifest(npz, where)
                h, w = _check_manifest(manifest, where, max_cells)
                banks = {
                    name: _read_array(npz, f"bank_{name}", f"bank {name!r}", (h, w), "u", where)
                    for name in manifest["banks"]
                }
                attrs = {
                    name: _read_array(
                        npz,
                        f"attr_{name}",
                        f"attribute {name!r}",
                        (h, w, 3) if name in ("normals", "albedo") else (h, w),
                        "b" if name == "mask" else "f",
                        where,
                    )
                    for name in _ATTRS
                }
                if "attr_elevation" in npz:  # with horizon banks (station.scene.horizon)
                    attrs["elevation"] = _read_array(
                        npz, "attr_elevation", "attribute 'elevation'", (h, w), "f", where
                    )
                dem = None
                if "dem_elevation" in npz:  # a perspective view's, with horizon banks
                    shape = _dem_shape(manifest, where, max_cells)
                    dem = _read_array(npz, "dem_elevation", "the DEM", shape, "f", where)
        except SceneError:
            raise
        except (
            ArrayFileError,
            OSError,
            ValueError,
            EOFError,
            KeyError,
            zipfile.BadZipFile,
            zlib.error,
            UnicodeDecodeError,
        ) as exc:
            raise SceneError(f"scene {where}: unreadable or truncated ({exc})") from exc
        try:
            attributes = SceneAttributes(**attrs)
        except ValueError as exc:
            raise SceneError(f"scene {where}: {exc}") from exc
        _check_attributes(attributes, where)
        codings: dict[str, BankCoding] = {}
        for name, c in manifest["codings"].items():
            try:
                codings[name] = coding_from_json(c)
            except SceneError as exc:
                raise SceneError(f"scene {where}: bank {name!r}: {exc}") from None
        missing = set(banks) - set(codings)
        if missing:
            raise SceneError(f"scene {where}: banks without a coding: {sorted(missing)}")
        if dem is not None and not np.isfinite(dem).all():
            raise SceneError(f"scene {where}: the DEM holds NaN or infinite values")
        meta = {k: v for k, v in manifest.items() if k not in ("banks", "codings")}
        bundle = cls(
            attributes=attributes,
            banks=banks,
            codings=codings,
            meta=meta,
            dem_elevation=None if dem is None else np.asarray(dem, dtype=np.float64),
        )
        try:
            bundle.orientation_kind  # noqa: B018 (raises when no bank holds the normal)
        except SceneError as exc:
            raise SceneError(f"scene {where}: {exc}") from None
        return bundle


#: Largest departure of a stored normal's length from 1 (they are float64 unit vectors).
UNIT_TOLERANCE = 1e-6


def _check_attributes(a: SceneAttributes, where: str) -> None:
    """Refuse attribute values no build writes: the renderer would shade garbage."""
    if not np.isfinite(a.normals).all():
        raise SceneError(f"scene {where}: attribute 'normals' holds NaN or infinite values")
    length = np.sqrt(np.einsum("...i,...i->...", a.normals, a.normals))
    worst = float(np.abs(length - 1.0).max())
    if worst > UNIT_TOLERANCE:
        raise SceneError(
            f"scene {where}: attribute 'normals' are not unit vectors "
            f"(a length is off by {worst:.3g})"
        )
    if not np.isfinite(a.depth).all():
        raise SceneError(f"scene {where}: attribute 'depth' holds NaN or infinite values")
    if float(a.depth.min()) < 0:
        raise SceneError(f"scene {where}: attribute 'depth' is negative ({a.depth.min():g})")
    if not np.isfinite(a.albedo).all():
        raise SceneError(f"scene {where}: attribute 'albedo' holds NaN or infinite values")
    if float(a.albedo.min()) < 0 or float(a.albedo.max()) > 1:
        raise SceneError(f"scene {where}: attribute 'albedo' is outside 0..1")


def _read_manifest(npz: NpzArchive, where: str) -> dict[str, Any]:
    header = npz.header("manifest")
    if header.dtype != np.uint8 or len(header.shape) != 1:
        raise SceneError(
            f"scene {where}: the manifest is {header.dtype} {header.shape}, not uint8 bytes"
        )
    if header.nbytes > MAX_MANIFEST_BYTES:
        raise SceneError(
            f"scene {where}: a manifest of {header.nbytes} bytes exceeds the "
            f"limit of {MAX_MANIFEST_BYTES}"
        )
    raw = npz.read("manifest", max_bytes=MAX_MANIFEST_BYTES)
    manifest = json.loads(raw.tobytes().decode("utf-8"), parse_constant=_non_finite(where))
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise SceneError(f"scene {where}: not an {FORMAT!r} manifest")
    return manifest


def _non_finite(where: str) -> Callable[[str], float]:
    def refuse(name: str) -> float:
        raise SceneError(f"scene {where}: the manifest holds a non-finite number ({name})")

    return refuse


def _check_manifest(m: dict[str, Any], where: str, max_cells: int) -> tuple[int, int]:
    """Check the manifest's keys and picture size; returns (H, W)."""
    if "version" not in m:
        raise SceneError(f"scene {where}: manifest has no version")
    if m["version"] != VERSION:
        raise SceneError(
            f"scene {where}: manifest version {m['version']!r} not supported (expected {VERSION})"
        )
    for key in ("size", "banks", "codings"):
        if key not in m:
            raise SceneError(f"scene {where}: manifest lacks {key!r}")
    size = m["size"]
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
    ):
        raise SceneError(f"scene {where}: manifest size {size!r} is not [width, height]")
    w, h = size
    if w * h > max_cells:
        raise SceneError(
            f"scene {where}: {w}x{h} = {w * h} pixels exceeds the limit of {max_cells}"
        )
    if not (isinstance(m["banks"], list) and all(isinstance(b, str) for b in m["banks"])):
        raise SceneError(f"scene {where}: manifest banks {m['banks']!r} are not names")
    if not isinstance(m["codings"], dict):
        raise SceneError(f"scene {where}: manifest codings are not a mapping")
    notes = m.get("warnings", [])
    if not (isinstance(notes, list) and all(isinstance(n, str) for n in notes)):
        raise SceneError(f"scene {where}: manifest warnings are not a list of lines")
    return h, w


def _dem_shape(m: dict[str, Any], where: str, max_cells: int) -> tuple[int, int]:
    """The (H, W) of a stored DEM, from the manifest's ``horizon.dem_shape`` (checked
    against the limit before the array is read)."""
    shape = (
        (m.get("horizon") or {}).get("dem_shape") if isinstance(m.get("horizon"), dict) else None
    )
    if not (
        isinstance(shape, list)
        and len(shape) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 2 for v in shape)
    ):
        raise SceneError(f"scene {where}: manifest horizon dem_shape {shape!r} is not [rows, cols]")
    h, w = shape
    if h * w > max_cells:
        raise SceneError(f"scene {where}: a DEM of {h}x{w} cells exceeds the limit of {max_cells}")
    return h, w


def _read_array(
    npz: NpzArchive, member: str, what: str, shape: tuple[int, ...], kind: str, where: str
) -> np.ndarray:
    """One array, read only if its header declares ``shape`` and a dtype of ``kind``
    (``u``: uint8, ``b``: bool, ``f``: float of at most 8 bytes)."""
    if member not in npz:
        raise SceneError(f"scene {where}: {what} missing")
    header = npz.header(member)
    dtype = header.dtype
    ok = {
        "u": dtype == np.uint8,
        "b": dtype == np.bool_,
        "f": dtype.kind == "f" and dtype.itemsize <= 8,
    }[kind]
    if not ok or header.shape != shape:
        expected = {"u": "uint8", "b": "bool", "f": "float"}[kind]
        raise SceneError(
            f"scene {where}: {what} is {dtype} {header.shape}, expected {expected} {shape}"
        )
    return npz.read(member, max_bytes=header.nbytes)


# ------------------------------------------------------------------ building


Photo = str | os.PathLike[str] | np.ndarray


def _photo_albedo(
    dem: Dem,
    normals: np.ndarray,
    photo: Photo | None,
    photo_sun: tuple[float, float] | None,
    source: str,
    photo_time: _dt.datetime | None = None,
    place: tuple[float | None, float | None] = (None, None),
    force: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Albedo (H, W, 3) on the DEM grid from an aerial photograph (``photo``), and what the
    manifest records of it."""
    info: dict[str, Any] = {}
    sun: tuple[float, float] | None
    if photo is None or (isinstance(photo, str) and photo == "sample"):
        sample = source[len("sample:") :] if source.startswith("sample:") else None
        if sample is None:
            raise SceneError("--albedo photo needs --photo FILE (only sample DEMs have a photo)")
        sp = sample_photo(sample)
        image, sun = sp.image, (photo_sun if photo_sun is not None else sp.sun)
        info["photo"] = f"sample:{sample}"
    elif isinstance(photo, np.ndarray):
        image, sun = photo, photo_sun
        info["photo"] = "array"
    else:
        image = read_photo(photo)
        sun = photo_sun
        info["photo"] = os.fspath(photo)
    if photo_time is not None:  # the sun where and when the photo was taken
        if photo_sun is not None:
            raise SceneError("give the photo's sun or its time, not both")
        sun, when = photo_sun_from_time(photo_time, dem.meta, *place)
        info.update(when)
    result = albedo_from_photo(image, normals, ~dem.nodata, sun=sun, force=force)
    info.update(result.quality(), warnings=list(result.warnings))
    info["photo_sun_source"] = (
        "estimated"
        if result.sun_estimated
        else "time"
        if photo_time
        else "given"
        if photo_sun
        else "sample"
    )
    info["photo_sun"] = [float(v) for v in result.sun]
    info["photo_sun_estimated"] = bool(result.sun_estimated)
    info["filled_fraction"] = float(np.mean(result.filled))
    info["registration"] = _plain(result.registration)
    albedo = np.clip(np.asarray(result.albedo, dtype=np.float64), 0.0, 1.0)
    return albedo, info


def build_scene(
    dem_source: str | Dem,
    coding: str = "paper44",
    view: str = "plan",
    photo: Photo | None = None,
    photo_sun: tuple[float, float] | None = None,
    *,
    photo_time: _dt.datetime | None = None,
    photo_place: tuple[float | None, float | None] = (None, None),
    force_photo: bool = False,
    albedo: str | None = None,
    constant_albedo: tuple[float, float, float] = (1.0, 1.0, 1.0),
    camera: Camera | None = None,
    eye: tuple[float, float, float] | None = None,
    look: tuple[float, float] | None = None,
    fov: float = 60.0,
    size: tuple[int, int] = (512, 384),
    observer: tuple[float, float, float] | None = None,
    z_factor: float = 1.0,
    nodata: float | None = None,
    out: str | os.PathLike[str] | None = None,
    horizon: bool = False,
) -> SceneBundle:
    """Build a scene bundle from a DEM (and optionally an aerial photograph).

    Parameters
    ----------
    dem_source : str or Dem
        Anything :func:`station.scene.dem.load_dem` reads, or a loaded :class:`Dem`.
    coding : {"paper44", "palette", "linear3", "pair88"}
        Orientation coding.
    view : {"plan", "perspective"}
        Plan: the DEM raster itself; perspective: rendered from ``camera`` (or ``eye``,
        ``look`` = (azimuth, pitch) degrees, ``fov`` degrees, ``size`` = (W, H)).
    photo : path, "sample", ndarray or None
        Aerial photograph to deshade into albedo (``"sample"`` for a sample DEM's own).
    photo_sun : (azimuth, elevation) degrees of the photo's sun; estimated when None.
    photo_time, photo_place : when the photo was taken (naive = UTC) and (lat, lon), each
        None for the DEM's own place: the sun from the sun model instead of ``photo_sun``.
    force_photo : keep a photo that registers below ``photo.MIN_CORRELATION`` (warned).
    albedo : {"constant", "photo"}; default "photo" when a photo is given, else "constant".
        A constant-albedo scene has no albedo banks (``constant_albedo`` in the attributes).
    observer : plan view observer (world metres); default overhead, 3x the relief up.
    z_factor : vertical exaggeration applied to the elevations.
    nodata : the DEM's nodata value, overriding the file's (see :func:`load_dem`).
    horizon : bool
        Also the horizon and sky-view banks for shadows and sky light
        (``station.scene.horizon``), with the elevation kept for their reference (a
        perspective view's DEM grid as ``dem_elevation``).
    out : path, optional
        Also write the bundle there (:meth:`SceneBundle.save`), timed as stage ``write``.

    Returns
    -------
    SceneBundle
        With ``timings``: the seconds of each stage (:data:`BUILD_STAGES`) and the total,
        and ``warnings``: the DEM reader's and the coding check's one-line warnings.

    Examples
    --------
    >>> b = build_scene("synthetic:64x48:1", coding="paper44")
    >>> list(b.timings.stages)[:4]
    ['read_dem', 'orientation', 'constant_albedo', 'view']
    """
    laps = _Laps()
    if view not in ("plan", "perspective"):
        raise SceneError(f"unknown view {view!r}; use 'plan' or 'perspective'")
    mode = albedo or ("photo" if photo is not None else "constant")
    if mode not in ("constant", "photo"):
        raise SceneError(f"unknown albedo mode {mode!r}; use 'constant' or 'photo'")
    dem = dem_source if isinstance(dem_source, Dem) else load_dem(dem_source, nodata=nodata)
    if not (np.isfinite(z_factor) and z_factor > 0):
        raise SceneError(f"z factor {z_factor} must be a positive finite number")
    if observer is not None and not all(np.isfinite(v) for v in observer):
        raise SceneError(f"observer {tuple(observer)} must be finite")
    source = dem.meta.get("source", "array") if isinstance(dem_source, Dem) else str(dem_source)
    laps.lap("read_dem")
    elevation = dem.elevation * z_factor if z_factor != 1.0 else dem.elevation
    normals = horn_normals(elevation, dem.cell_x, dem.cell_y)
    laps.lap("orientation")
    albedo_info: dict[str, Any] = {"mode": mode}
    if mode == "photo":
        grid_albedo, photo_info = _photo_albedo(
            dem, normals, photo, photo_sun, source, photo_time, photo_place, force_photo
        )
        albedo_info.update(photo_info)
        laps.lap("photo_albedo")
    else:
        value = np.clip(np.asarray(constant_albedo, dtype=np.float64), 0.0, 1.0)
        grid_albedo = np.broadcast_to(value, normals.shape)
        albedo_info["value"] = value.tolist()
        laps.lap("constant_albedo")
    if view == "plan":
        attrs, geometry = plan_view(
            elevation, dem.cell_x, dem.cell_y, normals, grid_albedo, dem.nodata, observer
        )
    else:
        if camera is None:
            try:
                base = default_camera(elevation, dem.cell_x, dem.cell_y, size[0], size[1], fov)
                az, pitch = look if look is not None else (base.azimuth, base.pitch)
                at = base.eye if eye is None else (float(eye[0]), float(eye[1]), float(eye[2]))
                camera = Camera(
                    eye=at, azimuth=az, pitch=pitch, fov=fov, width=size[0], height=size[1]
                )
            except ValueError as exc:
                raise SceneError(f"bad camera: {exc}") from exc
        attrs, geometry = perspective_view(
            elevation, dem.cell_x, dem.cell_y, normals, grid_albedo, dem.nodata, camera
        )
    geometry.update(cell=[dem.cell_x, dem.cell_y], z_factor=z_factor)
    laps.lap("view")
    orient = fit_orientation(coding, attrs.normals, attrs.mask)
    warnings = list(dem.warnings) + albedo_info.pop("warnings", [])
    poor = coding_warning(*_warning_sample(attrs.normals, attrs.mask), orient)
    if poor is not None:
        warnings.append(poor)
    laps.lap("coding_fit")
    banks = dict(orient.encode(attrs.normals))
    codings: dict[str, BankCoding] = dict(orient.bank_codings())
    laps.lap("coding_encode")
    if mode == "photo":
        for k, ch in enumerate("rgb"):
            ac = AlbedoCoding(ch)
            banks[f"albedo_{ch}"] = ac.encode(attrs.albedo[..., k])
            codings[f"albedo_{ch}"] = ac
        laps.lap("albedo_banks")
    dc = DepthCoding.fit(attrs.depth, attrs.mask)
    banks["depth"] = dc.encode(attrs.depth, attrs.mask)
    codings["depth"] = dc
    laps.lap("depth_coding")
    meta = {
        "orientation": orient.name,
        "albedo": albedo_info,
        "geometry": geometry,
        "dem": {k: v for k, v in dem.meta.items() if _jsonable(v)},
        "provenance": {
            "source": source,
            "sample": dem.meta.get("sample"),
            "photo": albedo_info.get("photo"),
            "built": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "software": f"aspect-station {_software_version()}",
        },
        "format": FORMAT,
        "version": VERSION,
    }
    if warnings:
        meta["warnings"] = warnings
    bundle = SceneBundle(attributes=attrs, banks=banks, codings=codings, meta=meta)
    if horizon:
        add_horizon(bundle, elevation)
    laps.lap("manifest")
    if out is not None:
        bundle.save(out)
        laps.lap("write")
    bundle.timings = laps.result()
    return bundle


def _warning_sample(normals: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The terrain normals :func:`coding_warning` samples, as (M, 1, 3) with an all-True
    mask: the same evenly spread pixels it would pick itself, found without gathering
    every terrain normal first (400 MB at 4096^2)."""
    flat = np.asarray(mask, dtype=bool).ravel()
    count = int(np.count_nonzero(flat))
    step = max(1, count // WARN_PIXELS)
    where = np.flatnonzero(flat)[::step] if count < flat.size else np.arange(0, count, step)
    sample = np.ascontiguousarray(normals.reshape(-1, 3)[where][:, None, :])
    return sample, np.ones(sample.shape[:2], dtype=bool)


def _plain(v: object) -> Any:
    """A JSON-friendly copy of a dataclass / numpy value (for the manifest)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist() if v.size <= 64 else f"array{v.shape}"
    if isinstance(v, np.generic):
        return v.item()
    return v if _jsonable(v) else str(v)


def _jsonable(v: object) -> bool:
    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return True


_CACHE: dict[tuple[str, str, str, str], SceneBundle] = {}
_CACHE_LOCK = threading.Lock()


def load_scene(
    spec: str, coding: str = "paper44", view: str = "plan", albedo: str = "constant"
) -> SceneBundle:
    """A bundle file, or ``sample:NAME`` built on the fly and cached in-process.

    The cache key is (spec, coding, view, albedo); cached bundles are shared, so callers
    must not modify their arrays (they are made read-only). The one addition allowed is
    ``station.scene.horizon.add_horizon``'s: it only adds banks, computed from the sample's
    own DEM, so every user of the bundle may have them. For a bundle file, ``coding``,
    ``view`` and ``albedo`` are ignored (the file says what it holds).
    """
    if not spec.startswith("sample:"):
        return SceneBundle.load(spec)
    key = (spec, coding, view, albedo)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    bundle = build_scene(
        spec, coding=coding, view=view, photo="sample" if albedo == "photo" else None, albedo=albedo
    )
    for arr in (
        *bundle.banks.values(),
        bundle.attributes.normals,
        bundle.attributes.albedo,
        bundle.attributes.depth,
        bundle.attributes.mask,
    ):
        arr.setflags(write=False)
    with _CACHE_LOCK:
        _CACHE.setdefault(key, bundle)
        return _CACHE[key]
