"""Issue 13's scene rows: hostile DEMs and tampered bundles refused in one line, sentinels
detected, holes filled fast and right, poor codings warned about."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tifffile

from station.apps.cli import main
from station.errors import SceneError
from station.scene.bundle import SceneBundle, build_scene
from station.scene.dem import SENTINELS, fill_holes, load_dem
from station.scene.orientation import horn_normals
from station.scene.synthetic import fractal_terrain


def _ramp(shape: tuple[int, int] = (24, 30)) -> np.ndarray:
    z: np.ndarray = np.add.outer(np.arange(shape[0]) * 2.0, np.arange(shape[1]) * 3.0) + 100.0
    return z


def _doubts(obj: Any) -> tuple[str, ...]:
    """``obj.warnings`` less the no-georeferencing line every bare ``.npy`` DEM has."""
    return tuple(w for w in obj.warnings if "no georeferencing" not in w)


def _write(path: Path, z: np.ndarray) -> Path:
    """``z`` as a DEM file of the format ``path``'s extension names."""
    if path.suffix == ".npy":
        np.save(path, z)
    elif path.suffix == ".npz":
        np.savez(path, elevation=z)
    elif path.suffix == ".tif":
        tifffile.imwrite(path, z)
    else:
        rows = "\n".join(" ".join(repr(float(v)) for v in row) for row in z)
        path.write_text(f"ncols {z.shape[1]}\nnrows {z.shape[0]}\ncellsize 10\n{rows}\n")
    return path


def _one_line(exc: pytest.ExceptionInfo[SceneError]) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# --------------------------------------------------------------------------- dtypes


@pytest.mark.parametrize("suffix", [".npy", ".npz", ".tif"])
@pytest.mark.parametrize("dtype", ["complex128", "complex64", "bool", "<U3", "datetime64[s]"])
def test_non_real_dtypes_refused_in_every_format(tmp_path: Path, suffix: str, dtype: str) -> None:
    if suffix == ".tif" and dtype[0] in "<d":
        pytest.skip("TIFF holds no text or dates")
    z = np.ones((5, 6)).astype(dtype)
    path = _write(tmp_path / f"d{suffix}", z)
    with pytest.raises(SceneError) as exc:
        load_dem(path)
    assert "not a numeric grid" in _one_line(exc)


@pytest.mark.parametrize("dtype", ["int8", "uint16", "int32", "float16", "float32", "float64"])
def test_real_dtypes_accepted(tmp_path: Path, dtype: str) -> None:
    dem = load_dem(_write(tmp_path / "d.npy", _ramp().astype(dtype)))
    assert dem.elevation.dtype == np.float64 and not _doubts(dem)


# --------------------------------------------------------------------------- overflow


@pytest.mark.parametrize("suffix", [".npy", ".asc"])
@pytest.mark.parametrize("value", [1e200, 1.7e308, -1e200, 2e9])
def test_values_whose_slopes_overflow_refused(tmp_path: Path, suffix: str, value: float) -> None:
    z = _ramp()
    z[4:9, 5:9] = value
    with pytest.raises(SceneError) as exc:
        load_dem(_write(tmp_path / f"d{suffix}", z))
    assert "would overflow" in _one_line(exc)


def test_uniformly_huge_grid_refused(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="would overflow"):
        load_dem(_write(tmp_path / "d.npy", np.full((6, 6), 1.7e308)))


def test_slope_beyond_limit_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "d.npy", _ramp())
    with pytest.raises(SceneError) as exc:
        load_dem(path, cell_size=1e-300)
    assert "slope" in _one_line(exc)


# --------------------------------------------------------------------------- sentinels


@pytest.mark.parametrize(
    ("dtype", "sentinels"),
    [
        ("int16", [-32768.0]),
        ("int16", [-32767.0]),
        ("int16", [32767.0]),
        ("int16", [-32767.0, 32767.0]),
        ("int32", [-9999.0]),
        ("float32", [-9999.0]),
        ("float32", [3.4e38]),
        ("float32", [float(np.finfo(np.float32).max)]),
        ("float32", [-float(np.finfo(np.float32).max)]),
    ],
)
def test_undeclared_sentinel_detected_with_one_warning(
    tmp_path: Path, dtype: str, sentinels: list[float]
) -> None:
    z = _ramp().astype(dtype)
    expected = np.zeros(z.shape, bool)
    for k, value in enumerate(sentinels):
        z[3 + k, 4 : 7 + k] = value
        expected[3 + k, 4 : 7 + k] = True
    path = _write(tmp_path / "d.npy", z)
    dem = load_dem(path)
    np.testing.assert_array_equal(dem.nodata, expected)
    assert dem.meta["nodata_source"] == "detected"
    assert len(_doubts(dem)) == 1 and "taken as nodata" in _doubts(dem)[0]
    assert all(f"{v:g}" in _doubts(dem)[0] for v in sentinels)
    np.testing.assert_allclose(dem.elevation, _ramp(), atol=1e-6)  # filled back to the ramp
    # An explicit nodata (gdaldem's -srcnodata) overrides the guess: NaN means "none"
    # (and the float32 extremes, taken as elevations, are then refused).
    if max(abs(v) for v in sentinels) > 1e9:
        with pytest.raises(SceneError, match="would overflow"):
            load_dem(path, nodata=float("nan"))
        return
    plain = load_dem(path, nodata=float("nan"))
    assert not plain.nodata.any() and not _doubts(plain)
    assert plain.meta["nodata_source"] == "argument"


def test_sentinel_within_the_data_is_not_nodata(tmp_path: Path) -> None:
    z = _ramp() - 10100.0  # a deep trench: -9999 lies inside the range of the others
    z[2, 2] = -9999.0
    dem = load_dem(_write(tmp_path / "d.npy", z))
    assert not dem.nodata.any() and not _doubts(dem)


def test_explicit_and_declared_nodata_warn_nothing(tmp_path: Path) -> None:
    z = _ramp()
    z[5, 5] = -9999.0
    z[6, 6] = 7.0  # the value named explicitly
    dem = load_dem(_write(tmp_path / "d.npy", z), nodata=7.0)
    assert dem.nodata[6, 6] and not dem.nodata[5, 5] and not _doubts(dem)
    text = "ncols 4\nnrows 3\ncellsize 10\nNODATA_value -32768\n"
    text += "1 2 3 4\n5 -32768 7 8\n9 10 11 -9999\n"
    (tmp_path / "g.asc").write_text(text)
    declared = load_dem(tmp_path / "g.asc")
    assert declared.nodata.sum() == 1 and not _doubts(declared)
    assert declared.meta["nodata_source"] == "file"


def test_sentinel_list_covers_the_issue() -> None:
    for value in (-32768, -32767, -9999, 3.4e38, float(np.finfo(np.float32).max)):
        assert value in SENTINELS


def test_cli_nodata_option_and_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    z = _ramp().astype(np.int16)
    z[3, 3:6] = -32767
    dem = _write(tmp_path / "d.npy", z)
    argv = ["shade", "--dem", str(dem), "--cell-size", "1", "--out", str(tmp_path / "h.npy")]
    assert main(argv) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "warning" in err[0] and "-32767" in err[0]
    assert np.load(tmp_path / "h.npy")[3, 3:6].tolist() == [0.0, 0.0, 0.0]
    argv = ["shade", "--dem", str(dem), "--nodata", "nan", "--out", str(tmp_path / "h.npy")]
    assert main([*argv, "--cell-size", "1"]) == 0
    assert capsys.readouterr().err == ""
    out = tmp_path / "s.scene"
    assert main(["scene", "build", "--dem", str(dem), "--out", str(out)]) == 0
    assert "-32767" in capsys.readouterr().err
    argv = ["scene", "build", "--dem", str(dem), "--nodata", "-32767", "--cell-size", "1"]
    assert main([*argv, "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------------- filling


def test_plane_with_many_holes_filled_back_to_the_plane() -> None:
    rng = np.random.default_rng(3)
    z = _ramp((120, 150))
    holes = rng.random(z.shape) < 0.2
    holes[0, 0] = holes[-1, -1] = holes[0, 70] = holes[60, 0] = True  # corners and edges
    holes[:3, :3] = True
    out = fill_holes(np.where(holes, np.nan, z), holes)
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(out[~holes], z[~holes])
    np.testing.assert_allclose(out[holes], z[holes], atol=1e-6)
    # The orientation of filled cells is the plane's.
    n = horn_normals(out, 1.0, 1.0)[2:-2, 2:-2]
    np.testing.assert_allclose(n, horn_normals(z, 1.0, 1.0)[2:-2, 2:-2], atol=1e-6)


def test_large_hole_filled_flat_and_finite() -> None:
    z = _ramp((80, 80))
    holes = np.zeros(z.shape, bool)
    holes[10:50, 10:50] = True  # 1600 cells: nearest fill
    holes[60, 60] = True
    out = fill_holes(np.where(holes, np.nan, z), holes)
    assert np.isfinite(out).all()
    assert out[60, 60] == pytest.approx(z[60, 60])
    assert out[10:50, 10:50].min() >= z[9:51, 9:51].min()
    assert out[10:50, 10:50].max() <= z[9:51, 9:51].max()


def test_fill_smooth_on_rough_terrain() -> None:
    z = fractal_terrain((64, 64), seed=2, relief=300.0)
    holes = np.random.default_rng(0).random(z.shape) < 0.1
    out = fill_holes(np.where(holes, np.nan, z), holes)
    # Each filled cell lies within its 4 neighbours' range (a harmonic fill has no spikes).
    pad = np.pad(out, 1, mode="edge")
    nb = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
    assert (out[holes] >= nb.min(0)[holes] - 1e-9).all()
    assert (out[holes] <= nb.max(0)[holes] + 1e-9).all()


# --------------------------------------------------------------------------- bundles


def _rewrite(path: Path, edit: Callable[[dict[str, np.ndarray]], None]) -> None:
    """Re-save the bundle at ``path`` with ``edit`` applied to its arrays."""
    with np.load(path) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    edit(arrays)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub is too narrow
    path.write_bytes(buf.getvalue())


def _manifest(edit: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, np.ndarray]], None]:
    def apply(arrays: dict[str, np.ndarray]) -> None:
        m = json.loads(arrays["manifest"].tobytes())
        edit(m)
        arrays["manifest"] = np.frombuffer(json.dumps(m).encode(), dtype=np.uint8)

    return apply


def _set(
    name: str, index: tuple[Any, ...], value: float
) -> Callable[[dict[str, np.ndarray]], None]:
    def apply(arrays: dict[str, np.ndarray]) -> None:
        arrays[name][index] = value

    return apply


def _scale_normals(arrays: dict[str, np.ndarray]) -> None:
    arrays["attr_normals"][3, 4] *= 2.0


def _normals_float32(arrays: dict[str, np.ndarray]) -> None:
    arrays["attr_normals"] = arrays["attr_normals"][:, :-1]


def _codings(bank: str, key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def apply(m: dict[str, Any]) -> None:
        m["codings"][bank][key] = value

    return apply


def _nx_range(m: dict[str, Any]) -> None:
    m["codings"]["nx"]["lo"] = m["codings"]["nx"]["hi"]


TAMPER = [
    ("paper44", _set("attr_normals", (2, 3, 0), np.nan), "'normals' holds NaN"),
    ("paper44", _set("attr_normals", (2, 3, 2), np.inf), "'normals' holds NaN"),
    ("paper44", _scale_normals, "not unit vectors"),
    ("paper44", _set("attr_depth", (1, 1), np.nan), "'depth' holds NaN"),
    ("paper44", _set("attr_depth", (1, 1), -5.0), "'depth' is negative"),
    ("paper44", _set("attr_albedo", (1, 1, 0), 3.0), "'albedo' is outside"),
    ("paper44", _normals_float32, "attribute 'normals' is float64"),
    ("paper44", _manifest(_codings("orient", "p_range", [0.5, 0.5])), "lo < hi"),
    ("paper44", _manifest(_codings("orient", "q_range", [1.0, -1.0])), "lo < hi"),
    ("paper44", _manifest(_codings("orient", "p_range", [float("nan"), 1.0])), "non-finite"),
    ("paper44", _manifest(_codings("depth", "hi", float("inf"))), "non-finite"),
    ("paper44", _manifest(_codings("depth", "lo", 0.0)), "depth range"),
    ("paper44", _manifest(_codings("depth", "hi", 1e-9)), "depth range"),
    ("linear3", _manifest(_nx_range), "nx range"),
    ("paper44", _manifest(lambda m: m.update(warnings="x")), "warnings"),
    ("paper44", _manifest(lambda m: m["geometry"].update(z_factor=float("nan"))), "non-finite"),
]


@pytest.mark.parametrize(("coding", "edit", "message"), TAMPER)
def test_tampered_bundle_refused_in_one_line(
    tmp_path: Path,
    coding: str,
    edit: Callable[[dict[str, np.ndarray]], None],
    message: str,
) -> None:
    path = tmp_path / "s.scene"
    build_scene("synthetic:20x16:3", coding=coding).save(path)
    SceneBundle.load(path)  # the untouched file loads
    _rewrite(path, edit)
    with pytest.raises(SceneError) as exc:
        SceneBundle.load(path)
    text = _one_line(exc)
    assert message in text and str(path) in text


def test_cli_refuses_tampered_bundle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.scene"
    build_scene("synthetic:20x16:3").save(path)
    _rewrite(path, _set("attr_depth", (0, 0), np.nan))
    assert main(["scene", "info", str(path)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "depth" in err[0]


def test_non_finite_manifest_never_written(tmp_path: Path) -> None:
    bundle = build_scene("synthetic:20x16:3")
    bundle.meta["geometry"]["observer"] = [float("nan"), 0.0, 0.0]
    with pytest.raises(SceneError, match="NaN or infinite"):
        bundle.save(tmp_path / "s.scene")
    assert not (tmp_path / "s.scene").exists()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"view": "perspective", "size": (100000, 100000)},
        {"view": "perspective", "eye": (float("inf"), 0.0, 1000.0)},
        {"view": "perspective", "look": (float("nan"), -10.0)},
        {"observer": (float("nan"), 0.0, 0.0)},
        {"z_factor": float("nan")},
    ],
)
def test_non_finite_or_huge_geometry_refused(kwargs: dict[str, Any]) -> None:
    with pytest.raises(SceneError) as exc:
        build_scene("synthetic:20x16:3", **kwargs)
    _one_line(exc)


# --------------------------------------------------------------------------- quality warnings


def _steep(tmp_path: Path) -> Path:
    """Rough terrain steep all over (1 m cells, 10 m steps): too much for 4+4 bits. One
    spike or cliff would not do: the codings give outliers codes of their own."""
    z = np.random.default_rng(0).normal(size=(48, 48)).cumsum(axis=0) * 10.0
    return _write(tmp_path / "steep.npy", z)


def test_poor_coding_warns_and_names_a_better_one(tmp_path: Path) -> None:
    bundle = build_scene(str(_steep(tmp_path)), coding="paper44")
    assert len(_doubts(bundle)) == 1
    line = _doubts(bundle)[0]
    assert line.startswith("coding paper44: predicted shading error")
    better = line.rsplit("; ", 1)[1].split()[0]
    assert better in ("palette", "linear3", "pair88")
    # Stored in the manifest: a loaded bundle (what render reads) has it too.
    path = bundle.save(tmp_path / "s.scene")
    assert _doubts(SceneBundle.load(path)) == _doubts(bundle)
    assert not _doubts(build_scene(str(_steep(tmp_path)), coding=better))


@pytest.mark.parametrize("coding", ["paper44", "palette", "linear3", "pair88"])
def test_ordinary_scene_has_no_warning(coding: str) -> None:
    assert build_scene("sample:jacksboro", coding=coding).warnings == ()


def test_cli_build_prints_the_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["scene", "build", "--dem", str(_steep(tmp_path)), "--cell-size", "1"]
    assert main([*argv, "--out", str(tmp_path / "s.scene")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "predicted shading error" in err[0]


def test_bundle_zip_untouched_loads(tmp_path: Path) -> None:
    path = build_scene("synthetic:20x16:3").save(tmp_path / "s.scene")
    assert zipfile.is_zipfile(path)
    assert _doubts(SceneBundle.load(path)) == ()
