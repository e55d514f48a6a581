"""DEM input: GeoTIFF, ESRI ASCII grid, NumPy files and the built-in sample DEMs.

Every reader returns a :class:`Dem` on a north-up grid (row 0 north, column 0 west) with
cell sizes in metres, whatever the source's coordinate system: a geographic grid (degrees)
is scaled to metres at its central latitude on the WGS 84 ellipsoid. Nodata cells and NaN
holes are filled so later stages never see them (small holes by biharmonic inpainting,
large ones from the nearest valid cell) and are reported explicitly in ``Dem.nodata``.
The size of a file is checked from its header before its data are read, so an absurd file
fails fast instead of exhausting memory.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from station.errors import SceneError

__all__ = [
    "Dem",
    "MAX_CELLS",
    "SAMPLES",
    "load_dem",
    "fill_holes",
    "geographic_cell_size",
]

#: Largest DEM accepted (cells). 8192^2 float64 is 512 MB before any attribute is derived.
MAX_CELLS = 8192 * 8192
#: Smallest side accepted: Horn's 3x3 operator needs a 3x3 neighbourhood.
MIN_SIDE = 3
#: Holes of at most this many cells are inpainted (biharmonic); larger ones take the
#: nearest valid value (biharmonic inpainting of a large hole is slow and no better).
SMALL_HOLE = 1024

#: Built-in DEMs: ``sample:NAME``.
SAMPLES = ("jacksboro", "topobathy")

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass
class Dem:
    """A north-up elevation grid in metres with its cell size and provenance.

    ``elevation`` (H, W) float64, holes filled; ``nodata`` (H, W) bool, True where the source
    had no value; ``cell_x``/``cell_y`` the east-west and north-south spacing in metres;
    ``meta`` what was read (source, coordinate system, latitude, original cell size...).
    """

    elevation: np.ndarray
    nodata: np.ndarray
    cell_x: float
    cell_y: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.elevation.shape[0]), int(self.elevation.shape[1]))


def geographic_cell_size(dlon_deg: float, dlat_deg: float, lat_deg: float) -> tuple[float, float]:
    """Metres per cell of a geographic grid at latitude ``lat_deg`` (WGS 84 ellipsoid).

    Uses the radii of curvature of the ellipsoid: the prime vertical radius ``N`` for the
    east-west spacing (``N cos(lat)`` per radian) and the meridional radius ``M`` for the
    north-south one; this is the "proper ellipsoid formula" (within 1e-3 of the spherical
    111320 cos(lat) / 110574 rule of thumb).
    """
    phi = math.radians(lat_deg)
    w = math.sqrt(1.0 - _WGS84_E2 * math.sin(phi) ** 2)
    n = _WGS84_A / w
    m = _WGS84_A * (1.0 - _WGS84_E2) / w**3
    return (
        abs(dlon_deg) * math.radians(1.0) * n * math.cos(phi),
        abs(dlat_deg) * math.radians(1.0) * m,
    )


def load_dem(
    source: str | os.PathLike[str],
    *,
    cell_size: float | None = None,
    max_cells: int = MAX_CELLS,
) -> Dem:
    """Read a DEM from a file or a built-in sample.

    Parameters
    ----------
    source : str or path
        ``sample:jacksboro``, ``sample:topobathy``, ``synthetic:WxH[:SEED]``, or a path to a
        GeoTIFF (``.tif``/``.tiff``), an ESRI ASCII grid (``.asc``), a ``.npy`` array or a
        ``.npz`` archive.
    cell_size : float, optional
        Cell size in metres for sources that carry none (a bare ``.npy`` array); default 1.
    max_cells : int
        Refuse larger grids (checked from the header, before reading the data).

    Returns
    -------
    Dem

    Raises
    ------
    SceneError
        Unreadable, truncated, not 2-D, smaller than 3x3, too large, or all nodata.

    Examples
    --------
    >>> dem = load_dem("sample:jacksboro")
    >>> dem.shape
    (344, 403)
    """
    text = os.fspath(source)
    if text.startswith("sample:"):
        raw = _read_sample(text[len("sample:") :], max_cells)
    elif text.startswith("synthetic:"):
        from station.scene.synthetic import synthetic_dem

        return synthetic_dem(text, max_cells=max_cells)
    else:
        path = Path(text)
        if not path.is_file():
            raise SceneError(f"DEM {text!r}: no such file")
        suffix = path.suffix.lower()
        readers = {
            ".tif": _read_geotiff,
            ".tiff": _read_geotiff,
            ".asc": _read_ascii_grid,
            ".npy": _read_npy,
            ".npz": _read_npz,
        }
        if suffix not in readers:
            raise SceneError(
                f"DEM {text!r}: unknown format {suffix or '(none)'}; "
                "use .tif/.tiff, .asc, .npy or .npz"
            )
        try:
            raw = readers[suffix](path, max_cells)
        except SceneError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise SceneError(f"DEM {text!r}: cannot read: {exc}") from exc
        except Exception as exc:  # tifffile raises its own exception types on corrupt files
            raise SceneError(f"DEM {text!r}: cannot read: {type(exc).__name__}: {exc}") from exc
    if raw.get("cell") is None and cell_size is not None:
        raw["cell"] = (float(cell_size), float(cell_size))
        raw["meta"]["cell_source"] = "argument"
    return _finish(text, raw)


# --------------------------------------------------------------------------- readers
# Each reader returns a dict: z (2-D array, north-up), invalid (bool mask or None),
# cell (cell_x, cell_y) in metres or None, meta (dict).


def _check_shape(shape: tuple[int, ...], max_cells: int, what: str) -> None:
    if len(shape) != 2:
        raise SceneError(f"DEM {what}: expected a 2-D grid, got shape {tuple(shape)}")
    h, w = int(shape[0]), int(shape[1])
    if h < MIN_SIDE or w < MIN_SIDE:
        raise SceneError(f"DEM {what}: {h}x{w} is too small (at least {MIN_SIDE}x{MIN_SIDE})")
    if h * w > max_cells:
        raise SceneError(f"DEM {what}: {h}x{w} = {h * w} cells exceeds the limit of {max_cells}")


def _read_sample(name: str, max_cells: int) -> dict[str, Any]:
    from matplotlib import cbook

    if name == "jacksboro":
        with np.load(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False)) as data:
            z = np.asarray(data["elevation"], dtype=np.float64)
            dlon, dlat = float(data["dx"]), float(data["dy"])
            # The file's "ymin" (36.733) is the latitude of row 0 and "ymax" (36.446) that of
            # the last row: the grid is already north-up (matplotlib's hillshading example
            # shows it with origin="upper"), so no flip.
            lat0, lat1 = float(data["ymin"]), float(data["ymax"])
            lon0, lon1 = float(data["xmin"]), float(data["xmax"])
        if lat0 < lat1:
            z = z[::-1]
        lat = 0.5 * (lat0 + lat1)
        meta = {
            "sample": "jacksboro",
            "crs": "geographic",
            "latitude": lat,
            "longitude": 0.5 * (lon0 + lon1),
            "cell_deg": [dlon, dlat],
            "bounds": [lon0, min(lat0, lat1), lon1, max(lat0, lat1)],
        }
        _check_shape(z.shape, max_cells, "sample:jacksboro")
        cell = geographic_cell_size(dlon, dlat, lat)
        return {"z": z, "invalid": None, "cell": cell, "meta": meta}
    if name == "topobathy":
        with np.load(cbook.get_sample_data("topobathy.npz", asfileobj=False)) as data:
            z = np.asarray(data["topo"], dtype=np.float64)
            lat = np.asarray(data["latitude"], dtype=np.float64)
            lon = np.asarray(data["longitude"], dtype=np.float64)
        if lat[0] < lat[-1]:  # stored south-up (latitude increasing with the row)
            z = z[::-1]
        dlat = abs(float(lat[-1] - lat[0])) / (len(lat) - 1)
        dlon = abs(float(lon[-1] - lon[0])) / (len(lon) - 1)
        clat = float(lat.mean())
        meta = {
            "sample": "topobathy",
            "crs": "geographic",
            "latitude": clat,
            "longitude": float(lon.mean()),
            "cell_deg": [dlon, dlat],
            "bounds": [float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())],
        }
        _check_shape(z.shape, max_cells, "sample:topobathy")
        cell = geographic_cell_size(dlon, dlat, clat)
        return {"z": z, "invalid": None, "cell": cell, "meta": meta}
    raise SceneError(f"unknown sample DEM {name!r}; known: {', '.join(SAMPLES)}")


_UNIT_METRES = {9001: 1.0, 9002: 0.3048, 9003: 1200.0 / 3937.0}


def _geokeys(raw: Any) -> dict[int, Any]:
    """Parse a GeoKeyDirectoryTag (header + 4-short entries); inline values only."""
    values = [int(v) for v in np.asarray(raw).ravel()]
    if len(values) < 4:
        return {}
    count = values[3]
    keys: dict[int, Any] = {}
    for i in range(count):
        entry = values[4 + 4 * i : 8 + 4 * i]
        if len(entry) < 4:
            break
        key, location, _n, value = entry
        if location == 0:
            keys[key] = value
    return keys


def _read_geotiff(path: Path, max_cells: int) -> dict[str, Any]:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        if not tif.pages:
            raise SceneError(f"DEM {str(path)!r}: the TIFF has no image")
        page = tif.pages.first
        shape = tuple(int(s) for s in page.shape)
        if len(shape) == 3 and 1 in (shape[0], shape[-1]):
            shape = tuple(s for s in shape if s != 1) if shape.count(1) < 2 else shape
        _check_shape(shape, max_cells, repr(str(path)))
        tags = page.tags

        def tag(name: str) -> Any:
            t = tags.get(name)
            return None if t is None else t.value

        scale = tag("ModelPixelScaleTag")
        tie = tag("ModelTiepointTag")
        geo = tag("GeoKeyDirectoryTag")
        nodata_tag = tag("GDAL_NODATA")
        transform = tag("ModelTransformationTag")
        z = np.asarray(page.asarray(), dtype=np.float64).reshape(shape)
    keys = _geokeys(geo) if geo is not None else {}
    model = keys.get(1024)  # GTModelTypeGeoKey: 1 projected, 2 geographic
    meta: dict[str, Any] = {"format": "geotiff"}
    sx = sy = None
    if scale is not None:
        sx, sy = float(scale[0]), float(scale[1])
    elif transform is not None:
        m = [float(v) for v in transform]
        if abs(m[1]) > 1e-12 or abs(m[4]) > 1e-12:
            raise SceneError(f"DEM {str(path)!r}: rotated GeoTIFF grids are not supported")
        sx, sy = m[0], -m[5]
    y_top = None
    if tie is not None and len(tie) >= 6:
        t = [float(v) for v in tie[:6]]
        if sy is not None:
            y_top = t[4] + t[1] * sy  # model y of raster row 0
            meta["origin"] = [t[3] - t[0] * (sx or 0.0), y_top]
    if sy is not None and sy < 0:  # rows run south to north
        z = z[::-1]
        sy = -sy
        meta["flipped"] = True
    invalid = None
    if nodata_tag is not None:
        text = str(nodata_tag).strip().strip("\x00")
        try:
            nodata = float(text)
        except ValueError:
            raise SceneError(f"DEM {str(path)!r}: bad GDAL_NODATA value {text!r}") from None
        meta["nodata_value"] = nodata
        invalid = np.isclose(z, nodata, rtol=0, atol=abs(nodata) * 1e-6) if math.isfinite(
            nodata
        ) else ~np.isfinite(z)
    cell = None
    if sx is not None and sy is not None:
        if sx <= 0 or sy <= 0:
            raise SceneError(f"DEM {str(path)!r}: invalid pixel scale {sx}, {sy}")
        geographic = model == 2 or (model is None and abs(sx) < 1 and y_top is not None
                                    and abs(y_top) <= 90)
        if geographic:
            lat = (y_top - 0.5 * sy * z.shape[0]) if y_top is not None else 0.0
            meta.update(crs="geographic", latitude=lat, cell_deg=[sx, sy])
            cell = geographic_cell_size(sx, sy, lat)
        else:
            unit = _UNIT_METRES.get(int(keys.get(3076, 9001)), 1.0)
            meta.update(crs="projected", cell_native=[sx, sy], unit_metres=unit)
            cell = (sx * unit, sy * unit)
    return {"z": z, "invalid": invalid, "cell": cell, "meta": meta}


def _read_ascii_grid(path: Path, max_cells: int) -> dict[str, Any]:
    header: dict[str, str] = {}
    with path.open("r", encoding="ascii", errors="replace") as f:
        while True:
            pos = f.tell()
            line = f.readline()
            if not line:
                break
            parts = line.split()
            if len(parts) == 2 and parts[0][:1].isalpha():
                header[parts[0].lower()] = parts[1]
                continue
            f.seek(pos)
            break
        try:
            ncols, nrows = int(header["ncols"]), int(header["nrows"])
        except (KeyError, ValueError):
            raise SceneError(
                f"DEM {str(path)!r}: not an ESRI ASCII grid (no ncols/nrows)"
            ) from None
        _check_shape((nrows, ncols), max_cells, repr(str(path)))
        values = np.array(f.read().split(), dtype=np.float64)
    if values.size != nrows * ncols:
        raise SceneError(
            f"DEM {str(path)!r}: expected {nrows}x{ncols} = {nrows * ncols} values, "
            f"found {values.size} (truncated?)"
        )
    z = values.reshape(nrows, ncols)  # ESRI grids are written north row first
    invalid = None
    meta: dict[str, Any] = {"format": "esri-ascii"}
    if "nodata_value" in header:
        nodata = float(header["nodata_value"])
        meta["nodata_value"] = nodata
        invalid = z == nodata
    if "cellsize" in header:
        sx = sy = float(header["cellsize"])
    else:
        sx, sy = float(header.get("dx", "nan")), float(header.get("dy", "nan"))
    if not (sx > 0 and sy > 0):
        raise SceneError(f"DEM {str(path)!r}: missing or invalid cellsize")
    prj = path.with_suffix(".prj")
    yll = float(header.get("yllcorner", header.get("yllcenter", "0")))
    xll = float(header.get("xllcorner", header.get("xllcenter", "0")))
    if prj.is_file():
        text = prj.read_text(errors="replace").upper()
        geographic = "PROJCS" not in text and ("GEOGCS" in text or "GEOGRAPHIC" in text)
        meta["crs_source"] = "prj"
    else:
        # No .prj: a grid whose corner and extent are plausible degrees and whose cell is
        # below a degree is taken as geographic; recorded so the guess is visible.
        extent_y = yll + sy * nrows
        geographic = sx < 1 and abs(xll) <= 360 and abs(yll) <= 90 and abs(extent_y) <= 90
        meta["crs_source"] = "guessed"
    if geographic:
        lat = yll + 0.5 * sy * nrows
        meta.update(crs="geographic", latitude=lat, cell_deg=[sx, sy])
        cell = geographic_cell_size(sx, sy, lat)
    else:
        meta.update(crs="projected", cell_native=[sx, sy])
        cell = (sx, sy)
    return {"z": z, "invalid": invalid, "cell": cell, "meta": meta}


def _read_npy(path: Path, max_cells: int) -> dict[str, Any]:
    with path.open("rb") as f:
        shape, dtype = _npy_header(f)  # header only: the size is checked before reading
    _check_shape(shape, max_cells, repr(str(path)))
    if not np.issubdtype(dtype, np.number):
        raise SceneError(f"DEM {str(path)!r}: not a numeric array ({dtype})")
    z = np.load(path, allow_pickle=False)
    return {"z": np.asarray(z, dtype=np.float64), "invalid": None, "cell": None,
            "meta": {"format": "npy"}}


def _npy_header(f: Any) -> tuple[tuple[int, ...], np.dtype[Any]]:
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _fortran, dtype = np.lib.format.read_array_header_1_0(f)
    else:
        shape, _fortran, dtype = np.lib.format.read_array_header_2_0(f)
    return tuple(int(s) for s in shape), dtype


_NPZ_ELEVATION_KEYS = ("elevation", "dem", "z", "topo", "height")


def _read_npz(path: Path, max_cells: int) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as data:
        names = list(data.files)
        key = next((k for k in _NPZ_ELEVATION_KEYS if k in names), None)
        if key is None:
            arrays = [k for k in names if k not in ("dx", "dy", "cell_x", "cell_y", "nodata")]
            if len(arrays) != 1:
                raise SceneError(
                    f"DEM {str(path)!r}: no elevation array (keys {names}); name it 'elevation'"
                )
            key = arrays[0]
        with zipfile.ZipFile(path) as zf, zf.open(key + ".npy") as member:
            shape, _dtype = _npy_header(member)
        _check_shape(shape, max_cells, repr(str(path)))
        z = np.asarray(data[key], dtype=np.float64)
        scalars = {k: float(data[k]) for k in names if k != key and data[k].size == 1}
        lat_arr = np.asarray(data["latitude"], dtype=np.float64) if "latitude" in names else None
    meta: dict[str, Any] = {"format": "npz", "key": key}
    invalid = None
    if "nodata" in scalars:
        meta["nodata_value"] = scalars["nodata"]
        invalid = z == scalars["nodata"]
    cell = None
    if "cell_x" in scalars and "cell_y" in scalars:
        cell = (scalars["cell_x"], scalars["cell_y"])
        meta["crs"] = "projected"
    elif "dx" in scalars and "dy" in scalars:
        lats = [scalars[k] for k in ("ymin", "ymax") if k in scalars]
        if lat_arr is not None:
            lats = [float(lat_arr.min()), float(lat_arr.max())]
        geographic = bool(lats) and all(abs(v) <= 90 for v in lats) and scalars["dx"] < 1
        if geographic:
            lat = float(np.mean(lats))
            cell = geographic_cell_size(scalars["dx"], scalars["dy"], lat)
            meta.update(crs="geographic", latitude=lat, cell_deg=[scalars["dx"], scalars["dy"]])
        else:
            cell = (scalars["dx"], scalars["dy"])
            meta["crs"] = "projected"
    if lat_arr is not None and lat_arr.size == z.shape[0] and lat_arr[0] < lat_arr[-1]:
        z = z[::-1]
        invalid = invalid[::-1] if invalid is not None else None
    return {"z": z, "invalid": invalid, "cell": cell, "meta": meta}


# --------------------------------------------------------------------------- holes


def fill_holes(elevation: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """Fill ``holes`` of ``elevation``: small ones smoothly, large ones from the nearest cell.

    Holes of at most ``SMALL_HOLE`` cells are inpainted with
    ``skimage.restoration.inpaint_biharmonic`` (smooth, so no false slopes reach the
    orientation stage); larger ones take the value of the nearest valid cell (a flat fill:
    its orientation is "up", never a spike). Returns a new array.
    """
    out = np.array(elevation, dtype=np.float64, copy=True)
    if not holes.any():
        return out
    from scipy import ndimage

    labels, count = ndimage.label(holes)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    small_label = sizes <= SMALL_HOLE
    small_label[0] = False
    small = small_label[labels]
    # Nearest valid cell for every hole cell (the large holes keep it).
    _, (ri, ci) = ndimage.distance_transform_edt(holes, return_indices=True)
    out[holes] = out[ri[holes], ci[holes]]
    if small.any():
        from skimage.restoration import inpaint_biharmonic

        # Inpaint each small hole in a window around it; the window's other cells are
        # known (valid or already nearest-filled), so windows are independent.
        for sl in ndimage.find_objects(np.where(small, labels, 0)):
            if sl is None:
                continue
            r0, r1 = max(sl[0].start - 3, 0), min(sl[0].stop + 3, out.shape[0])
            c0, c1 = max(sl[1].start - 3, 0), min(sl[1].stop + 3, out.shape[1])
            window = out[r0:r1, c0:c1]
            m = small[r0:r1, c0:c1]
            if m.all():
                continue
            out[r0:r1, c0:c1] = inpaint_biharmonic(window, m)
    return out


def _finish(source: str, raw: dict[str, Any]) -> Dem:
    z = np.asarray(raw["z"], dtype=np.float64)
    holes = ~np.isfinite(z)
    if raw.get("invalid") is not None:
        holes |= np.asarray(raw["invalid"], dtype=bool)
    if holes.all():
        raise SceneError(f"DEM {source!r}: every cell is nodata")
    cell = raw.get("cell")
    meta = dict(raw["meta"])
    if cell is None:
        cell = (1.0, 1.0)
        meta["cell_source"] = "default (no georeferencing; pass a cell size)"
    cell_x, cell_y = float(cell[0]), float(cell[1])
    if not (cell_x > 0 and cell_y > 0 and math.isfinite(cell_x) and math.isfinite(cell_y)):
        raise SceneError(f"DEM {source!r}: invalid cell size {cell_x} x {cell_y}")
    filled = fill_holes(z, holes)
    meta.update(source=source, shape=[int(z.shape[0]), int(z.shape[1])],
                nodata_cells=int(holes.sum()), cell_m=[cell_x, cell_y])
    return Dem(elevation=np.ascontiguousarray(filled), nodata=np.ascontiguousarray(holes),
               cell_x=cell_x, cell_y=cell_y, meta=meta)
