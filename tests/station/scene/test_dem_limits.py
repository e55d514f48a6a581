"""DEM files that declare more than they hold: refused from their headers, before the data
are allocated, whatever the format (.npy, .npz, ESRI ASCII, GeoTIFF)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import tifffile

import station.scene.dem as dem_module
from station.errors import SceneError
from station.scene.dem import load_dem
from tests.station.scene.hostile import (
    SMALL_PEAK,
    deflated,
    npy_header,
    npy_member,
    peak_of,
    zeros_member,
    zip_archive,
)

# 8000^2 float64 = 512 MB: within the cell limit, so only the data check can refuse it.
BIG = (8000, 8000)


def test_npy_declaring_512mb_with_1kb_of_data(tmp_path: Path) -> None:
    path = tmp_path / "big.npy"
    path.write_bytes(npy_header(BIG, "<f8") + bytes(1024))
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError)
    assert "truncated: declares 512000000 data bytes, holds 1024" in str(exc)
    assert peak < SMALL_PEAK


def test_npy_non_numeric_and_bad_headers(tmp_path: Path) -> None:
    np.save(tmp_path / "s.npy", np.array([["a"] * 4] * 4))
    with pytest.raises(SceneError, match="not a numeric grid"):
        load_dem(tmp_path / "s.npy")
    huge_header = tmp_path / "h.npy"
    huge_header.write_bytes(b"\x93NUMPY\x02\x00" + (1 << 30).to_bytes(4, "little") + b"{")
    with pytest.raises(SceneError, match="header of 1073741824 bytes"):
        load_dem(huge_header)


def test_npz_elevation_that_its_member_cannot_hold(tmp_path: Path) -> None:
    data = npy_header(BIG, "<f8") + bytes(4096)
    path = zip_archive(tmp_path / "short.npz", [deflated("elevation.npy", data)])
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError) and "truncated" in str(exc)
    assert peak < SMALL_PEAK
    # The directory claiming the missing bytes does not help: deflate cannot inflate that far.
    lying = deflated("elevation.npy", data, declared_size=len(data) + 8 * BIG[0] * BIG[1])
    path = zip_archive(tmp_path / "lying.npz", [lying])
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError) and "compressed bytes can hold" in str(exc)
    assert peak < SMALL_PEAK


def test_npz_extra_members_are_not_read(tmp_path: Path) -> None:
    """Only scalars (and a latitude vector) are read besides the elevation: a 1 GiB member
    beside it costs nothing."""
    z = np.arange(120, dtype=np.float64).reshape(10, 12)
    path = zip_archive(
        tmp_path / "extra.npz",
        [
            npy_member("elevation.npy", z),
            npy_member("cell_x.npy", np.array(2.0)),
            npy_member("cell_y.npy", np.array(3.0)),
            zeros_member("junk.npy", (1 << 30,)),
        ],
    )
    dem: list[object] = []
    exc, peak = peak_of(lambda: dem.append(load_dem(path)))
    assert exc is None and peak < SMALL_PEAK
    np.testing.assert_array_equal(load_dem(path).elevation, z)
    assert (load_dem(path).cell_x, load_dem(path).cell_y) == (2.0, 3.0)


def test_npz_elevation_over_the_cell_limit(tmp_path: Path) -> None:
    path = zip_archive(tmp_path / "wide.npz", [zeros_member("elevation.npy", (32768, 32768))])
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError) and "exceeds the limit" in str(exc)
    assert peak < SMALL_PEAK


def test_ascii_grid_declaring_more_than_it_holds(tmp_path: Path) -> None:
    path = tmp_path / "big.asc"
    path.write_text(
        "ncols 8000\nnrows 8000\nxllcorner 0\nyllcorner 0\ncellsize 30\n" + "1 2 3 4\n" * 100
    )
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError) and "64000000 values in 800 bytes (truncated?)" in str(exc)
    assert peak < SMALL_PEAK


def test_ascii_grid_holding_more_than_it_declares(tmp_path: Path) -> None:
    path = tmp_path / "more.asc"
    path.write_text(
        "ncols 4\nnrows 3\nxllcorner 0\nyllcorner 0\ncellsize 1\n"
        + "1 2 3 4\n" * 3
        + "5 6 7 8\n" * 1000
    )
    with pytest.raises(SceneError, match="more than the 12 values its header declares"):
        load_dem(path)


def test_ascii_grid_read_in_blocks_equals_the_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(3)
    z = np.round(rng.normal(500, 80, (37, 41)), 3)
    body = "\n".join(" ".join(f"{v:.3f}" for v in row) for row in z)
    path = tmp_path / "g.asc"
    path.write_text(f"ncols 41\nnrows 37\nxllcorner 0\nyllcorner 0\ncellsize 10\n{body}\n")
    whole = load_dem(path).elevation
    monkeypatch.setattr(dem_module, "_ASC_BLOCK", 7)  # tokens split across every block
    np.testing.assert_array_equal(load_dem(path).elevation, whole)
    np.testing.assert_allclose(whole, z)


def test_geotiff_whose_data_are_missing(tmp_path: Path) -> None:
    path = tmp_path / "big.tif"
    tifffile.imwrite(path, shape=(4000, 4000), dtype="float32")  # 64 MB of image data
    os.truncate(path, 4096)
    exc, peak = peak_of(lambda: load_dem(path))
    assert isinstance(exc, SceneError) and "truncated" in str(exc)
    assert peak < SMALL_PEAK
