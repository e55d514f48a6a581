"""Horizon banks: the sweep against brute force and closed forms, their codings, the bundle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.errors import SceneError
from station.physics.shadows import R_EFF, horizon_reference, sky_view_from_horizons
from station.scene.bundle import SceneBundle, build_scene
from station.scene.codings import coding_from_json
from station.scene.horizon import (
    FLOOR_DEG,
    HorizonCoding,
    SkyViewCoding,
    horizon_angles,
    horizon_banks,
    sector_of,
)
from station.scene.orientation import horn_normals


def _plane(n: int, cx: float, cy: float, gx: float, gy: float) -> np.ndarray:
    rows, cols = np.mgrid[0:n, 0:n].astype(float)
    return gx * cols * cx + gy * (n - 1 - rows) * cy


@pytest.mark.parametrize("azimuth", [0.0, 37.0, 90.0, 135.0, 200.0, 300.0])
def test_on_a_plane_the_horizon_is_the_slope_towards_the_azimuth(azimuth):
    z = _plane(24, 40.0, 50.0, 0.3, 0.1)
    h = horizon_angles(z, 40.0, 50.0, [azimuth])[0]
    a = math.radians(azimuth)
    expect = math.degrees(math.atan(0.3 * math.sin(a) + 0.1 * math.cos(a)))
    inner = h[8:16, 8:16]
    # the curvature lowers the far points a little (metres: a few cells)
    np.testing.assert_allclose(inner, expect, atol=0.05)


def test_the_sweep_is_the_exact_maximum_along_grid_lines():
    rng = np.random.default_rng(3)
    z = rng.normal(0, 40, size=(20, 17)).cumsum(axis=0)
    h = horizon_angles(z, 30.0, 30.0, [0.0])[0]  # looking north: up the columns
    for i, j in [(5, 3), (12, 8), (19, 16)]:
        d = (i - np.arange(i)) * 30.0
        best = np.max((z[:i, j] - z[i, j]) / d - d / (2 * R_EFF))
        assert h[i, j] == pytest.approx(math.degrees(math.atan(best)), abs=1e-4)
    assert (h[0] == -90.0).all()  # nothing north of the first row


def test_the_far_field_never_raises_the_exact_horizon_and_rarely_lowers_it():
    # beyond the exactly marched near rows the far field's points are real terrain points
    # (pooled maxima with their rows), so along a column the horizon is never above the
    # exact maximum, and it misses it rarely and by little
    rng = np.random.default_rng(7)
    z = rng.normal(0, 25, size=(300, 12)).cumsum(axis=0)
    h = horizon_angles(z, 30.0, 30.0, [0.0])[0].astype(np.float64)
    exact = np.full(z.shape, -90.0)
    for i in range(1, z.shape[0]):
        d = (i - np.arange(i))[:, None] * 30.0
        best = np.max((z[:i] - z[i]) / d - d / (2 * R_EFF), axis=0)
        exact[i] = np.degrees(np.arctan(best))
    assert (h <= exact + 1e-3).all()
    miss = exact - h
    assert np.median(miss) < 1e-3 and np.mean(miss > 0.5) < 0.02


def test_a_bump_casts_the_horizon_the_reference_marches():
    r, c = np.mgrid[0:48, 0:48].astype(float)
    z = 300.0 * np.exp(-((r - 14) ** 2 + (c - 32) ** 2) / 30.0)
    for az in (45.0, 20.0):
        h = horizon_angles(z, 50.0, 50.0, [az])[0]
        ref = horizon_reference(z, 50.0, 50.0, az, step_cells=0.1)
        seen = ref > 1.0
        assert np.median(np.abs(h - ref)[seen]) < 0.3


def test_sky_view_of_flat_ground_is_one_and_of_a_slope_half_plus_half_cos():
    n = 30
    flat = np.zeros((n, n))
    az = np.arange(16) * 22.5
    hz = horizon_angles(flat, 30.0, 30.0, az)
    up = np.zeros((n, n, 3))
    up[..., 2] = 1.0
    svf = sky_view_from_horizons(hz, az, up)
    assert svf[5:-5, 5:-5] == pytest.approx(1.0, abs=1e-3)
    # an infinite slope: only the plane itself hides the sky
    slope = math.radians(25.0)
    tilted = np.zeros((n, n, 3))
    tilted[..., 0], tilted[..., 2] = math.sin(slope), math.cos(slope)
    low = np.full((len(az), n, n), -90.0)
    v = sky_view_from_horizons(low, az, tilted)
    assert v[0, 0] == pytest.approx((1 + math.cos(slope)) / 2, abs=2e-3)


def test_codings_round_trip_and_sectors_wrap():
    hc = HorizonCoding(3, 32, -1.5, 30.0, 28.0)
    assert coding_from_json(hc.to_json()) == hc
    assert hc.values()[0] > -1.5 and hc.values()[-1] < 30.0
    sv = SkyViewCoding(0.7, 1.0, 32)
    assert coding_from_json(sv.to_json()) == sv
    assert sector_of(359.0, 32) == 0 and sector_of(5.0, 32) == 0 and sector_of(6.0, 32) == 1
    with pytest.raises(SceneError):
        coding_from_json({"type": "horizon", "sector": 40, "sectors": 32, "lo": 0, "hi": 1})


def test_banks_are_built_saved_and_loaded_with_their_quantisation(tmp_path):
    b = build_scene("synthetic:40x32:2", horizon=True)
    assert "horizon_00" in b.banks and "skyview" in b.banks
    assert b.attributes.elevation is not None
    path = b.save(tmp_path / "s.scene")
    c = SceneBundle.load(path)
    for name in ("horizon_05", "skyview"):
        np.testing.assert_array_equal(c.banks[name], b.banks[name])
        assert c.codings[name] == b.codings[name]
    np.testing.assert_array_equal(c.attributes.elevation, b.attributes.elevation)


def test_a_perspective_scene_gets_per_pixel_banks_and_keeps_its_dem(tmp_path):
    b = build_scene("synthetic:40x32:2", view="perspective", size=(32, 24), horizon=True)
    assert b.banks["horizon_00"].shape == (24, 32) and b.dem_elevation is not None
    assert b.meta["horizon"]["dem_shape"] == [32, 40]
    path = b.save(tmp_path / "p.scene")
    np.testing.assert_array_equal(SceneBundle.load(path).dem_elevation, b.dem_elevation)


def test_a_stored_dem_of_the_wrong_shape_is_refused(tmp_path):
    import json
    import zipfile

    b = build_scene("synthetic:40x32:2", view="perspective", size=(32, 24), horizon=True)
    path = b.save(tmp_path / "p.scene")
    bad = tmp_path / "bad.scene"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "manifest.npy":
                from io import BytesIO

                m = json.loads(np.load(BytesIO(data)).tobytes())
                m["horizon"]["dem_shape"] = [32, 41]
                out = BytesIO()
                np.save(out, np.frombuffer(json.dumps(m).encode(), np.uint8))
                data = out.getvalue()
            dst.writestr(item, data)
    with pytest.raises(SceneError, match="the DEM is float64"):
        SceneBundle.load(bad)


def test_horizon_banks_quantise_within_half_a_step():
    rng = np.random.default_rng(5)
    z = rng.normal(0, 20, size=(24, 24)).cumsum(0)
    hb = horizon_banks(z, 30.0, 30.0, horn_normals(z, 30.0, 30.0), sectors=8)
    hz = horizon_angles(z, 30.0, 30.0, [90.0])[0]
    coding = hb.codings["horizon_02"]
    assert isinstance(coding, HorizonCoding) and coding.azimuth == 90.0
    decoded = coding.values()[hb.banks["horizon_02"]]
    step = (coding.hi - coding.lo) / 256
    above = hz >= coding.lo
    assert np.abs(decoded - hz)[above].max() <= step / 2 + 1e-4


@settings(max_examples=25, deadline=None)
@given(
    st.integers(6, 40),
    st.integers(6, 40),
    st.floats(5.0, 120.0),
    st.floats(0.5, 2.0),
    st.sampled_from([4, 7, 12]),
    st.integers(0, 2**31),
)
def test_banks_code_the_angles_and_sum_the_sky_view_of_every_sector(h, w, cell, aspect, k, seed):
    # the banks are swept, coded and summed into the sky view sector by sector (no float
    # angles kept): the same codes and ranges as coding horizon_angles, and the sky view of
    # sky_view_from_horizons, for any grid, cell shape and terrain mask
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, rng.uniform(1.0, 80.0), size=(h, w)).cumsum(axis=int(seed % 2))
    cx, cy = cell, cell * aspect
    mask = rng.random((h, w)) > 0.3
    normals = horn_normals(z, cx, cy)
    hb = horizon_banks(z, cx, cy, normals, mask, sectors=k)
    az = np.arange(k) * (360.0 / k)
    angles = horizon_angles(z, cx, cy, az)
    terrain = mask if mask.any() else np.ones_like(mask)
    for s in range(k):
        coding = hb.codings[f"horizon_{s:02d}"]
        vals = angles[s][terrain]
        lo = float(max(vals.min(), np.float32(FLOOR_DEG)))
        hi = float(max(vals.max(), np.float32(FLOOR_DEG)))
        assert isinstance(coding, HorizonCoding) and coding.top == float(vals.max())
        assert (coding.lo, coding.hi) == pytest.approx((lo, hi), abs=1e-6)
        np.testing.assert_array_equal(hb.banks[f"horizon_{s:02d}"], coding.encode(angles[s]))
    expect = sky_view_from_horizons(angles, az, normals)
    np.testing.assert_allclose(hb.sky_view, expect, atol=1e-6)
