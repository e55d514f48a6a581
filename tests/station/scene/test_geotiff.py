"""GeoTIFFs as GDAL writes them (tests/data/dem, made by its make.sh from base.asc): every
compression, predictor and layout loads with the grid's values, geotransform and nodata;
a damaged file is one clean line; ``station shade`` agrees with ``gdaldem hillshade``."""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from station.apps.cli import main
from station.errors import SceneError
from station.files.geotiff import TiffReadError, read_geotiff
from station.scene.dem import geographic_cell_size, load_dem

DATA = Path(__file__).resolve().parents[2] / "data" / "dem"
NODATA = -9999.0
# base.asc's grid: 3 arc-second cells, its north-west corner (GDAL's origin)
DEG = 0.0008333333333333334
WEST, NORTH = -84.31375, 36.61958333333333 + 36 * DEG
UTM_ORIGIN, UTM_CELL = (745000.0, 4070000.0), 30.0

#: fixture -> (dtype stored, compression, tiled, bigtiff, overviews, projected)
FIXTURES = {
    "lzw_int16.tif": ("int16", "LZW", False, False, 0, False),
    "deflate_pred2_int16.tif": ("int16", "DEFLATE", False, False, 0, False),
    "deflate_pred3_float32.tif": ("float32", "DEFLATE", False, False, 0, False),
    "zstd_float32_utm.tif": ("float32", "ZSTD", False, False, 0, True),
    "tiled_lzw_float32_utm.tif": ("float32", "LZW", True, False, 0, True),
    "bigtiff_deflate_float64.tif": ("float64", "DEFLATE", False, True, 0, False),
    "point_int16.tif": ("int16", "LZW", False, False, 0, False),
    "cog_int16.tif": ("int16", "DEFLATE", True, False, 2, False),
}


def _base() -> np.ndarray:
    """The grid every fixture was made from (north row first, as ESRI grids are)."""
    return np.loadtxt(DATA / "base.asc", skiprows=6)


def _expected(dtype: str) -> np.ndarray:
    """The base as GDAL stored it: to the nearest integer for int16 (its fractions are
    0, 0.25 and 0.75, so rounding is unambiguous), else exactly (quarter metres)."""
    base = _base()
    return np.rint(base) if dtype == "int16" else base.astype(dtype).astype(np.float64)


def _bad_tiff_cases(tmp: Path) -> dict[str, Path]:
    """Damaged copies of the fixtures: cut short, garbage after a TIFF header, noise, and
    compressed data scrambled."""
    lzw = (DATA / "lzw_int16.tif").read_bytes()
    pred3 = bytearray((DATA / "deflate_pred3_float32.tif").read_bytes())
    rng = np.random.default_rng(10)
    cases = {
        "cut in the tags": lzw[:300],
        "cut in the data": lzw[: len(lzw) // 2],
        "cut by one byte": lzw[:-1],
        "header and garbage": b"II*\x00" + rng.bytes(2000),
        "noise": rng.bytes(3000),
        "empty": b"",
    }
    page = _first_strip(DATA / "deflate_pred3_float32.tif")
    for i in range(page[0] + 16, page[0] + page[1]):
        pred3[i] ^= 0x5A
    cases["scrambled deflate"] = bytes(pred3)
    out = {}
    for i, (name, data) in enumerate(cases.items()):
        path = tmp / f"bad{i}.tif"
        path.write_bytes(data)
        out[name] = path
    return out


def _first_strip(path: Path) -> tuple[int, int]:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        page = tif.pages.first
        return int(page.dataoffsets[0]), int(page.databytecounts[0])


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_every_fixture_loads_with_its_values_geotransform_and_nodata(name: str) -> None:
    dtype, compression, tiled, bigtiff, overviews, projected = FIXTURES[name]
    dem = load_dem(DATA / name)
    holes = _base() == NODATA
    assert dem.shape == (36, 40)
    np.testing.assert_array_equal(dem.nodata, holes)
    np.testing.assert_array_equal(dem.elevation[~holes], _expected(dtype)[~holes])
    assert np.isfinite(dem.elevation).all()
    m = dem.meta
    assert m["nodata_value"] == NODATA and m["nodata_source"] == "file"
    assert (m["compression"], m["layout"] == "tiled", m["bigtiff"], m["overviews"]) == (
        compression,
        tiled,
        bigtiff,
        overviews,
    )
    if projected:
        assert m["crs"] == "projected"
        assert m["origin"] == pytest.approx(UTM_ORIGIN, abs=1e-6)
        assert (dem.cell_x, dem.cell_y) == (UTM_CELL, UTM_CELL)
    else:  # a PixelIsPoint file's tiepoint is a cell centre: the same corner once read
        assert m["crs"] == "geographic"
        assert m["origin"] == pytest.approx((WEST, NORTH), abs=1e-9)
        assert m["cell_deg"] == pytest.approx([DEG, DEG], rel=1e-12)
        lat = NORTH - 18 * DEG
        assert m["latitude"] == pytest.approx(lat, abs=1e-9)
        cell = geographic_cell_size(DEG, DEG, lat)
        assert (dem.cell_x, dem.cell_y) == pytest.approx(cell, rel=1e-12)
        assert 74 < dem.cell_x < 75 and 92 < dem.cell_y < 93  # metres at 36.6 N
    assert dem.warnings == ()


def test_the_fixtures_are_what_their_names_say() -> None:
    """Each fixture really has the compression and predictor it is named for."""
    import tifffile

    predictors = {"pred2": 2, "pred3": 3}
    for name in FIXTURES:
        with tifffile.TiffFile(DATA / name) as tif:
            page = tif.pages.first
            for key, value in predictors.items():
                if key in name:
                    assert int(page.predictor) == value, name
            assert (DATA / name).stat().st_size < 8192, name  # a few KB each
    tiff = read_geotiff(DATA / "cog_int16.tif")
    assert tiff.overviews == 2 and tiff.data.shape == (36, 40)  # the full image, not one
    assert read_geotiff(DATA / "point_int16.tif").pixel_is_point


def test_a_damaged_tiff_is_one_clean_line_and_nothing_from_tifffile(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, capsys: pytest.CaptureFixture[str]
) -> None:
    caplog.set_level(logging.DEBUG)
    for what, path in _bad_tiff_cases(tmp_path).items():
        with pytest.raises(SceneError) as info:
            load_dem(path)
        text = str(info.value)
        assert "\n" not in text and text.startswith(f"DEM {str(path)!r}: "), (what, text)
        assert "<tifffile" not in text, (what, text)
        assert isinstance(info.value.__cause__, TiffReadError | None), what
    assert not [r for r in caplog.records if r.name.startswith("tifffile")]
    assert capsys.readouterr().err == ""
    assert logging.getLogger("tifffile").propagate  # restored after each read


def test_a_damaged_tiff_on_the_command_line_prints_one_line(tmp_path: Path) -> None:
    bad = _bad_tiff_cases(tmp_path)["cut in the tags"]
    done = subprocess.run(
        [sys.executable, "-m", "station.apps.cli", "shade", "--dem", str(bad), "--out",
         str(tmp_path / "s.png")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("station shade: error: DEM ")
    assert "truncated" in done.stderr


def test_a_tag_pointing_off_the_file_is_a_warning_not_silence(tmp_path: Path) -> None:
    """tifffile drops a tag whose value lies past the end of the file; losing the tiepoint
    loses the grid's latitude, so the reader says so."""
    import tifffile

    data = bytearray((DATA / "lzw_int16.tif").read_bytes())
    with tifffile.TiffFile(DATA / "lzw_int16.tif") as tif:
        entry = tif.pages.first.tags["ModelTiepointTag"].offset
    data[entry + 8 : entry + 12] = (len(data) + 4096).to_bytes(4, "little")
    damaged = tmp_path / "tags.tif"
    damaged.write_bytes(bytes(data))
    dem = load_dem(damaged)
    assert "origin" not in dem.meta
    assert any("damaged TIFF tags ignored" in w and "offset" in w for w in dem.warnings)
    assert all("\n" not in w for w in dem.warnings)


def test_a_missing_codec_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without imagecodecs tifffile has no LZW: the message says what is missing."""
    import tifffile

    monkeypatch.setattr(
        type(tifffile.TIFF.DECOMPRESSORS),
        "__contains__",
        lambda self, key: key != 5,
    )
    with pytest.raises(SceneError, match="LZW compression needs a codec that neither"):
        load_dem(DATA / "lzw_int16.tif")  # imagecodecs there, but without this codec
    monkeypatch.setitem(sys.modules, "imagecodecs", None)  # as if not installed
    with pytest.raises(SceneError, match="LZW compression needs the imagecodecs package"):
        load_dem(DATA / "lzw_int16.tif")


GDALDEM = shutil.which("gdaldem")


@pytest.mark.skipif(GDALDEM is None, reason="gdaldem (Debian's gdal-bin) is not installed")
@pytest.mark.parametrize("name", ["zstd_float32_utm.tif", "tiled_lzw_float32_utm.tif"])
@pytest.mark.parametrize(("az", "alt"), [(315.0, 45.0), (200.0, 30.0)])
def test_shade_matches_gdaldem_hillshade(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, az: float, alt: float
) -> None:
    """Rounded, ``station shade`` is ``gdaldem hillshade`` on every cell gdaldem shades.

    gdaldem leaves 0 (nodata) on the outer ring and on every cell whose 3x3 window holds a
    nodata cell; the station fills its holes first, so it shades those neighbours too.
    """
    import tifffile

    src = DATA / name
    ref_path, ours_path = tmp_path / "gdal.tif", tmp_path / "ours.npy"
    subprocess.run(
        [str(GDALDEM), "hillshade", "-q", "-az", str(az), "-alt", str(alt), str(src),
         str(ref_path)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    argv = ["shade", "--dem", str(src), "--sun-az", str(az), "--sun-el", str(alt)]
    assert main([*argv, "--out", str(ours_path)]) == 0
    capsys.readouterr()
    ref = tifffile.imread(ref_path).astype(np.float64)
    ours = np.load(ours_path)
    shaded = ref > 0
    assert shaded.sum() >= 0.85 * ref.size
    np.testing.assert_array_equal(np.rint(ours[shaded]), ref[shaded])
    assert float(np.abs(ours[shaded] - ref[shaded]).max()) <= 0.5 + 1e-9
    # where gdaldem shades nothing: the ring, the holes and their 8 neighbours
    from scipy import ndimage

    holes = _base() == NODATA
    ring = np.ones(ref.shape, dtype=bool)
    ring[1:-1, 1:-1] = False
    np.testing.assert_array_equal(~shaded, ring | ndimage.binary_dilation(holes, np.ones((3, 3))))
    assert (ours[ring | holes] == 0).all() and (ours[~(ring | holes)] >= 1).all()
    assert math.isfinite(float(ours.sum()))
