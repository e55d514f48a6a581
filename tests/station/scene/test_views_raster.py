"""The rasterised perspective view against exact ray casts: a cliff cast plane by plane, and
random rough terrain against a brute-force test of every pixel ray with every triangle.

The albedo fed in encodes the grid position ((column, row) scaled to 0..1), which bilinear
sampling reproduces exactly, so the albedo seen tells which point of the surface a pixel
sees, not only how far it is.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from station.scene.views import Camera, perspective_view, world_points

CELL_X, CELL_Y = 30.0, 20.0


def _position_albedo(h: int, w: int) -> np.ndarray:
    albedo = np.full((h, w, 3), 0.5)
    albedo[..., 0] = np.arange(w)[None, :] / (w - 1)
    albedo[..., 1] = np.arange(h)[:, None] / (h - 1)
    return albedo


def _view(z: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask, depth, seen (x, y) world position) of the perspective view of ``z``."""
    h, w = z.shape
    normals = np.zeros((h, w, 3))
    normals[..., 2] = 1.0
    attrs, _ = perspective_view(
        z, CELL_X, CELL_Y, normals, _position_albedo(h, w), np.zeros((h, w), bool), cam
    )
    x = attrs.albedo[..., 0] * (w - 1) * CELL_X
    y = (h - 1 - attrs.albedo[..., 1] * (h - 1)) * CELL_Y
    return attrs.mask, attrs.depth, np.stack([x, y], axis=-1)


def _cliff_cast(
    cam: Camera, h: int, w: int, k: int, top: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact cast onto a cliff: rows 0..k (north) at z = 0, rows k+1.. (south) at ``top``;
    between rows k and k+1 both triangles of a cell lie in one sloping plane.

    Returns (ray parameter t of the nearest hit or inf, hit points, distance of the hit
    from the border of its plane's piece: how robust it is)."""
    d = cam.rays()
    eye = np.asarray(cam.eye)
    y_k, y_k1 = (h - 1 - k) * CELL_Y, (h - 1 - k - 1) * CELL_Y
    x_max, y_max = (w - 1) * CELL_X, (h - 1) * CELL_Y
    slope = -top / CELL_Y  # dz/dy of the cliff face: from top at y_k1 down to 0 at y_k
    # Planes z = a y + b and the y range each covers.
    pieces = [(0.0, 0.0, y_k, y_max), (slope, top - slope * y_k1, y_k1, y_k), (0.0, top, 0, y_k1)]
    best_t = np.full(d.shape[:2], np.inf)
    best_margin = np.full(d.shape[:2], np.inf)
    for a, b, y0, y1 in pieces:
        den = d[..., 2] - a * d[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a * eye[1] + b - eye[2]) / den
        p = eye + t[..., None] * d
        margin = np.minimum.reduce([p[..., 0], x_max - p[..., 0], p[..., 1] - y0, y1 - p[..., 1]])
        ok = np.isfinite(t) & (t > 0) & (margin >= -1e-9)
        nearer = ok & (t < best_t)
        best_t[nearer] = t[nearer]
        best_margin[nearer] = margin[nearer]
    hit = eye + np.where(np.isfinite(best_t), best_t, 0.0)[..., None] * d
    return best_t, hit, best_margin


def test_a_cliff_matches_an_exact_ray_cast_plane_by_plane() -> None:
    h, w, k, top = 50, 40, 24, 400.0
    z = np.zeros((h, w))
    z[k + 1 :] = top  # the south half is a plateau; the north floor drops behind its edge
    cam = Camera(
        eye=(20 * CELL_X, -300.0, 2000.0), azimuth=5.0, pitch=-60.0, fov=55.0, width=80, height=60
    )
    mask, depth, seen = _view(z, cam)
    t, hit, margin = _cliff_cast(cam, h, w, k, top)
    lengths = np.linalg.norm(cam.rays(), axis=-1)
    terrain = np.isfinite(t)
    robust = terrain & (margin > 1e-6)
    assert robust.sum() > 1000 and (~terrain).sum() > 100
    assert mask[robust].all() and not mask[~terrain].any()
    np.testing.assert_allclose(depth[robust], (t * lengths)[robust], rtol=1e-9)
    np.testing.assert_allclose(seen[robust], hit[robust][:, :2], atol=1e-6)
    # The floor just north of the cliff is hidden: rays over the edge land well beyond it.
    y_foot = (h - 1 - k) * CELL_Y
    floor = robust & (hit[..., 2] < 1.0)
    assert floor.sum() > 50
    assert (seen[floor][:, 1] > y_foot + 5 * CELL_Y).all()


def _brute_force(z: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel ray against every triangle (Moller-Trumbore): (t or inf, hit, clear).

    A pixel is clear when no rounding can change its answer: a hit well inside its triangle
    and well ahead of the runner-up, or a ray missing every triangle by a margin."""
    h, w = z.shape
    p = world_points(z, CELL_X, CELL_Y) - np.asarray(cam.eye)
    a, b, c, dd = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    v0 = np.concatenate([a.reshape(-1, 3), dd.reshape(-1, 3)])
    v1 = np.concatenate([b.reshape(-1, 3), c.reshape(-1, 3)])
    v2 = np.concatenate([c.reshape(-1, 3), b.reshape(-1, 3)])
    e1, e2 = v1 - v0, v2 - v0
    d = cam.rays().reshape(-1, 1, 3)
    pvec = np.cross(d, e2)
    det = np.einsum("ptk,tk->pt", pvec, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        u = np.einsum("tk,ptk->pt", -v0, pvec) * inv
        q = np.cross(-v0, e1)
        v = np.einsum("pk,tk->pt", d[:, 0], q) * inv
        t = np.einsum("tk,tk->t", e2, q)[None, :] * inv
    margin = np.nan_to_num(np.minimum.reduce([u, v, 1 - u - v]), nan=-np.inf)
    ahead = np.isfinite(t) & (t > 0)
    t = np.where(ahead & (margin >= -1e-12), t, np.inf)
    rows = np.arange(t.shape[0])
    nearest = np.argmin(t, axis=1)
    best = t[rows, nearest]
    # A hit is clear inside its triangle and ahead of the runner-up; a miss clears every
    # triangle the ray's line meets ahead of the eye.
    runner_up = np.partition(t, 1, axis=1)[:, 1]
    with np.errstate(invalid="ignore"):  # inf - inf where nothing is hit
        clear_hit = (margin[rows, nearest] > 1e-7) & (runner_up - best > 1e-7 * best)
    clear_miss = np.where(ahead, margin, -np.inf).max(axis=1) < -1e-7
    clear = np.where(np.isfinite(best), clear_hit, clear_miss)
    hit = np.asarray(cam.eye) + np.where(np.isfinite(best), best, 0.0)[:, None] * d[:, 0]
    shape = (cam.height, cam.width)
    return best.reshape(shape), hit.reshape(shape + (3,)), clear.reshape(shape)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    relief=st.floats(10.0, 400.0),
    azimuth=st.floats(-40.0, 40.0),
    pitch=st.floats(-60.0, -5.0),
    eye_z=st.floats(50.0, 800.0),
)
def test_rough_terrain_matches_a_brute_force_ray_cast(
    seed: int, relief: float, azimuth: float, pitch: float, eye_z: float
) -> None:
    rng = np.random.default_rng(seed)
    h, w = 9, 8
    z = rng.uniform(0.0, relief, (h, w))
    cam = Camera(
        eye=(3.5 * CELL_X, -40.0, eye_z),
        azimuth=azimuth,
        pitch=pitch,
        fov=70.0,
        width=28,
        height=21,
    )
    mask, depth, seen = _view(z, cam)
    t, hit, robust = _brute_force(z, cam)
    lengths = np.linalg.norm(cam.rays(), axis=-1)
    terrain = np.isfinite(t)
    # Every pixel whose ray clearly hits (or clearly misses) the surface agrees.
    assert (mask == terrain)[robust].all()
    assert robust.mean() > 0.95
    sure = terrain & robust
    np.testing.assert_allclose(depth[sure], (t * lengths)[sure], rtol=1e-9)
    np.testing.assert_allclose(seen[sure], hit[sure][:, :2], atol=1e-6)
