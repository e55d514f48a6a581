"""Plan and perspective views: analytic depth on a tilted plane, occlusion behind a ridge."""

from __future__ import annotations

import math

import numpy as np
import pytest

from station.scene.orientation import horn_normals
from station.scene.views import Camera, default_camera, perspective_view, plan_view, world_points

CELL_X, CELL_Y = 30.0, 20.0


def _plane(a: float, b: float, c: float, h: int = 60, w: int = 80) -> np.ndarray:
    x = np.arange(w)[None, :] * CELL_X
    y = (h - 1 - np.arange(h))[:, None] * CELL_Y
    return a * x + b * y + c + 0.0 * x * y


def _inputs(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = horn_normals(z, CELL_X, CELL_Y)
    albedo = np.ones(z.shape + (3,)) * 0.5
    return n, albedo, np.zeros(z.shape, bool)


def test_plan_view_depth_of_a_tilted_plane_is_exact() -> None:
    z = _plane(0.1, -0.05, 500.0)
    n, albedo, nodata = _inputs(z)
    obs = (700.0, 300.0, 3000.0)
    attrs, geo = plan_view(z, CELL_X, CELL_Y, n, albedo, nodata, observer=obs)
    pts = world_points(z, CELL_X, CELL_Y)
    expected = np.linalg.norm(pts - np.array(obs), axis=-1)
    np.testing.assert_allclose(attrs.depth, expected, rtol=1e-12)
    assert attrs.mask.all() and geo["view"] == "plan"
    # Row 0 is north: the northern row is at the largest y.
    assert pts[0, 0, 1] > pts[-1, 0, 1]


def test_plan_view_default_observer_is_above_the_centre() -> None:
    z = _plane(0.0, 0.0, 100.0)
    z[10, 10] = 400.0
    n, albedo, nodata = _inputs(z)
    attrs, geo = plan_view(z, CELL_X, CELL_Y, n, albedo, nodata)
    ox, oy, oz = geo["observer"]
    assert oz == pytest.approx(400.0 + 3 * 300.0)
    assert ox == pytest.approx(79 * CELL_X / 2) and oy == pytest.approx(59 * CELL_Y / 2)


def _ray_plane_depth(camera: Camera, a: float, b: float, c: float) -> np.ndarray:
    """Analytic distance from the eye along each pixel ray to z = a x + b y + c."""
    d = camera.rays()
    ex, ey, ez = camera.eye
    num = c + a * ex + b * ey - ez
    den = d[..., 2] - a * d[..., 0] - b * d[..., 1]
    t = num / den
    return t * np.linalg.norm(d, axis=-1), np.asarray(camera.eye) + t[..., None] * d


def test_perspective_depth_of_a_tilted_plane_matches_ray_plane_intersection() -> None:
    a, b, c = 0.08, 0.03, 200.0
    z = _plane(a, b, c)
    n, albedo, nodata = _inputs(z)
    cam = Camera(
        eye=(1200.0, -900.0, 1500.0), azimuth=10.0, pitch=-35.0, fov=50.0, width=96, height=72
    )
    attrs, geo = perspective_view(z, CELL_X, CELL_Y, n, albedo, nodata, cam)
    depth, hit = _ray_plane_depth(cam, a, b, c)
    w_ext, h_ext = 79 * CELL_X, 59 * CELL_Y
    margin = 1e-6
    inside = (
        (hit[..., 0] > margin)
        & (hit[..., 0] < w_ext - margin)
        & (hit[..., 1] > margin)
        & (hit[..., 1] < h_ext - margin)
        & (depth > 0)
    )
    assert inside.sum() > 1000
    assert (attrs.mask == inside).mean() > 0.99  # only pixels on the border may differ
    assert attrs.mask[inside].all()
    np.testing.assert_allclose(attrs.depth[inside], depth[inside], rtol=1e-9)
    expected_n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1)
    np.testing.assert_allclose(
        attrs.normals[attrs.mask],
        np.broadcast_to(expected_n, (int(attrs.mask.sum()), 3)),
        atol=1e-9,
    )
    np.testing.assert_allclose(attrs.albedo[attrs.mask], 0.5)
    sky = ~attrs.mask
    assert sky.any() and np.isfinite(attrs.depth).all()
    assert geo["camera"]["width"] == 96


def test_ridge_hides_the_valley_behind_it() -> None:
    h, w = 60, 40
    z = np.zeros((h, w))
    ridge_rows = slice(28, 31)  # a wall 300 m high, running east-west
    z[ridge_rows] = 300.0
    n, albedo, nodata = _inputs(z)
    # Eye south of the scene, low, looking north.
    cam = Camera(
        eye=(20 * CELL_X, -400.0, 120.0), azimuth=0.0, pitch=-5.0, fov=40.0, width=64, height=96
    )
    attrs, _ = perspective_view(z, CELL_X, CELL_Y, n, albedo, nodata, cam)
    d = cam.rays()
    eye = np.asarray(cam.eye)
    t_floor = -eye[2] / d[..., 2]  # ray parameter where it meets the valley floor z = 0
    hit_floor = eye + np.where(d[..., 2:3] < 0, t_floor[..., None], np.nan) * d
    y_south_foot = (h - 1 - 31) * CELL_Y  # southern foot of the ridge (row 31 is z = 0)
    y_north_foot = (h - 1 - 27) * CELL_Y
    # Rays whose floor point lies north of the ridge but that pass below the crest at the
    # ridge: the valley behind is occluded.
    t_crest = (y_south_foot + CELL_Y - eye[1]) / d[..., 1]
    z_at_ridge = eye[2] + t_crest * d[..., 2]
    behind = (
        (hit_floor[..., 1] > y_north_foot + 5 * CELL_Y)
        & (z_at_ridge < 250.0)
        & (np.abs(hit_floor[..., 0] - 20 * CELL_X) < 10 * CELL_X)
    )
    assert behind.sum() > 20
    assert attrs.mask[behind].all()
    valley_depth = t_floor * np.linalg.norm(d, axis=-1)
    ridge_far = (y_north_foot - eye[1]) / d[..., 1] * np.linalg.norm(d, axis=-1)
    assert (attrs.depth[behind] < valley_depth[behind] - 100.0).all()
    assert (attrs.depth[behind] <= ridge_far[behind] + 1e-6).all()
    # And the visible floor in front of the ridge has the floor's depth.
    front = (
        (hit_floor[..., 1] > 0)
        & (hit_floor[..., 1] < y_south_foot - 2 * CELL_Y)
        & (np.abs(hit_floor[..., 0] - 20 * CELL_X) < 10 * CELL_X)
    )
    assert front.sum() > 20
    np.testing.assert_allclose(attrs.depth[front], valley_depth[front], rtol=1e-9)


def test_default_camera_sees_the_scene() -> None:
    from station.scene.dem import load_dem

    dem = load_dem("sample:jacksboro")
    z = dem.elevation[::4, ::4]
    cx, cy = dem.cell_x * 4, dem.cell_y * 4
    cam = default_camera(z, cx, cy, width=128, height=96)
    n = horn_normals(z, cx, cy)
    attrs, geo = perspective_view(
        z, cx, cy, n, np.ones(z.shape + (3,)), np.zeros(z.shape, bool), cam
    )
    assert 0.3 < attrs.mask.mean() < 0.95
    assert (attrs.depth[attrs.mask] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(attrs.normals, axis=-1), 1.0)


def test_nodata_cells_are_not_terrain_in_the_perspective_view() -> None:
    z = _plane(0.0, 0.0, 0.0)
    n, albedo, nodata = _inputs(z)
    nodata[20:40, 30:50] = True
    cam = Camera(
        eye=(40 * CELL_X, 30 * CELL_Y, 3000.0),
        azimuth=0.0,
        pitch=-89.0,
        fov=40.0,
        width=64,
        height=64,
    )
    attrs, _ = perspective_view(z, CELL_X, CELL_Y, n, albedo, nodata, cam)
    assert not attrs.mask[28:36, 28:36].any()
    assert attrs.mask.sum() > 1000


def test_camera_validation() -> None:
    with pytest.raises(ValueError):
        Camera(eye=(0, 0, 0), fov=0.0)
    with pytest.raises(ValueError):
        Camera(eye=(0, 0, 0), pitch=90.0)


def test_a_perspective_bundle_loads_back(tmp_path):
    """Bilinear sampling may overshoot 1 by rounding; the bundle the build writes must pass
    its own checks on load (a synthetic DEM once gave albedo 1.0000000000000002)."""
    from station.scene.bundle import SceneBundle, build_scene

    out = tmp_path / "p.scene"
    built = build_scene("synthetic:40x30:1", coding="linear3", view="perspective", out=out)
    loaded = SceneBundle.load(out)
    albedo = np.asarray(loaded.attributes.albedo)
    assert albedo.min() >= 0.0 and albedo.max() <= 1.0
    assert np.array_equal(np.asarray(built.attributes.mask), np.asarray(loaded.attributes.mask))
