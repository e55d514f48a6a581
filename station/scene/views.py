"""Views of the terrain: the plan view (the DEM raster itself) and a perspective view.

World frame: x east from the centre of column 0, y north from the centre of the last
(southernmost) row, z the elevation, all in metres. Cell (row r, column c) is the point
``(c cell_x, (H - 1 - r) cell_y, z[r, c])``.

The perspective view is rendered with a depth buffer: every DEM cell is split into two
triangles, every triangle is clipped to the near plane and projected to find the picture
pixels it may cover, and each (triangle, pixel) candidate is intersected exactly with the
pixel's ray (Moller-Trumbore). The nearest intersection per pixel wins, so occlusion is
exact for the triangulated surface, and a plane gives the analytic depth. Work is done in
batches of a few million candidates, all vectorised.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from station.scene.attributes import SceneAttributes
from station.scene.grid import MAX_CELLS

__all__ = [
    "Camera",
    "default_camera",
    "default_observer",
    "plan_view",
    "perspective_view",
    "world_points",
]

_NEAR = 1e-2  # metres: the near clipping plane
_BATCH = 1 << 22  # (triangle, pixel) candidates per batch
_EPS = 1e-9  # barycentric tolerance, so a pixel on a shared edge is never missed


def world_points(elevation: np.ndarray, cell_x: float, cell_y: float) -> np.ndarray:
    """(H, W, 3) world coordinates of the cell centres."""
    h, w = elevation.shape
    p = np.empty((h, w, 3))
    p[..., 0] = np.arange(w)[None, :] * cell_x
    p[..., 1] = (h - 1 - np.arange(h))[:, None] * cell_y
    p[..., 2] = elevation
    return p


def default_observer(elevation: np.ndarray, cell_x: float, cell_y: float) -> tuple[float, ...]:
    """Overhead of the centre, 3x the relief above the highest point (plan view)."""
    h, w = elevation.shape
    relief = float(elevation.max() - elevation.min())
    above = 3.0 * relief if relief > 0 else max(w * cell_x, h * cell_y)
    return (0.5 * (w - 1) * cell_x, 0.5 * (h - 1) * cell_y, float(elevation.max()) + above)


def plan_view(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    normals: np.ndarray,
    albedo: np.ndarray,
    nodata: np.ndarray,
    observer: tuple[float, float, float] | None = None,
) -> tuple[SceneAttributes, dict[str, Any]]:
    """The plan view: picture = grid (row 0 north), depth = distance to the observer.

    ``observer`` is a world point (default :func:`default_observer`); an off-centre one gives
    an oblique viewing geometry for the haze while the picture stays the map.
    """
    obs = default_observer(elevation, cell_x, cell_y) if observer is None else observer
    h, w = elevation.shape
    dx2 = (np.arange(w) * cell_x - obs[0]) ** 2
    dy2 = ((h - 1 - np.arange(h)) * cell_y - obs[1]) ** 2
    depth = elevation - obs[2]
    depth *= depth
    depth += dx2[None, :]
    depth += dy2[:, None]
    np.sqrt(depth, out=depth)
    attrs = SceneAttributes(normals=normals, albedo=albedo, depth=depth, mask=~nodata)
    geometry = {
        "view": "plan",
        "observer": [float(v) for v in obs],
        "size": [int(elevation.shape[1]), int(elevation.shape[0])],
    }
    return attrs, geometry


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye in world metres, look azimuth (clockwise from north) and pitch
    (degrees, negative looking down), horizontal field of view, picture size."""

    eye: tuple[float, float, float]
    azimuth: float = 0.0
    pitch: float = -20.0
    fov: float = 60.0
    width: int = 512
    height: int = 384

    def __post_init__(self) -> None:
        if not (0.0 < self.fov < 179.0):
            raise ValueError(f"field of view must be in (0, 179) degrees, got {self.fov}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"picture size must be positive, got {self.width}x{self.height}")
        if self.width * self.height > MAX_CELLS:
            raise ValueError(
                f"picture size {self.width}x{self.height} exceeds the limit of {MAX_CELLS} pixels"
            )
        if not all(math.isfinite(float(v)) for v in (*self.eye, self.azimuth)):
            raise ValueError(f"eye {self.eye} and azimuth {self.azimuth} must be finite")
        if not -90.0 < self.pitch < 90.0:
            raise ValueError(f"pitch must be in (-90, 90) degrees, got {self.pitch}")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors in the world frame."""
        az, pt = math.radians(self.azimuth), math.radians(self.pitch)
        fwd = np.array([math.sin(az) * math.cos(pt), math.cos(az) * math.cos(pt), math.sin(pt)])
        right = np.array([math.cos(az), -math.sin(az), 0.0])
        up = np.cross(right, fwd)
        return fwd, right, up

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.width / math.tan(math.radians(self.fov) / 2)

    def rays(self) -> np.ndarray:
        """(H, W, 3) ray directions through the pixel centres (forward component 1)."""
        fwd, right, up = self.basis()
        f = self.focal
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / f
        v = (0.5 * self.height - (np.arange(self.height) + 0.5)) / f
        rays: np.ndarray = fwd + u[None, :, None] * right + v[:, None, None] * up
        return rays

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["eye"] = [float(x) for x in self.eye]
        return d


def default_camera(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    width: int = 512,
    height: int = 384,
    fov: float = 60.0,
) -> Camera:
    """An oblique aerial view: from south of the scene, looking north at its centre.

    The eye is 0.45 scene depths south of the southern edge, about 28 degrees above the
    centre (and above the highest point), so the whole scene fits a 60-degree view.
    """
    h, w = elevation.shape
    ext_x, ext_y = (w - 1) * cell_x, (h - 1) * cell_y
    target_z = float(np.mean(elevation))
    dist = 0.95 * ext_y
    eye_z = max(target_z + 0.53 * ext_y, float(elevation.max()) + 0.1 * ext_y)
    eye = (0.5 * ext_x, -0.45 * ext_y, eye_z)
    pitch = -math.degrees(math.atan2(eye_z - target_z, dist))
    return Camera(eye=eye, azimuth=0.0, pitch=pitch, fov=fov, width=width, height=height)


def _triangles(h: int, w: int, rows: slice) -> tuple[np.ndarray, np.ndarray]:
    """Vertex indices (T, 3) of the two triangles of each cell in ``rows``, and cell (r, c, k)."""
    r = np.arange(rows.start, rows.stop)[:, None]
    c = np.arange(w - 1)[None, :]
    i00 = (r * w + c).ravel()
    i01, i10, i11 = i00 + 1, i00 + w, i00 + w + 1
    tri = np.concatenate([np.stack([i00, i01, i10], 1), np.stack([i11, i10, i01], 1)])
    rr, cc = np.broadcast_arrays(r, c)
    n = rr.size
    cell = np.concatenate(
        [
            np.stack([rr.ravel(), cc.ravel(), np.zeros(n, np.intp)], 1),
            np.stack([rr.ravel(), cc.ravel(), np.ones(n, np.intp)], 1),
        ]
    )
    return tri, cell


def _bboxes(cam: np.ndarray, camera: Camera) -> tuple[np.ndarray, ...]:
    """Pixel bounding boxes (c0, c1, r0, r1) of triangles given camera coords (T, 3, 3)."""
    f = camera.focal
    cx, cy = 0.5 * camera.width - 0.5, 0.5 * camera.height - 0.5
    z = cam[..., 2]
    front = z > _NEAR
    # Clip to the near plane: the points where edges cross it join the front vertices.
    pts = [cam[:, i] for i in range(3)]
    ok = [front[:, i] for i in range(3)]
    for a, b in ((0, 1), (1, 2), (2, 0)):
        za, zb = z[:, a], z[:, b]
        cross = front[:, a] != front[:, b]
        t = np.where(cross, (_NEAR - za) / np.where(cross, zb - za, 1.0), 0.0)
        pts.append(cam[:, a] + t[:, None] * (cam[:, b] - cam[:, a]))
        ok.append(cross)
    p = np.stack(pts, 1)  # (T, 6, 3)
    m = np.stack(ok, 1)
    zz = np.where(m, np.maximum(p[..., 2], _NEAR), 1.0)
    u = cx + f * p[..., 0] / zz
    v = cy - f * p[..., 1] / zz
    big = 1e12
    c0, r0, nw, nh = _pixel_box(
        np.where(m, u, big).min(1),
        np.where(m, u, -big).max(1),
        np.where(m, v, big).min(1),
        np.where(m, v, -big).max(1),
        camera,
    )
    nw[~front.any(1)] = 0
    return c0, r0, nw, nh


def _pixel_box(
    umin: np.ndarray, umax: np.ndarray, vmin: np.ndarray, vmax: np.ndarray, camera: Camera
) -> tuple[np.ndarray, ...]:
    """(first column, first row, columns, rows) of the pixel centres inside a projected box."""
    c0 = np.clip(np.ceil(umin - 1e-7), 0, camera.width - 1).astype(np.intp)
    r0 = np.clip(np.ceil(vmin - 1e-7), 0, camera.height - 1).astype(np.intp)
    c1 = np.clip(np.floor(umax + 1e-7), -1, camera.width - 1).astype(np.intp)
    r1 = np.clip(np.floor(vmax + 1e-7), -1, camera.height - 1).astype(np.intp)
    return c0, r0, np.maximum(c1 - c0 + 1, 0), np.maximum(r1 - r0 + 1, 0)


def _render(points: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z-buffer render of the triangulated grid: per pixel (depth, grid row, grid column)."""
    h, w = points.shape[:2]
    fwd, right, up = camera.basis()
    eye = np.asarray(camera.eye, dtype=np.float64)
    rel = points.reshape(-1, 3) - eye
    cam = np.stack([rel @ right, rel @ up, rel @ fwd], axis=-1)
    rays = camera.rays().reshape(-1, 3)
    npix = camera.width * camera.height
    zbuf = np.full(npix, np.inf)
    rowbuf = np.zeros(npix)
    colbuf = np.zeros(npix)
    # Vertices in front of the near plane are projected once; only the triangles that cross
    # the plane need clipping (_bboxes).
    f = camera.focal
    front = cam[:, 2] > _NEAR
    zsafe = np.where(front, cam[:, 2], 1.0)
    u_all = (0.5 * camera.width - 0.5) + f * cam[:, 0] / zsafe
    v_all = (0.5 * camera.height - 0.5) - f * cam[:, 1] / zsafe
    rows_per_chunk = max(1, (1 << 19) // max(w - 1, 1))
    for r_start in range(0, h - 1, rows_per_chunk):
        tri, cell = _triangles(h, w, slice(r_start, min(r_start + rows_per_chunk, h - 1)))
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        n_front = front[a].astype(np.int8) + front[b] + front[c]
        # Reductions over a length-3 axis are slow in NumPy: take them pairwise.
        ua, ub, uc = u_all[a], u_all[b], u_all[c]
        va, vb, vc = v_all[a], v_all[b], v_all[c]
        c0, r0, nw, nh = _pixel_box(
            np.minimum(np.minimum(ua, ub), uc),
            np.maximum(np.maximum(ua, ub), uc),
            np.minimum(np.minimum(va, vb), vc),
            np.maximum(np.maximum(va, vb), vc),
            camera,
        )
        nw[n_front == 0] = 0
        crossing = np.flatnonzero((n_front > 0) & (n_front < 3))
        if crossing.size:
            c0[crossing], r0[crossing], nw[crossing], nh[crossing] = _bboxes(
                cam[tri[crossing]], camera
            )
        counts = nw * nh
        keep = np.flatnonzero(counts)
        if keep.size == 0:
            continue
        csum = np.cumsum(counts[keep])
        start = 0
        while start < keep.size:
            base = csum[start - 1] if start else 0
            stop = max(int(np.searchsorted(csum, base + _BATCH, side="right")), start + 1)
            sel = keep[start:stop]
            _batch(
                sel, tri, cell, c0, r0, nw, counts, rel, rays, camera.width, zbuf, rowbuf, colbuf
            )
            start = stop
    return zbuf, rowbuf, colbuf


def _batch(
    sel: np.ndarray,
    tri: np.ndarray,
    cell: np.ndarray,
    c0: np.ndarray,
    r0: np.ndarray,
    nw: np.ndarray,
    counts: np.ndarray,
    rel: np.ndarray,
    rays: np.ndarray,
    width: int,
    zbuf: np.ndarray,
    rowbuf: np.ndarray,
    colbuf: np.ndarray,
) -> None:
    """Intersect every (triangle, pixel) candidate of the triangles ``sel``; update buffers."""
    cnt = counts[sel]
    t_idx = np.repeat(sel, cnt)
    offs = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ww = nw[t_idx]
    pix = (r0[t_idx] + offs // ww) * width + (c0[t_idx] + offs % ww)
    v0 = rel[tri[t_idx, 0]]
    e1 = rel[tri[t_idx, 1]] - v0
    e2 = rel[tri[t_idx, 2]] - v0
    d = rays[pix]
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    good = np.abs(det) > 1e-18
    inv = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)
    tvec = -v0
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("ij,ij->i", d, qvec) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = good & (u >= -_EPS) & (v >= -_EPS) & (u + v <= 1 + _EPS) & (t > 0)
    if not hit.any():
        return
    pix, t, u, v, t_idx = pix[hit], t[hit], u[hit], v[hit], t_idx[hit]
    depth = t * np.linalg.norm(rays[pix], axis=1)
    order = np.lexsort((depth, pix))
    ps = pix[order]
    first = np.ones(ps.size, dtype=bool)
    first[1:] = ps[1:] != ps[:-1]
    win = order[first]
    p = pix[win]
    better = depth[win] < zbuf[p]
    win, p = win[better], p[better]
    zbuf[p] = depth[win]
    r, c, k = cell[t_idx[win], 0], cell[t_idx[win], 1], cell[t_idx[win], 2]
    uu, vv = np.clip(u[win], 0, 1), np.clip(v[win], 0, 1)
    # Triangle 0: (r,c) (r,c+1) (r+1,c); triangle 1: (r+1,c+1) (r+1,c) (r,c+1).
    rowbuf[p] = np.where(k == 0, r + vv, r + 1 - vv)
    colbuf[p] = np.where(k == 0, c + uu, c + 1 - uu)


def _sample(grid: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Bilinear samples of a (H, W[, C]) grid at fractional (rows, cols)."""
    coords = np.stack([rows, cols])
    if grid.ndim == 2:
        values: np.ndarray = ndimage.map_coordinates(grid, coords, order=1, mode="nearest")
        return values
    return np.stack(
        [
            ndimage.map_coordinates(grid[..., k], coords, order=1, mode="nearest")
            for k in range(grid.shape[-1])
        ],
        axis=-1,
    )


def perspective_view(
    elevation: np.ndarray,
    cell_x: float,
    cell_y: float,
    normals: np.ndarray,
    albedo: np.ndarray,
    nodata: np.ndarray,
    camera: Camera | None = None,
) -> tuple[SceneAttributes, dict[str, Any]]:
    """Render the image-space attributes seen by ``camera`` (default :func:`default_camera`).

    Normals and albedo are sampled bilinearly from the DEM grid at the visible point; depth is
    the Euclidean eye-to-point distance in metres; pixels whose ray meets no terrain are sky
    (``mask`` False, normal up, albedo 0, depth the farthest terrain depth), as are pixels
    whose nearest DEM cell is nodata.
    """
    cam = default_camera(elevation, cell_x, cell_y) if camera is None else camera
    pts = world_points(elevation, cell_x, cell_y)
    zbuf, rowf, colf = _render(pts, cam)
    hw = (cam.height, cam.width)
    mask = np.isfinite(zbuf)
    idx = np.flatnonzero(mask)
    out_n = np.zeros(hw + (3,))
    out_n[..., 2] = 1.0
    out_a = np.zeros(hw + (3,))
    depth = np.zeros(hw)
    if idx.size:
        r, c = rowf[idx], colf[idx]
        n = _sample(normals, r, c)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        out_n.reshape(-1, 3)[idx] = n
        # bilinear weights sum to 1 only up to rounding: keep the albedo inside 0..1
        out_a.reshape(-1, 3)[idx] = np.clip(_sample(albedo, r, c), 0.0, 1.0)
        depth.reshape(-1)[idx] = zbuf[idx]
        near_cell = np.rint(r).astype(np.intp), np.rint(c).astype(np.intp)
        holes = nodata[near_cell]
        mask.reshape(-1)[idx[holes]] = False
        depth[~np.isfinite(zbuf).reshape(hw)] = float(zbuf[idx].max())
    else:
        depth[:] = 1.0
    mask = mask.reshape(hw)
    attrs = SceneAttributes(normals=out_n, albedo=out_a, depth=depth, mask=mask)
    geometry = {
        "view": "perspective",
        "camera": cam.to_json(),
        "size": [cam.width, cam.height],
        "sky_fraction": float(1.0 - mask.mean()),
    }
    return attrs, geometry
