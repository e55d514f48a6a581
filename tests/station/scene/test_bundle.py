"""Scene bundles: build, save, load, validation of the manifest, the in-process cache."""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from station.errors import SceneError
from station.scene.bundle import FORMAT, VERSION, SceneBundle, build_scene, load_scene
from station.scene.dem import Dem
from station.scene.photo import sample_photo
from station.scene.synthetic import fractal_terrain, synthetic_dem
from tests.station.scene.test_bundle_limits import check_timings


def _small_dem() -> Dem:
    z = fractal_terrain((40, 50), seed=4, relief=600.0)
    nodata = np.zeros(z.shape, bool)
    nodata[5:8, 5:9] = True
    return Dem(
        elevation=z,
        nodata=nodata,
        cell_x=30.0,
        cell_y=30.0,
        meta={"source": "test", "crs": "projected"},
    )


@pytest.mark.parametrize(
    ("coding", "banks"),
    [
        ("paper44", {"orient", "depth"}),
        ("palette", {"orient", "depth"}),
        ("linear3", {"nx", "ny", "nz", "depth"}),
        ("pair88", {"n_hi", "n_lo", "depth"}),
    ],
)
def test_build_save_load_round_trip(tmp_path: Path, coding: str, banks: set[str]) -> None:
    bundle = build_scene(_small_dem(), coding)
    assert set(bundle.banks) == banks  # constant albedo: no albedo banks
    assert set(bundle.codings) == banks
    assert not bundle.attributes.mask[5:8, 5:9].any() and bundle.attributes.mask.sum() == 1988
    path = bundle.save(tmp_path / "s.scene")
    again = SceneBundle.load(path)
    for name in banks:
        np.testing.assert_array_equal(again.banks[name], bundle.banks[name])
        assert again.codings[name].to_json() == bundle.codings[name].to_json()
    for attr in ("normals", "albedo", "depth", "mask"):
        np.testing.assert_array_equal(
            getattr(again.attributes, attr), getattr(bundle.attributes, attr)
        )
    assert again.meta["format"] == FORMAT and again.meta["version"] == VERSION
    assert again.meta["orientation"] == coding
    assert again.orientation_kind is bundle.orientation_kind
    assert set(again.orientation_kind.banks) == banks - {"depth"}
    assert again.meta["geometry"]["cell"] == [30.0, 30.0]
    assert again.meta["provenance"]["source"] == "test"
    assert "built" in again.meta["provenance"] and "software" in again.meta["provenance"]
    # The nodata cells are marked sky in the depth bank.
    assert again.codings["depth"].sky_code == 255
    assert (again.banks["depth"][5:8, 5:9] == 255).all()


def test_perspective_bundle(tmp_path: Path) -> None:
    dem = synthetic_dem((48, 48), seed=2, cell=50.0)
    bundle = build_scene(dem, "linear3", view="perspective", size=(80, 60), fov=55.0)
    assert bundle.shape == (60, 80)
    g = bundle.meta["geometry"]
    assert g["view"] == "perspective" and g["camera"]["fov"] == 55.0
    assert 0 < bundle.attributes.mask.mean() < 1
    sky = ~bundle.attributes.mask
    assert (bundle.banks["depth"][sky] == 255).all()
    again = SceneBundle.load(bundle.save(tmp_path / "p.scene"))
    assert again.meta["geometry"]["camera"] == g["camera"]
    eye = build_scene(
        dem,
        "paper44",
        view="perspective",
        eye=(1200.0, -500.0, 2500.0),
        look=(0.0, -40.0),
        size=(40, 30),
    )
    assert eye.meta["geometry"]["camera"]["eye"] == [1200.0, -500.0, 2500.0]


def _rewrite_manifest(src: Path, dst: Path, change: dict | None, drop: str | None = None) -> None:
    with np.load(src) as data:
        arrays = {k: data[k] for k in data.files}
    manifest = json.loads(bytes(arrays["manifest"]).decode())
    if change:
        manifest.update(change)
    if drop:
        manifest.pop(drop)
    arrays["manifest"] = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
    np.savez_compressed(dst, **arrays)


def test_load_rejects_bad_files(tmp_path: Path) -> None:
    path = build_scene(_small_dem(), "paper44").save(tmp_path / "ok.scene")
    bad = tmp_path / "bad.npz"
    _rewrite_manifest(path, bad, {"version": 2})
    with pytest.raises(SceneError, match="version 2 not supported"):
        SceneBundle.load(bad)
    _rewrite_manifest(path, bad, None, drop="version")
    with pytest.raises(SceneError, match="no version"):
        SceneBundle.load(bad)
    _rewrite_manifest(path, bad, {"format": "something-else"})
    with pytest.raises(SceneError, match="manifest"):
        SceneBundle.load(bad)
    _rewrite_manifest(path, bad, {"banks": ["orient", "depth", "albedo_r"]})
    with pytest.raises(SceneError, match="albedo_r"):
        SceneBundle.load(bad)
    _rewrite_manifest(path, bad, {"size": [10, 10]})
    with pytest.raises(SceneError, match="expected"):
        SceneBundle.load(bad)
    raw = path.read_bytes()
    trunc = tmp_path / "trunc.scene"
    trunc.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(SceneError, match="truncated"):
        SceneBundle.load(trunc)
    plain = tmp_path / "plain.npz"
    np.savez(plain, x=np.zeros(3))
    with pytest.raises(SceneError, match="no manifest"):
        SceneBundle.load(plain)
    with pytest.raises(SceneError, match="no such file"):
        SceneBundle.load(tmp_path / "missing.scene")
    # A corrupted member (bytes flipped inside the archive) is a SceneError too.
    flipped = bytearray(raw)
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("bank_orient.npy")
    pos = info.header_offset + 30 + len(info.filename) + 40
    flipped[pos : pos + 64] = bytes(64)
    corrupt = tmp_path / "corrupt.scene"
    corrupt.write_bytes(bytes(flipped))
    with pytest.raises(SceneError):
        SceneBundle.load(corrupt)


def test_load_scene_builds_and_caches_samples(tmp_path: Path) -> None:
    a = load_scene("sample:jacksboro", coding="pair88")
    b = load_scene("sample:jacksboro", coding="pair88")
    assert a is b
    assert a.shape == (344, 403)
    assert a.meta["provenance"]["sample"] == "jacksboro"
    assert not a.banks["n_hi"].flags.writeable
    c = load_scene("sample:jacksboro", coding="paper44")
    # (another test may have given the shared sample its horizon banks: add_horizon)
    assert c is not a and {b for b in c.banks if not b.startswith(("horizon_", "skyview"))} == {
        "orient",
        "depth",
    }
    path = c.save(tmp_path / "j.scene")
    d = load_scene(str(path))
    np.testing.assert_array_equal(d.banks["orient"], c.banks["orient"])


def test_bad_arguments() -> None:
    with pytest.raises(SceneError, match="view"):
        build_scene(_small_dem(), "paper44", view="sideways")
    with pytest.raises(SceneError, match="albedo"):
        build_scene(_small_dem(), "paper44", albedo="painted")
    with pytest.raises(SceneError, match="photo"):
        build_scene(_small_dem(), "paper44", albedo="photo")
    with pytest.raises(SceneError, match="camera"):
        build_scene(_small_dem(), "paper44", view="perspective", fov=0.0)


def test_photo_albedo_banks_from_the_sample_photo() -> None:
    start = time.perf_counter()
    bundle = build_scene("sample:jacksboro", "paper44", photo="sample")
    check_timings(
        bundle,
        time.perf_counter() - start,
        [
            "read_dem",
            "orientation",
            "photo_albedo",
            "view",
            "coding_fit",
            "coding_encode",
            "albedo_banks",
            "depth_coding",
            "manifest",
        ],
    )
    assert {"albedo_r", "albedo_g", "albedo_b"} <= set(bundle.banks)
    assert bundle.meta["albedo"]["mode"] == "photo"
    assert bundle.meta["provenance"]["photo"] == "sample:jacksboro"
    for k, ch in enumerate("rgb"):
        values = bundle.codings[f"albedo_{ch}"].values()
        decoded = values[bundle.banks[f"albedo_{ch}"]]
        np.testing.assert_allclose(decoded, bundle.attributes.albedo[..., k], atol=0.5 / 255)
    truth = sample_photo("jacksboro").truth_albedo
    err = np.abs(bundle.attributes.albedo - truth)
    assert np.median(err) < 0.1  # the deshaded albedo resembles the truth
