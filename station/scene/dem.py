"""DEM input: GeoTIFF, ESRI ASCII grid, NumPy files and the built-in sample DEMs.

Every reader returns a :class:`Dem` on a north-up grid (row 0 north, column 0 west) with
cell sizes in metres, whatever the source's coordinate system: a geographic grid (degrees)
is scaled to metres at its central latitude on the WGS 84 ellipsoid. Nodata cells and NaN
holes are filled so later stages never see them (small holes by harmonic interpolation,
large ones from the nearest valid cell) and are reported explicitly in ``Dem.nodata``.
The size of a file is checked from its header before its data are read, so an absurd file
fails fast instead of exhausting memory.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from station.errors import SceneError
from station.files.arrays import ArrayFileError, ArrayHeader, NpzArchive, read_npy, read_npy_header
from station.files.geotiff import read_geotiff
from station.scene.grid import MAX_CELLS, MIN_SIDE, Dem, check_shape
from station.scene.parallel import in_threads
from station.scene.synthetic import synthetic_dem

__all__ = [
    "Dem",
    "MAX_CELLS",
    "MIN_SIDE",
    "MAX_ELEVATION",
    "MAX_SLOPE",
    "SAMPLES",
    "SENTINELS",
    "load_dem",
    "fill_holes",
    "geographic_cell_size",
]

#: Holes of at most this many cells are interpolated (harmonic); larger ones take the
#: nearest valid value (a smooth fill of a large hole is slow and no better).
SMALL_HOLE = 1024

#: Largest elevation magnitude accepted, in the file's unit (nothing on Earth exceeds 1e4 m;
#: 1e9 leaves room for millimetres). Beyond it the slopes' squares overflow float64.
MAX_ELEVATION = 1e9
#: Steepest neighbour-to-neighbour slope accepted (rise per unit run): a wall to within
#: 1e-9 radians; beyond it Horn's normals lose all precision and then overflow.
MAX_SLOPE = 1e9
#: Nodata values looked for when the source declares none: GDAL's and ESRI's usual
#: integer sentinels, and the float32 extremes (3.4e38 as written in headers, and
#: ``np.finfo(np.float32).max`` exactly). One counts only if it lies outside the range of
#: every other value of the grid (below them if negative, above them if positive).
SENTINELS: tuple[float, ...] = (
    -32768.0,
    -32767.0,
    32767.0,
    -9999.0,
    3.4e38,
    -3.4e38,
    float(np.finfo(np.float32).max),
    -float(np.finfo(np.float32).max),
)

#: Built-in DEMs: ``sample:NAME``.
SAMPLES = ("jacksboro", "topobathy")

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3
_ASC_BLOCK = 1 << 20  # bytes of an ASCII grid parsed at a time
_ASC_LINE = 1024  # longest header line or number token accepted, bytes
_READ_VALUES = 1 << 18  # values per block of a .npy grid read into float64
_SCAN_CELLS = 1 << 16  # cells per row block of the checks (their scratch stays in the cache)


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
    nodata: float | None = None,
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
    nodata : float, optional
        The value marking missing cells, overriding what the file declares (as gdaldem's
        ``-srcnodata``); NaN means "only NaN cells", which also turns off the detection of
        :data:`SENTINELS` that happens when neither this nor the file declares one.

    Returns
    -------
    Dem
        ``Dem.warnings`` holds one line per doubtful guess (a detected sentinel).

    Raises
    ------
    SceneError
        Unreadable, truncated, not 2-D, smaller than 3x3, too large, all nodata, not real
        numbers (bool, complex, text and other dtypes are refused in every format), or
        elevations beyond :data:`MAX_ELEVATION` or slopes beyond :data:`MAX_SLOPE`.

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
        except (
            OSError,
            ValueError,
            KeyError,
            EOFError,
            zipfile.BadZipFile,
            zlib.error,
            ArrayFileError,
        ) as exc:
            raise SceneError(f"DEM {text!r}: cannot read: {exc}") from exc
        except Exception as exc:  # tifffile raises its own exception types on corrupt files
            raise SceneError(f"DEM {text!r}: cannot read: {type(exc).__name__}: {exc}") from exc
    if raw.cell is None and cell_size is not None:
        raw.cell = (float(cell_size), float(cell_size))
        raw.meta["cell_source"] = "argument"
    return _finish(text, raw, nodata)


# --------------------------------------------------------------------------- readers


@dataclass
class _Raw:
    """What a reader found: the grid north-up, its invalid cells, cell size, metadata."""

    z: np.ndarray
    invalid: np.ndarray | None
    cell: tuple[float, float] | None
    meta: dict[str, Any]
    warnings: list[str] = field(default_factory=list)  #: what the reader read past


def _read_sample(name: str, max_cells: int) -> _Raw:
    # matplotlib ships the sample DEMs; imported here for start-up speed (not a cycle).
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
        meta: dict[str, Any] = {
            "sample": "jacksboro",
            "crs": "geographic",
            "latitude": lat,
            "longitude": 0.5 * (lon0 + lon1),
            "cell_deg": [dlon, dlat],
            "bounds": [lon0, min(lat0, lat1), lon1, max(lat0, lat1)],
        }
        check_shape(z.shape, max_cells, "sample:jacksboro")
        cell = geographic_cell_size(dlon, dlat, lat)
        return _Raw(z, None, cell, meta)
    if name == "topobathy":
        with np.load(cbook.get_sample_data("topobathy.npz", asfileobj=False)) as data:
            z = np.asarray(data["topo"], dtype=np.float64)
            lats = np.asarray(data["latitude"], dtype=np.float64)
            lons = np.asarray(data["longitude"], dtype=np.float64)
        if lats[0] < lats[-1]:  # stored south-up (latitude increasing with the row)
            z = z[::-1]
        dlat = abs(float(lats[-1] - lats[0])) / (len(lats) - 1)
        dlon = abs(float(lons[-1] - lons[0])) / (len(lons) - 1)
        clat = float(lats.mean())
        meta = {
            "sample": "topobathy",
            "crs": "geographic",
            "latitude": clat,
            "longitude": float(lons.mean()),
            "cell_deg": [dlon, dlat],
            "bounds": [float(lons.min()), float(lats.min()), float(lons.max()), float(lats.max())],
        }
        check_shape(z.shape, max_cells, "sample:topobathy")
        cell = geographic_cell_size(dlon, dlat, clat)
        return _Raw(z, None, cell, meta)
    raise SceneError(f"unknown sample DEM {name!r}; known: {', '.join(SAMPLES)}")


_UNIT_METRES = {9001: 1.0, 9002: 0.3048, 9003: 1200.0 / 3937.0}


def _read_geotiff(path: Path, max_cells: int) -> _Raw:
    where = repr(str(path))

    def check(shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
        check_shape(shape, max_cells, where)
        _check_dtype(dtype, where)

    tif = read_geotiff(path, check)
    z = np.asarray(tif.data, dtype=np.float64)
    scale, tie, transform, nodata_tag = tif.pixel_scale, tif.tiepoint, tif.transform, tif.nodata
    keys = tif.geokeys
    model = keys.get(1024)  # GTModelTypeGeoKey: 1 projected, 2 geographic
    meta: dict[str, Any] = {
        "format": "geotiff",
        "compression": tif.compression,
        "layout": "tiled" if tif.tiled else "striped",
        "bigtiff": tif.bigtiff,
        "overviews": tif.overviews,
    }
    sx = sy = None
    y_top = None
    if scale is not None and len(scale) >= 2:
        sx, sy = float(scale[0]), float(scale[1])
    elif transform is not None and len(transform) >= 8:
        m = [float(v) for v in transform]
        if abs(m[1]) > 1e-12 or abs(m[4]) > 1e-12:
            raise SceneError(f"DEM {str(path)!r}: rotated GeoTIFF grids are not supported")
        sx, sy = m[0], -m[5]
        y_top = m[7]
        meta["origin"] = [m[3], m[7]]
    if tie is not None and len(tie) >= 6 and scale is not None:
        t = [float(v) for v in tie[:6]]
        if sy is not None:
            # model x, y of raster cell (0, 0)'s outer corner; a PixelIsPoint file's
            # tiepoint is a cell's centre, half a cell further in (as GDAL reads it)
            half = 0.5 if tif.pixel_is_point else 0.0
            y_top = t[4] + (t[1] + half) * sy
            meta["origin"] = [t[3] - (t[0] + half) * (sx or 0.0), y_top]
    # model y of the grid's middle row (read before a south-up grid is turned north-up)
    y_mid = None if y_top is None or sy is None else y_top - 0.5 * sy * z.shape[0]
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
        invalid = (
            np.isclose(z, nodata, rtol=0, atol=abs(nodata) * 1e-6)
            if math.isfinite(nodata)
            else ~np.isfinite(z)
        )
    cell: tuple[float, float] | None = None
    if sx is not None and sy is not None:
        if sx <= 0 or sy <= 0:
            raise SceneError(f"DEM {str(path)!r}: invalid pixel scale {sx}, {sy}")
        geographic = model == 2 or (
            model is None and abs(sx) < 1 and y_top is not None and abs(y_top) <= 90
        )
        if geographic:
            lat = y_mid if y_mid is not None else 0.0
            meta.update(crs="geographic", latitude=lat, cell_deg=[sx, sy])
            cell = geographic_cell_size(sx, sy, lat)
        else:
            unit = _UNIT_METRES.get(int(keys.get(3076, 9001)), 1.0)
            meta.update(crs="projected", cell_native=[sx, sy], unit_metres=unit)
            cell = (sx * unit, sy * unit)
    return _Raw(z, invalid, cell, meta, [f"DEM {where}: {w}" for w in tif.warnings])


def _read_ascii_grid(path: Path, max_cells: int) -> _Raw:
    header: dict[str, str] = {}
    where = repr(str(path))
    with path.open("rb") as f:
        while True:
            pos = f.tell()
            line = f.readline(_ASC_LINE).decode("ascii", errors="replace")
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
            raise SceneError(f"DEM {where}: not an ESRI ASCII grid (no ncols/nrows)") from None
        check_shape((nrows, ncols), max_cells, where)
        count = nrows * ncols
        available = path.stat().st_size - f.tell()
        if available < 2 * count - 1:  # a digit and a separator per value, at the least
            raise SceneError(
                f"DEM {where}: expected {nrows}x{ncols} = {count} values in "
                f"{available} bytes (truncated?)"
            )
        values = _read_values(f, count, where)
    if values.size != count:
        raise SceneError(
            f"DEM {where}: expected {nrows}x{ncols} = {count} values, "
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
        raise SceneError(f"DEM {where}: missing or invalid cellsize")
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
    return _Raw(z, invalid, cell, meta)


def _read_values(f: IO[bytes], count: int, where: str) -> np.ndarray:
    """At most ``count`` blank-separated numbers from ``f``, read a block at a time (so a
    file holding more than its header declares is refused without being read whole)."""
    out = np.empty(count, dtype=np.float64)
    n = 0
    tail = b""
    while True:
        block = f.read(_ASC_BLOCK)
        data = tail + block
        if block:
            cut = max(data.rfind(c) for c in (b" ", b"\n", b"\t", b"\r"))
            if cut < 0:
                if len(data) > _ASC_LINE:
                    raise SceneError(
                        f"DEM {where}: not a grid of numbers (a token of more "
                        f"than {_ASC_LINE} bytes)"
                    )
                tail = data
                continue
            data, tail = data[:cut], data[cut:]
        tokens = data.split()
        if n + len(tokens) > count:
            raise SceneError(f"DEM {where}: holds more than the {count} values its header declares")
        if tokens:
            out[n : n + len(tokens)] = np.array(tokens, dtype=np.float64)
            n += len(tokens)
        if not block:
            return out[:n]


def _numeric(header: ArrayHeader, where: str) -> None:
    _check_dtype(header.dtype, where)


def _check_dtype(dtype: np.dtype[Any] | None, where: str) -> np.dtype[Any]:
    """Refuse any grid but integers and reals of at most 8 bytes, the same in every format
    (bool is a mask, not elevations; complex would lose its imaginary part)."""
    if dtype is None or dtype.kind not in "iuf" or dtype.itemsize > 8:
        raise SceneError(
            f"DEM {where}: not a numeric grid ({dtype}): elevations are integers or reals"
        )
    return dtype


def _read_npy(path: Path, max_cells: int) -> _Raw:
    where = repr(str(path))
    with path.open("rb") as f:
        header = read_npy_header(f, str(path))  # header only: the size is checked first
        check_shape(header.shape, max_cells, where)
        _numeric(header, where)
        if header.dtype.kind == "f" and not header.fortran_order:
            z64 = _read_npy_as_float64(f, header, str(path))
            return _Raw(z64, None, None, {"format": "npy"})
    z = read_npy(path, max_bytes=8 * max_cells, header=header)
    return _Raw(np.asarray(z, dtype=np.float64), None, None, {"format": "npy"})


def _read_npy_as_float64(f: io.BufferedReader, header: ArrayHeader, where: str) -> np.ndarray:
    """A real ``.npy`` grid (``f`` just past its header) read straight into float64, a
    block of values at a time: no copy of the file's own dtype the size of the grid."""
    available = os.fstat(f.fileno()).st_size - header.offset
    if available < header.nbytes:
        raise ArrayFileError(
            f"{where}: truncated: declares {header.nbytes} data bytes, holds {available}"
        )
    z = np.empty(header.shape, dtype=np.float64)
    flat = z.reshape(-1)
    buf = np.empty(min(flat.size, _READ_VALUES), dtype=header.dtype)
    for start in range(0, flat.size, _READ_VALUES):
        block = buf[: min(_READ_VALUES, flat.size - start)]
        view = block.data.cast("B")
        done = 0
        while done < len(view):
            got = f.readinto(view[done:])
            if not got:
                raise ArrayFileError(f"{where}: truncated while being read")
            done += got
        flat[start : start + len(block)] = block
    return z


_NPZ_ELEVATION_KEYS = ("elevation", "dem", "z", "topo", "height")
_NPZ_SCALAR_BYTES = 64


def _read_npz(path: Path, max_cells: int) -> _Raw:
    where = repr(str(path))
    with NpzArchive(path) as npz:
        names = npz.names
        key = next((k for k in _NPZ_ELEVATION_KEYS if k in names), None)
        if key is None:
            arrays = [k for k in names if k not in ("dx", "dy", "cell_x", "cell_y", "nodata")]
            if len(arrays) != 1:
                raise SceneError(
                    f"DEM {where}: no elevation array (keys {names}); name it 'elevation'"
                )
            key = arrays[0]
        header = npz.header(key)
        check_shape(header.shape, max_cells, where)
        _numeric(header, where)
        z = np.asarray(npz.read(key, max_bytes=8 * max_cells), dtype=np.float64)
        # Only scalars and a latitude vector are read of the other members (all bounded).
        scalars: dict[str, float] = {}
        lat_arr = None
        for k in names:
            if k == key:
                continue
            h = npz.header(k)
            if h.dtype.kind not in "biuf":
                continue
            if h.size == 1:
                scalars[k] = float(npz.read(k, max_bytes=_NPZ_SCALAR_BYTES).reshape(-1)[0])
            if k == "latitude":
                lat_arr = np.asarray(npz.read(k, max_bytes=8 * z.size), dtype=np.float64)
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
        if lat_arr is not None and lat_arr.size:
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
    return _Raw(z, invalid, cell, meta)


# --------------------------------------------------------------------------- holes


def fill_holes(elevation: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """Fill ``holes`` of ``elevation``: small ones smoothly, large ones from the nearest cell.

    Every hole of at most :data:`SMALL_HOLE` cells is filled with the discrete harmonic
    (Laplace) interpolant of its surroundings, all of them in one sparse solve, so tens of
    thousands of scattered holes cost well under a second per megapixel (inpainting them one
    by one took seconds per thousand). A harmonic fill is smooth and reproduces a plane
    exactly, so no false slope reaches the orientation stage. Larger holes take the value
    of the nearest valid cell (a flat fill: its orientation is "up", never a spike).
    Returns a new array.
    """
    out = np.array(elevation, dtype=np.float64, copy=True)
    holes = np.asarray(holes, dtype=bool)
    if not holes.any():
        return out
    # SciPy is imported here for start-up speed (not a cycle).
    from scipy import ndimage

    labels, count = ndimage.label(holes)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    small_label = sizes <= SMALL_HOLE
    small_label[0] = False
    small = small_label[labels]
    # Nearest valid cell for every hole cell: the large holes keep it; for the small ones
    # it is where the harmonic solve starts (and keeps NaN out of it).
    _, (ri, ci) = ndimage.distance_transform_edt(holes, return_indices=True)
    out[holes] = out[ri[holes], ci[holes]]
    if small.any():
        out[small] = _harmonic_fill(out, small)
    return out


_ANCHOR = 1e-9  # weight of a hole cell's own starting value in its equation


def _harmonic_fill(z: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """Values at ``unknown`` cells solving the 5-point Laplace equation, the other cells
    fixed (4-connected hole components never touch each other, so their 4-neighbours are
    all known).

    Along an axis a cell uses both neighbours or neither, which keeps a plane exact at the
    grid's border; a corner cell, with no complete axis, completes the parallelogram of its
    two neighbours and the diagonal cell (``u = a + b - d``), which a plane also satisfies.
    Some hole shapes (a component spanning a grid's side) leave these equations singular,
    so each also pulls, with weight :data:`_ANCHOR`, towards the cell's current value in
    ``z`` (its nearest valid value): negligible where the equations decide, the answer
    where they do not.
    """
    from scipy import sparse  # as in fill_holes
    from scipy.sparse.linalg import spsolve

    h, w = z.shape
    idx = np.flatnonzero(unknown.ravel())
    n = idx.size
    number = np.full(h * w, -1, dtype=np.int64)
    number[idx] = np.arange(n)
    r, c = np.divmod(idx, w)
    flat = z.ravel()
    axes = [
        (dr, dc, (r - dr >= 0) & (r + dr < h) & (c - dc >= 0) & (c + dc < w))
        for dr, dc in ((1, 0), (0, 1))
    ]
    corner = ~(axes[0][2] | axes[1][2])
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    rhs = np.zeros(n)
    diag = np.zeros(n)

    def term(cells: np.ndarray, rr: np.ndarray, cc: np.ndarray, weight: float) -> None:
        """Add ``weight * value(rr, cc)`` to the equations of ``cells`` (a bool mask)."""
        j = rr[cells] * w + cc[cells]
        other = number[j]
        eq = np.flatnonzero(cells)
        coupled = other >= 0
        rows.append(eq[coupled])
        cols.append(other[coupled])
        vals.append(np.full(int(coupled.sum()), weight))
        np.add.at(rhs, eq[~coupled], -weight * flat[j[~coupled]])

    for dr, dc, complete in axes:
        diag += 2.0 * complete
        for sign in (-1, 1):
            term(complete, r + sign * dr, c + sign * dc, -1.0)
    if corner.any():  # u = a + b - d: a, b its two neighbours and d the diagonal cell
        down = np.where(r == 0, 1, -1)
        right = np.where(c == 0, 1, -1)
        diag += 1.0 * corner
        term(corner, r + down, c, -1.0)
        term(corner, r, c + right, -1.0)
        term(corner, r + down, c + right, 1.0)
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(diag + _ANCHOR)
    rhs += _ANCHOR * flat[idx]
    matrix = sparse.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    solved: np.ndarray = np.asarray(spsolve(matrix, rhs), dtype=np.float64)
    return solved


def _nodata_cells(z: np.ndarray, value: float) -> np.ndarray:
    """Cells equal to ``value`` (to 1e-6 relative, as a float32 file stores it); NaN: none."""
    if math.isnan(value):
        return np.zeros(z.shape, dtype=bool)
    if value == 0 or not math.isfinite(value):
        out: np.ndarray = z == value
        return out
    near: np.ndarray = np.isclose(z, value, rtol=0, atol=abs(value) * 1e-6)
    return near


def _detect_sentinels(source: str, z: np.ndarray) -> tuple[list[float], np.ndarray, str | None]:
    """Those of :data:`SENTINELS` that some cells hold and that lie outside the range of
    all the other finite cells (-32767 and 32767 can both be found), the cells holding
    them, and a one-line warning naming them (None if none)."""
    taken = np.zeros(z.shape, dtype=bool)
    values: list[float] = []
    lines: list[str] = []
    finite = np.isfinite(z)
    found = True
    while found:
        found = False
        rest_mask = finite & ~taken
        if not rest_mask.any():
            break
        rest_z = z if rest_mask.all() else z[rest_mask]  # no copy of a grid without holes
        lo, hi = float(rest_z.min()), float(rest_z.max())
        for value in SENTINELS:
            if value in values or not math.isclose(lo if value < 0 else hi, value, rel_tol=1e-6):
                continue
            cells = _nodata_cells(z, value) & rest_mask
            rest = z[rest_mask & ~cells]
            if (
                rest.size == 0
                or (value < 0 and rest.min() <= value)
                or (value > 0 and rest.max() >= value)
            ):
                continue
            lines.append(f"{int(cells.sum())} cells of {value:g}")
            values.append(value)
            taken |= cells
            found = True
            break
    if not values:
        return values, taken, None
    rest = z[finite & ~taken]
    line = (
        f"DEM {source!r}: {', '.join(lines)} (outside the range of the others, "
        f"{float(rest.min()):g} to {float(rest.max()):g}) taken as nodata; declare the "
        "nodata value to override"
    )
    return values, taken, line


def _check_values(source: str, z: np.ndarray, valid: np.ndarray) -> None:
    """Refuse elevations whose magnitude exceeds :data:`MAX_ELEVATION` (their slopes, and
    the squares Horn's normals take of them, would overflow)."""
    if not valid.any():
        return
    zv = z if valid.all() else z[valid]  # no copy of a grid without holes
    _check_peak(source, max(abs(float(zv.min())), abs(float(zv.max()))))


def _check_peak(source: str, peak: float) -> None:
    """Refuse a largest elevation magnitude beyond :data:`MAX_ELEVATION`."""
    if peak > MAX_ELEVATION:
        raise SceneError(
            f"DEM {source!r}: elevation {peak:.3g} is beyond +-{MAX_ELEVATION:g}; its slopes "
            "would overflow (rescale the grid, or declare the value as nodata)"
        )


def _check_slopes(source: str, z: np.ndarray, cell_x: float, cell_y: float) -> None:
    """Refuse a grid whose neighbour-to-neighbour slope exceeds :data:`MAX_SLOPE`.

    Row blocks, split between threads; the slope reported is the first too steep block's
    in row order (as one thread would find it), else the steepest."""
    h, w = z.shape
    step = max(1, _SCAN_CELLS // w)  # row blocks: no DEM-sized temporaries
    found: list[tuple[int, float]] = []  # (first block index, slope) per thread

    def blocks(span: tuple[int, int]) -> None:
        across_buf = np.empty((min(step, h), w - 1))  # reused: no page faults per block
        down_buf = np.empty((min(step, h), w))
        steepest = 0.0
        with np.errstate(over="ignore", invalid="ignore"):
            for b in range(*span):
                r0 = b * step
                rows = z[r0 : r0 + step]
                across = across_buf[: len(rows)]
                np.subtract(rows[:, 1:], rows[:, :-1], out=across)
                below = z[r0 + 1 : r0 + step + 1]
                down = down_buf[: len(below)]
                np.subtract(below, z[r0 : r0 + len(below)], out=down)
                here = max(
                    max(float(across.max()), -float(across.min())) / cell_x,
                    max(float(down.max()), -float(down.min())) / cell_y if down.size else 0.0,
                )
                if not here <= MAX_SLOPE:  # too steep, or NaN (max() would drop a NaN)
                    found.append((b, here))
                    return
                steepest = max(steepest, here)
        found.append((h, steepest))  # h: after every block

    in_threads(blocks, -(-h // step), z.size)
    bad = [f for f in found if f[0] < h]
    steepest = min(bad)[1] if bad else max(f[1] for f in found)
    if not steepest <= MAX_SLOPE:
        raise SceneError(
            f"DEM {source!r}: a slope of {steepest:.3g} (rise per run; cells "
            f"{cell_x:g} x {cell_y:g} m) is beyond {MAX_SLOPE:g}; check the cell size "
            "and the elevation unit"
        )


def _scan(z: np.ndarray) -> tuple[bool, float, float]:
    """Whether every cell is finite, and the least and greatest cell, in one pass of row
    blocks (a NaN or infinity shows in the block's min or max)."""
    step = max(1, _SCAN_CELLS // max(1, z.shape[1]))
    lo, hi = math.inf, -math.inf
    for r0 in range(0, z.shape[0], step):
        block = z[r0 : r0 + step]
        b_lo, b_hi = float(block.min()), float(block.max())
        if not (math.isfinite(b_lo) and math.isfinite(b_hi)):
            return False, math.nan, math.nan
        lo, hi = min(lo, b_lo), max(hi, b_hi)
    return True, lo, hi


def _near_sentinel(lo: float, hi: float) -> bool:
    """Whether the least or greatest cell is one of :data:`SENTINELS` (as
    :func:`_detect_sentinels` tests them)."""
    return any(math.isclose(lo if v < 0 else hi, v, rel_tol=1e-6) for v in SENTINELS)


def _finish(source: str, raw: _Raw, nodata: float | None = None) -> Dem:
    z = np.asarray(raw.z, dtype=np.float64)
    meta = dict(raw.meta)
    warnings: list[str] = list(raw.warnings)
    finite, lo, hi = _scan(z)
    # The common case, every cell finite and none declared or found nodata, is told from
    # the scan alone: no grid-sized masks are built or searched.
    whole = finite and nodata is None and raw.invalid is None and not _near_sentinel(lo, hi)
    if whole:
        holes = np.zeros(z.shape, dtype=bool)
    else:
        holes = ~np.isfinite(z)
        if nodata is not None:
            value = float(nodata)
            holes |= _nodata_cells(z, value)
            meta.update(nodata_value=None if math.isnan(value) else value, nodata_source="argument")
        elif raw.invalid is not None:
            holes |= np.asarray(raw.invalid, dtype=bool)
            meta["nodata_source"] = "file"
        else:
            values, cells, line = _detect_sentinels(source, z)
            if line is not None:
                holes |= cells
                warnings.append(line)
                meta.update(nodata_value=values[0], nodata_source="detected")
                if len(values) > 1:
                    meta["nodata_values"] = values
    declared = meta.get("nodata_value")
    if isinstance(declared, float) and math.isnan(declared):
        meta["nodata_value"] = None  # NaN is no JSON number: the holes are the NaN cells
    if not whole and holes.all():
        raise SceneError(f"DEM {source!r}: every cell is nodata")
    if whole:
        _check_peak(source, max(abs(lo), abs(hi)))
    else:
        _check_values(source, z, ~holes)
    cell = raw.cell
    if cell is None:
        cell = (1.0, 1.0)
        meta["cell_source"] = "default (no georeferencing; pass a cell size)"
        warnings.append(
            f"DEM {source!r} has no georeferencing: its cells are taken as 1 x 1 m "
            "(give the cell size, --cell-size M, if they are not)"
        )
    cell_x, cell_y = float(cell[0]), float(cell[1])
    if not (cell_x > 0 and cell_y > 0 and math.isfinite(cell_x) and math.isfinite(cell_y)):
        raise SceneError(f"DEM {source!r}: invalid cell size {cell_x} x {cell_y}")
    filled = fill_holes(z, holes) if not whole and holes.any() else z
    _check_slopes(source, filled, cell_x, cell_y)
    meta.update(
        source=source,
        shape=[int(z.shape[0]), int(z.shape[1])],
        nodata_cells=0 if whole else int(holes.sum()),
        cell_m=[cell_x, cell_y],
    )
    return Dem(
        elevation=np.ascontiguousarray(filled),
        nodata=np.ascontiguousarray(holes),
        cell_x=cell_x,
        cell_y=cell_y,
        meta=meta,
        warnings=tuple(warnings),
    )
