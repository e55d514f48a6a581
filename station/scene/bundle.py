"""The scene bundle: banks, their codings and the float attributes in one file.

A bundle is one ``np.savez_compressed`` archive: ``bank_<name>`` uint8 (H, W) arrays, the
float64 attributes (``attr_normals``, ``attr_albedo``, ``attr_depth``, ``attr_mask``) and
``manifest``, a JSON document (as uint8 bytes) with ``format: "aspect-scene"``,
``version: 1``, the per-bank codings, the geometry (cell size, view parameters) and the
provenance (source, sample, photo, date built, software version). ``SceneBundle.load``
validates all of it, so a wrong or truncated file is a :class:`SceneError`, not a crash.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import threading
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from station.errors import SceneError
from station.scene.attributes import SceneAttributes
from station.scene.codings import (
    AlbedoCoding,
    BankCoding,
    DepthCoding,
    coding_from_json,
    fit_orientation,
)
from station.scene.dem import Dem, load_dem
from station.scene.orientation import horn_normals
from station.scene.views import Camera, default_camera, perspective_view, plan_view

__all__ = ["FORMAT", "VERSION", "SceneBundle", "build_scene", "load_scene"]

FORMAT = "aspect-scene"
VERSION = 1
_ATTRS = ("normals", "albedo", "depth", "mask")


def _software_version() -> str:
    try:
        from importlib.metadata import version

        return version("aspect-station")
    except Exception:  # not installed as a distribution (running from a source tree)
        return "unknown"


@dataclass
class SceneBundle:
    """A scene ready for the compiler: banks (uint8 (H, W)), their codings, attributes, meta.

    ``meta`` keys: ``format``, ``version``, ``orientation`` (the coding's name), ``albedo``
    (``{"mode": "constant"|"photo", ...}``), ``geometry`` (view, cell size, observer or
    camera), ``dem`` (what was read), ``provenance`` (source, sample, photo, built, software).
    """

    attributes: SceneAttributes
    banks: dict[str, np.ndarray]
    codings: dict[str, BankCoding]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.attributes.shape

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
        """Write the bundle as one compressed archive (exactly at ``path``)."""
        arrays: dict[str, np.ndarray] = {f"bank_{k}": np.ascontiguousarray(v, dtype=np.uint8)
                                         for k, v in self.banks.items()}
        for name in _ATTRS:
            arrays[f"attr_{name}"] = getattr(self.attributes, name)
        text = json.dumps(self.manifest(), indent=1, sort_keys=True)
        arrays["manifest"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, out)
        return out

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SceneBundle:
        """Read and validate a bundle; any problem is a :class:`SceneError` naming it."""
        p = Path(path)
        if not p.is_file():
            raise SceneError(f"scene {str(p)!r}: no such file")
        if not zipfile.is_zipfile(p):
            raise SceneError(f"scene {str(p)!r}: not a scene bundle (not an .npz archive), "
                             "or truncated")
        try:
            with np.load(p, allow_pickle=False) as data:
                files = set(data.files)
                if "manifest" not in files:
                    raise SceneError(f"scene {str(p)!r}: not a scene bundle (no manifest)")
                manifest = json.loads(bytes(data["manifest"]).decode("utf-8"))
                _check_manifest(manifest, str(p))
                banks = {}
                for name in manifest["banks"]:
                    if f"bank_{name}" not in files:
                        raise SceneError(f"scene {str(p)!r}: bank {name!r} missing")
                    banks[name] = np.asarray(data[f"bank_{name}"])
                attrs = {}
                for name in _ATTRS:
                    if f"attr_{name}" not in files:
                        raise SceneError(f"scene {str(p)!r}: attribute {name!r} missing")
                    attrs[name] = np.asarray(data[f"attr_{name}"])
        except SceneError:
            raise
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error,
                UnicodeDecodeError) as exc:
            raise SceneError(f"scene {str(p)!r}: unreadable or truncated ({exc})") from exc
        try:
            attributes = SceneAttributes(**attrs)
        except ValueError as exc:
            raise SceneError(f"scene {str(p)!r}: {exc}") from exc
        w, h = manifest["size"]
        for name, bank in banks.items():
            if bank.dtype != np.uint8 or bank.shape != (h, w):
                raise SceneError(
                    f"scene {str(p)!r}: bank {name!r} is {bank.dtype} {bank.shape}, "
                    f"expected uint8 {(h, w)}"
                )
        if attributes.shape != (h, w):
            raise SceneError(f"scene {str(p)!r}: attributes are {attributes.shape}, not {(h, w)}")
        codings = {name: coding_from_json(c) for name, c in manifest["codings"].items()}
        missing = set(banks) - set(codings)
        if missing:
            raise SceneError(f"scene {str(p)!r}: banks without a coding: {sorted(missing)}")
        meta = {k: v for k, v in manifest.items() if k not in ("banks", "codings")}
        return cls(attributes=attributes, banks=banks, codings=codings, meta=meta)


def _check_manifest(m: Any, where: str) -> None:
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise SceneError(f"scene {where!r}: not an {FORMAT!r} manifest")
    if "version" not in m:
        raise SceneError(f"scene {where!r}: manifest has no version")
    if m["version"] != VERSION:
        raise SceneError(
            f"scene {where!r}: manifest version {m['version']!r} not supported (expected {VERSION})"
        )
    for key in ("size", "banks", "codings"):
        if key not in m:
            raise SceneError(f"scene {where!r}: manifest lacks {key!r}")


# ------------------------------------------------------------------ building


def _photo_albedo(dem: Dem, normals: np.ndarray, photo: Any, photo_sun: Any,
                  source: str) -> tuple[np.ndarray, dict[str, Any]]:
    """Albedo (H, W, 3) on the DEM grid from an aerial photograph (``photo``), and what the
    manifest records of it."""
    from station.scene import photo as photo_mod

    info: dict[str, Any] = {}
    if photo is None or (isinstance(photo, str) and photo == "sample"):
        sample = source[len("sample:"):] if source.startswith("sample:") else None
        if sample is None:
            raise SceneError("--albedo photo needs --photo FILE (only sample DEMs have a photo)")
        sp = photo_mod.sample_photo(sample)
        image, sun = sp.image, (photo_sun if photo_sun is not None else sp.sun)
        info["photo"] = f"sample:{sample}"
    elif isinstance(photo, np.ndarray):
        image, sun = photo, photo_sun
        info["photo"] = "array"
    else:
        image = _read_photo(str(photo))
        sun = photo_sun
        info["photo"] = str(photo)
    result = photo_mod.albedo_from_photo(image, normals, ~dem.nodata, sun=sun)
    info["photo_sun"] = [float(v) for v in result.sun]
    info["photo_sun_estimated"] = bool(result.sun_estimated)
    info["filled_fraction"] = float(np.mean(result.filled))
    info["registration"] = _plain(result.registration)
    albedo = np.clip(np.asarray(result.albedo, dtype=np.float64), 0.0, 1.0)
    return albedo, info


def _read_photo(path: str) -> np.ndarray:
    if not Path(path).is_file():
        raise SceneError(f"photo {path!r}: no such file")
    try:
        from skimage import io as skio

        img = np.asarray(skio.imread(path))
    except Exception as exc:  # imageio/PIL raise assorted types on a bad file
        raise SceneError(f"photo {path!r}: cannot read: {exc}") from exc
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    if img.ndim != 3 or img.shape[-1] < 3:
        raise SceneError(f"photo {path!r}: expected an RGB image, got shape {img.shape}")
    img = img[..., :3]
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img / max(float(img.max()), 1.0) * 255), 0, 255).astype(np.uint8)
    return img


def build_scene(
    dem_source: str | Dem,
    coding: str = "paper44",
    view: str = "plan",
    photo: Any = None,
    photo_sun: tuple[float, float] | None = None,
    *,
    albedo: str | None = None,
    constant_albedo: tuple[float, float, float] = (1.0, 1.0, 1.0),
    camera: Camera | None = None,
    eye: tuple[float, float, float] | None = None,
    look: tuple[float, float] | None = None,
    fov: float = 60.0,
    size: tuple[int, int] = (512, 384),
    observer: tuple[float, float, float] | None = None,
    z_factor: float = 1.0,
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
    albedo : {"constant", "photo"}; default "photo" when a photo is given, else "constant".
        A constant-albedo scene has no albedo banks (``constant_albedo`` in the attributes).
    observer : plan view observer (world metres); default overhead, 3x the relief up.
    z_factor : vertical exaggeration applied to the elevations.

    Returns
    -------
    SceneBundle
    """
    dem = dem_source if isinstance(dem_source, Dem) else load_dem(dem_source)
    source = dem.meta.get("source", "array") if isinstance(dem_source, Dem) else str(dem_source)
    if view not in ("plan", "perspective"):
        raise SceneError(f"unknown view {view!r}; use 'plan' or 'perspective'")
    mode = albedo or ("photo" if photo is not None else "constant")
    if mode not in ("constant", "photo"):
        raise SceneError(f"unknown albedo mode {mode!r}; use 'constant' or 'photo'")
    elevation = dem.elevation * z_factor if z_factor != 1.0 else dem.elevation
    normals = horn_normals(elevation, dem.cell_x, dem.cell_y)
    albedo_info: dict[str, Any] = {"mode": mode}
    if mode == "photo":
        grid_albedo, photo_info = _photo_albedo(dem, normals, photo, photo_sun, source)
        albedo_info.update(photo_info)
    else:
        value = np.clip(np.asarray(constant_albedo, dtype=np.float64), 0.0, 1.0)
        grid_albedo = np.broadcast_to(value, normals.shape)
        albedo_info["value"] = value.tolist()
    if view == "plan":
        attrs, geometry = plan_view(elevation, dem.cell_x, dem.cell_y, normals,
                                    grid_albedo, dem.nodata, observer)
    else:
        if camera is None:
            try:
                base = default_camera(elevation, dem.cell_x, dem.cell_y, size[0], size[1], fov)
                az, pitch = look if look is not None else (base.azimuth, base.pitch)
                camera = Camera(eye=tuple(eye) if eye is not None else base.eye, azimuth=az,
                                pitch=pitch, fov=fov, width=size[0], height=size[1])
            except ValueError as exc:
                raise SceneError(f"bad camera: {exc}") from exc
        attrs, geometry = perspective_view(elevation, dem.cell_x, dem.cell_y, normals,
                                           grid_albedo, dem.nodata, camera)
    geometry.update(cell=[dem.cell_x, dem.cell_y], z_factor=z_factor)
    orient = fit_orientation(coding, attrs.normals, attrs.mask)
    banks = dict(orient.encode(attrs.normals))
    codings: dict[str, BankCoding] = dict(orient.bank_codings())
    if mode == "photo":
        for k, ch in enumerate("rgb"):
            ac = AlbedoCoding(ch)
            banks[f"albedo_{ch}"] = ac.encode(attrs.albedo[..., k])
            codings[f"albedo_{ch}"] = ac
    dc = DepthCoding.fit(attrs.depth, attrs.mask)
    banks["depth"] = dc.encode(attrs.depth, attrs.mask)
    codings["depth"] = dc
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
    return SceneBundle(attributes=attrs, banks=banks, codings=codings, meta=meta)


def _plain(v: Any) -> Any:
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


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return True


_CACHE: dict[tuple[str, str, str, str], SceneBundle] = {}
_CACHE_LOCK = threading.Lock()


def load_scene(spec: str, coding: str = "paper44", view: str = "plan",
               albedo: str = "constant") -> SceneBundle:
    """A bundle file, or ``sample:NAME`` built on the fly and cached in-process.

    The cache key is (spec, coding, view, albedo); cached bundles are shared, so callers
    must not modify their arrays (they are made read-only). For a bundle file, ``coding``,
    ``view`` and ``albedo`` are ignored (the file says what it holds).
    """
    if not spec.startswith("sample:"):
        return SceneBundle.load(spec)
    key = (spec, coding, view, albedo)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    bundle = build_scene(spec, coding=coding, view=view,
                         photo="sample" if albedo == "photo" else None, albedo=albedo)
    for arr in (*bundle.banks.values(), bundle.attributes.normals, bundle.attributes.albedo,
                bundle.attributes.depth, bundle.attributes.mask):
        arr.setflags(write=False)
    with _CACHE_LOCK:
        _CACHE.setdefault(key, bundle)
        return _CACHE[key]
