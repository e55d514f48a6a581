"""DEM input: GeoTIFF (geographic and projected, nodata), ESRI ASCII, NumPy, samples, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import tifffile

from station.errors import SceneError
from station.scene.dem import fill_holes, geographic_cell_size, load_dem


def _geokeys(model: int, extra: list[tuple[int, int]]) -> list[int]:
    keys = [(1024, model), (1025, 1), *extra]
    out = [1, 1, 0, len(keys)]
    for key, value in keys:
        out += [key, 0, 1, value]
    return out


def _write_geotiff(
    path: Path,
    z: np.ndarray,
    scale: tuple[float, float],
    origin: tuple[float, float],
    model: int,
    nodata: str | None,
    extra_keys: list[tuple[int, int]] | None = None,
) -> None:
    keys = _geokeys(model, extra_keys or [])
    tags = [
        (33550, "d", 3, (scale[0], scale[1], 0.0), False),
        (33922, "d", 6, (0.0, 0.0, 0.0, origin[0], origin[1], 0.0), False),
        (34735, "H", len(keys), keys, False),
    ]
    if nodata is not None:
        tags.append((42113, "s", 0, nodata, False))
    tifffile.imwrite(path, z, extratags=tags)


def test_geographic_geotiff_cell_size_in_metres_and_nodata(tmp_path: Path) -> None:
    z = np.arange(20 * 30, dtype=np.float32).reshape(20, 30)
    z[5, 7] = -9999.0
    z[10:13, 20:23] = -9999.0
    d = 1.0 / 1200  # 3 arc-seconds
    path = tmp_path / "geo.tif"
    _write_geotiff(
        path, z, (d, d), (-84.4, 36.7), model=2, nodata="-9999", extra_keys=[(2048, 4326)]
    )
    dem = load_dem(path)
    lat = 36.7 - 10 * d
    assert dem.meta["crs"] == "geographic"
    assert dem.meta["latitude"] == pytest.approx(lat)
    # The spherical rule of thumb within 0.3 %; the standard series for the WGS 84 degree
    # lengths (independent of the radii-of-curvature formula used) within 1e-5.
    phi = math.radians(lat)
    assert dem.cell_x == pytest.approx(d * 111320 * math.cos(phi), rel=3e-3)
    assert dem.cell_x == pytest.approx(
        d * (111412.84 * math.cos(phi) - 93.5 * math.cos(3 * phi)), rel=1e-5
    )
    assert dem.cell_y == pytest.approx(
        d * (111132.92 - 559.82 * math.cos(2 * phi) + 1.175 * math.cos(4 * phi)), rel=1e-5
    )
    assert (dem.cell_x, dem.cell_y) == pytest.approx(geographic_cell_size(d, d, lat))
    assert dem.nodata.sum() == 10
    assert dem.nodata[5, 7] and dem.nodata[11, 21]
    assert np.isfinite(dem.elevation).all()
    assert dem.elevation.min() >= 0.0  # the nodata value never reaches the elevations
    # Filled smoothly: the linear ramp is reproduced inside small holes.
    assert dem.elevation[5, 7] == pytest.approx(5 * 30 + 7, abs=0.5)


def test_projected_geotiff_uses_its_cell_size(tmp_path: Path) -> None:
    z = np.random.default_rng(0).normal(300, 10, (16, 12))
    path = tmp_path / "utm.tif"
    _write_geotiff(
        path,
        z,
        (25.0, 30.0),
        (500000.0, 4100000.0),
        model=1,
        nodata=None,
        extra_keys=[(3072, 32617), (3076, 9001)],
    )
    dem = load_dem(path)
    assert dem.meta["crs"] == "projected"
    assert (dem.cell_x, dem.cell_y) == (25.0, 30.0)
    assert not dem.nodata.any()
    np.testing.assert_allclose(dem.elevation, z)


def test_projected_geotiff_in_feet(tmp_path: Path) -> None:
    path = tmp_path / "ft.tif"
    _write_geotiff(
        path,
        np.zeros((5, 5), np.float32),
        (10.0, 10.0),
        (0.0, 0.0),
        model=1,
        nodata=None,
        extra_keys=[(3076, 9002)],
    )
    dem = load_dem(path)
    assert dem.cell_x == pytest.approx(3.048)


def test_ascii_grid(tmp_path: Path) -> None:
    rows = [[1, 2, 3, 4], [5, -9999, 7, 8], [9, 10, 11, 12]]
    text = "ncols 4\nnrows 3\nxllcorner 500000\nyllcorner 4000000\ncellsize 10\n"
    text += "NODATA_value -9999\n" + "\n".join(" ".join(map(str, r)) for r in rows) + "\n"
    path = tmp_path / "g.asc"
    path.write_text(text)
    dem = load_dem(path)
    assert dem.shape == (3, 4)
    assert (dem.cell_x, dem.cell_y) == (10.0, 10.0)
    assert dem.meta["crs"] == "projected"
    assert dem.nodata.sum() == 1 and dem.nodata[1, 1]
    assert dem.elevation[0, 0] == 1.0  # first data row is the northern one
    assert dem.elevation[1, 1] == pytest.approx(6.0, abs=0.5)


def test_ascii_grid_geographic_with_prj(tmp_path: Path) -> None:
    d = 1.0 / 1200
    text = f"ncols 5\nnrows 4\nxllcenter -84.4\nyllcenter 36.5\ncellsize {d}\n"
    text += "\n".join(" ".join(["100"] * 5) for _ in range(4)) + "\n"
    (tmp_path / "g.asc").write_text(text)
    (tmp_path / "g.prj").write_text('GEOGCS["WGS 84",DATUM["WGS_1984"]]')
    dem = load_dem(tmp_path / "g.asc")
    assert dem.meta["crs"] == "geographic" and dem.meta["crs_source"] == "prj"
    assert dem.cell_x == pytest.approx(d * 111320 * math.cos(math.radians(36.5)), rel=3e-3)
    (tmp_path / "g.prj").write_text('PROJCS["UTM 17N",GEOGCS["WGS 84"]]')
    assert load_dem(tmp_path / "g.asc").meta["crs"] == "projected"


def test_ascii_grid_truncated(tmp_path: Path) -> None:
    path = tmp_path / "t.asc"
    path.write_text("ncols 4\nnrows 3\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3 4\n5 6\n")
    with pytest.raises(SceneError, match="truncated"):
        load_dem(path)


def test_npy_and_npz(tmp_path: Path) -> None:
    z = np.random.default_rng(1).normal(0, 1, (8, 9))
    np.save(tmp_path / "a.npy", z)
    dem = load_dem(tmp_path / "a.npy", cell_size=5.0)
    assert (dem.cell_x, dem.cell_y) == (5.0, 5.0)
    np.testing.assert_allclose(dem.elevation, z)
    np.savez(tmp_path / "b.npz", elevation=z, cell_x=2.0, cell_y=3.0)
    dem = load_dem(tmp_path / "b.npz")
    assert (dem.cell_x, dem.cell_y) == (2.0, 3.0)


def test_nan_hole_is_filled_and_masked(tmp_path: Path) -> None:
    y, x = np.mgrid[0:40, 0:50].astype(float)
    plane = 2.0 * x + 3.0 * y
    z = plane.copy()
    z[30:34, 5:10] = np.nan  # small: the plane back
    z[25:40, 30:50] = np.nan  # at the border and a corner: the plane continued
    z[0:22, :] = np.nan  # 1100 cells, more than SMALL_HOLE: nearest fill
    np.save(tmp_path / "h.npy", z)
    dem = load_dem(tmp_path / "h.npy")
    assert dem.nodata.sum() == 20 + 300 + 1100
    assert np.isfinite(dem.elevation).all()
    np.testing.assert_allclose(dem.elevation[30:34, 5:10], plane[30:34, 5:10], atol=1e-3)
    np.testing.assert_allclose(dem.elevation[25:40, 30:50], plane[25:40, 30:50], atol=1e-3)
    valid = ~dem.nodata
    big = dem.elevation[0:22]
    assert z[valid].min() - 1e-9 <= big.min() and big.max() <= z[valid].max() + 1e-9
    np.testing.assert_array_equal(big, np.broadcast_to(plane[22], big.shape))  # nearest


def test_fill_holes_leaves_valid_cells() -> None:
    z = np.arange(25.0).reshape(5, 5)
    holes = np.zeros((5, 5), bool)
    holes[2, 2] = True
    out = fill_holes(z, holes)
    np.testing.assert_array_equal(out[~holes], z[~holes])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (np.full((4, 4), np.nan), "every cell is nodata"),
        (np.zeros((2, 5)), "too small"),
        (np.zeros((3, 3, 3)), "2-D"),
    ],
)
def test_unusable_arrays(tmp_path: Path, content: np.ndarray, message: str) -> None:
    np.save(tmp_path / "x.npy", content)
    with pytest.raises(SceneError, match=message):
        load_dem(tmp_path / "x.npy")


def test_size_checked_before_reading(tmp_path: Path) -> None:
    # A header announcing 10^10 cells and no data: refused from the header alone.
    path = tmp_path / "huge.npy"
    with path.open("wb") as f:
        np.lib.format.write_array_header_1_0(
            f, {"descr": "<f8", "fortran_order": False, "shape": (100000, 100000)}
        )
    with pytest.raises(SceneError, match="exceeds"):
        load_dem(path)
    tif = tmp_path / "big.tif"
    tifffile.imwrite(tif, np.zeros((64, 64), np.float32))
    with pytest.raises(SceneError, match="exceeds"):
        load_dem(tif, max_cells=1000)


def test_truncated_and_garbage_files(tmp_path: Path) -> None:
    tif = tmp_path / "t.tif"
    tifffile.imwrite(tif, np.random.default_rng(2).normal(size=(64, 64)).astype(np.float32))
    data = tif.read_bytes()
    tif.write_bytes(data[: len(data) // 2])
    with pytest.raises(SceneError):
        load_dem(tif)
    np.save(tmp_path / "t.npy", np.zeros((50, 50)))
    raw = (tmp_path / "t.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(raw[:1000])
    with pytest.raises(SceneError):
        load_dem(tmp_path / "t.npy")
    (tmp_path / "g.tif").write_bytes(b"not a tiff at all")
    with pytest.raises(SceneError, match="cannot read"):
        load_dem(tmp_path / "g.tif")
    with pytest.raises(SceneError, match="no such file"):
        load_dem(tmp_path / "missing.tif")
    with pytest.raises(SceneError, match="unknown format"):
        load_dem(tmp_path / "t.xyz") if (tmp_path / "t.xyz").write_text("1") else None


def test_sample_jacksboro_is_north_up() -> None:
    dem = load_dem("sample:jacksboro")
    assert dem.shape == (344, 403)
    assert dem.meta["crs"] == "geographic"
    assert dem.meta["latitude"] == pytest.approx(36.59, abs=0.01)
    # 3 arc-seconds: ~74.6 m east-west at 36.6 N, ~92.5 m north-south.
    assert dem.cell_x == pytest.approx(74.6, abs=0.2)
    assert dem.cell_y == pytest.approx(92.5, abs=0.2)
    # Row 0 is north: matplotlib's own hillshading example shows row 0 at the top.
    from matplotlib import cbook

    with np.load(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False)) as d:
        assert float(d["ymin"]) > float(d["ymax"])  # the file's first row is the northern one
        np.testing.assert_array_equal(dem.elevation, d["elevation"])


def test_sample_topobathy_is_flipped_north_up_and_keeps_negative_values() -> None:
    dem = load_dem("sample:topobathy")
    from matplotlib import cbook

    with np.load(cbook.get_sample_data("topobathy.npz", asfileobj=False)) as d:
        lat = d["latitude"]
        topo = d["topo"]
    assert lat[0] < lat[-1]
    np.testing.assert_array_equal(dem.elevation, topo[::-1])
    assert dem.elevation.min() < 0
    assert 2000 < dem.cell_x < 3000


def test_unknown_sample() -> None:
    with pytest.raises(SceneError, match="unknown sample"):
        load_dem("sample:nowhere")
