"""Views of the terrain: the plan view (the DEM raster itself) and a perspective view.

World frame: x east from the centre of column 0, y north from the centre of the last
(southernmost) row, z the elevation, all in metres. Cell (row r, column c) is the point
``(c cell_x, (H - 1 - r) cell_y, z[r, c])``.

The perspective view is rasterised with a depth buffer. Every DEM cell is split into two
triangles. A cheap, conservative cull first drops every cell whose projected box holds no
pixel centre (most of them when the DEM is finer than the picture), a chunk of rows at a
time; the triangles of the cells left are clipped to the near plane and boxed, and each
(triangle, pixel) candidate is intersected exactly with the pixel's ray (Moller-Trumbore,
with the per-triangle parts of the test computed once a triangle). The nearest
intersection per pixel wins (``np.minimum.at`` on the depth buffer), so occlusion is exact
for the triangulated surface and a plane gives the analytic depth. No step loops over
triangles in Python; memory stays a few chunks, not copies of the grid.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from station.scene.attributes import SceneAttributes
from station.scene.grid import MAX_CELLS

__all__ = [
    "Camera",
    "default_camera",
    "default_observer",
    "plan_view",
    "perspective_view",
    "dem_positions",
    "world_points",
]

_NEAR = 1e-2  # metres: the near clipping plane
_CULL_CELLS = 1 << 15  # DEM cells per culling chunk (its arrays stay in the caches)
_TRI_CELLS = 1 << 12  # candidate cells boxed at a time
_BATCH = 1 << 16  # (triangle, pixel) candidates per intersection batch
_EPS = 1e-9  # barycentric tolerance, so a pixel on a shared edge is never missed
_BOX_SLACK = 1e-7  # pixels: a centre this close outside a triangle's box is a candidate
_CULL_SLACK = 1e-6  # pixels: a cell's box is wider than its triangles' (rounding aside)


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
    depth = np.empty((h, w))
    step = max(1, (1 << 16) // w)  # row blocks: each stays in the cache for its five passes
    for r0 in range(0, h, step):
        d = depth[r0 : r0 + step]
        np.subtract(elevation[r0 : r0 + step], obs[2], out=d)
        d *= d
        d += dx2[None, :]
        d += dy2[r0 : r0 + step, None]
        np.sqrt(d, out=d)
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

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Camera:
        """The camera a scene's geometry recorded (:meth:`to_json`); ValueError if bad."""
        eye = [float(v) for v in data["eye"]]
        if len(eye) != 3:
            raise ValueError(f"eye {eye} is not x, y, z")
        return cls(
            eye=(eye[0], eye[1], eye[2]),
            azimuth=float(data["azimuth"]),
            pitch=float(data["pitch"]),
            fov=float(data["fov"]),
            width=int(data["width"]),
            height=int(data["height"]),
        )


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


class _Projector:
    """Camera coordinates and picture positions of grid points, element by element.

    A point goes through the same arithmetic wherever it is computed (in a culling chunk of
    rows or gathered as a triangle's vertex), so a cell's box always holds its triangles'.
    """

    def __init__(self, elevation: np.ndarray, cell_x: float, cell_y: float, camera: Camera) -> None:
        h, w = elevation.shape
        self.fwd, self.right, self.up = camera.basis()
        ex, ey, self.ez = (float(v) for v in camera.eye)
        self.z = np.asarray(elevation, dtype=np.float64)
        self.xs = np.arange(w) * cell_x - ex
        self.ys = (h - 1 - np.arange(h)) * cell_y - ey
        self.f = camera.focal
        self.cx, self.cy = 0.5 * camera.width - 0.5, 0.5 * camera.height - 0.5

    def camera_coords(
        self, x: np.ndarray, y: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) components of eye-to-point vectors (x, y, z), broadcast."""
        fw, rt, up = self.fwd, self.right, self.up
        cam_x: np.ndarray = x * rt[0] + y * rt[1]  # the right axis is level: rt[2] == 0
        cam_y: np.ndarray = x * up[0] + y * up[1] + z * up[2]
        cam_z: np.ndarray = x * fw[0] + y * fw[1] + z * fw[2]
        return cam_x, cam_y, cam_z

    def picture(
        self, cam_x: np.ndarray, cam_y: np.ndarray, cam_z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Picture (column, row) positions; finite but meaningless behind the near plane."""
        scale = self.f / np.maximum(cam_z, _NEAR)
        u: np.ndarray = self.cx + cam_x * scale
        v: np.ndarray = self.cy - cam_y * scale
        return u, v


def _cell_min(a: np.ndarray) -> np.ndarray:
    """Per cell, the least of its four corners' values (a: vertex rows x vertex columns)."""
    pairs = np.minimum(a[:, :-1], a[:, 1:])
    out: np.ndarray = np.minimum(pairs[:-1], pairs[1:])
    return out


def _cell_max(a: np.ndarray) -> np.ndarray:
    """Per cell, the greatest of its four corners' values."""
    pairs = np.maximum(a[:, :-1], a[:, 1:])
    out: np.ndarray = np.maximum(pairs[:-1], pairs[1:])
    return out


def _holds_centre(lo: np.ndarray, hi: np.ndarray, size: int) -> np.ndarray:
    """Whether [lo - slack, hi + slack] holds an integer in 0..size-1 (a pixel centre).

    An interval holds an integer when ceil(low end) <= floor(high end); if it also overlaps
    0..size-1, whose ends are integers, the overlap holds one too.
    """
    lo = lo - _CULL_SLACK
    hi = hi + _CULL_SLACK
    ok: np.ndarray = (hi >= 0.0) & (lo <= size - 1)
    ok &= np.ceil(lo, out=lo) <= np.floor(hi, out=hi)
    return ok


def _candidate_cells(proj: _Projector, width: int, height: int) -> np.ndarray:
    """Flat indices (``r * (W - 1) + c``) of the DEM cells that may cover a pixel centre.

    The cheap, conservative test of the rasteriser: a cell whose picture box (of its four
    projected corners, widened by a slack) holds no pixel centre cannot cover one, so most
    cells of a DEM finer than the picture are dropped here, a chunk of rows at a time, with
    no per-cell work beyond a few whole-array operations. Cells reaching behind the near
    plane are kept (their triangles are clipped later); cells wholly behind it are dropped.
    """
    h, w = proj.z.shape
    rows = max(1, _CULL_CELLS // max(w - 1, 1))
    found: list[np.ndarray] = []
    x = proj.xs[None, :]
    for r0 in range(0, h - 1, rows):
        r1 = min(r0 + rows, h - 1)
        cam_x, cam_y, cam_z = proj.camera_coords(
            x, proj.ys[r0 : r1 + 1, None], proj.z[r0 : r1 + 1] - proj.ez
        )
        u, v = proj.picture(cam_x, cam_y, cam_z)
        keep = _holds_centre(_cell_min(u), _cell_max(u), width)
        keep &= _holds_centre(_cell_min(v), _cell_max(v), height)
        if float(cam_z.min()) <= _NEAR:
            all_front = _cell_min(cam_z) > _NEAR
            some_front = _cell_max(cam_z) > _NEAR
            keep = (keep & all_front) | (some_front & ~all_front)
        hits = np.flatnonzero(keep)
        if hits.size:
            found.append(hits + r0 * (w - 1))
    return np.concatenate(found) if found else np.zeros(0, np.intp)


def _bboxes(cam: np.ndarray, camera: Camera) -> tuple[np.ndarray, ...]:
    """Pixel bounding boxes (c0, r0, columns, rows) of triangles given camera coords (T, 3, 3)
    that cross the near plane: the box of the part in front of it."""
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
    s = _BOX_SLACK
    c0 = np.clip(np.ceil(umin - s), 0, camera.width - 1).astype(np.intp)
    r0 = np.clip(np.ceil(vmin - s), 0, camera.height - 1).astype(np.intp)
    c1 = np.clip(np.floor(umax + s), -1, camera.width - 1).astype(np.intp)
    r1 = np.clip(np.floor(vmax + s), -1, camera.height - 1).astype(np.intp)
    return c0, r0, np.maximum(c1 - c0 + 1, 0), np.maximum(r1 - r0 + 1, 0)


@dataclass
class _Buffers:
    """The depth buffer and, per pixel, the fractional grid (row, column) it sees."""

    depth: np.ndarray
    row: np.ndarray
    col: np.ndarray
    rays: np.ndarray  # (3, pixels) ray directions, forward component 1
    ray_length: np.ndarray  # (pixels,) their lengths
    width: int


@dataclass
class _Triangles:
    """Candidate triangles, one column each: the ray-test coefficients (``_coefficients``),
    the cell and which half of it, and the pixel box (first column and row, columns, pixel
    count)."""

    coef: np.ndarray  # (10, T)
    row: np.ndarray
    col: np.ndarray
    second: np.ndarray
    c0: np.ndarray
    r0: np.ndarray
    nw: np.ndarray
    counts: np.ndarray


def _render(
    elevation: np.ndarray, cell_x: float, cell_y: float, camera: Camera
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z-buffer render of the triangulated grid: per pixel (depth, grid row, grid column).

    Cells that may cover a pixel centre are found first (``_candidate_cells``); only their
    triangles are boxed, and each (triangle, pixel) candidate is intersected exactly.
    """
    npix = camera.width * camera.height
    rays = camera.rays().reshape(-1, 3)
    buf = _Buffers(
        depth=np.full(npix, np.inf),
        row=np.zeros(npix),
        col=np.zeros(npix),
        rays=np.ascontiguousarray(rays.T),
        ray_length=np.linalg.norm(rays, axis=1),
        width=camera.width,
    )
    proj = _Projector(elevation, cell_x, cell_y, camera)
    cells = _candidate_cells(proj, camera.width, camera.height)
    for start in range(0, cells.size, _TRI_CELLS):
        _rasterise(proj, cells[start : start + _TRI_CELLS], camera, buf)
    return buf.depth, buf.row, buf.col


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of two (3, N) arrays."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _coefficients(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(10, T) per-triangle coefficients of the Moller-Trumbore ray test, from the
    eye-relative vertices a, b, c (each (3, T)).

    With edges e1 = b - a, e2 = c - a and t0 = -a, a ray d from the eye meets the plane at
    barycentric (u, v) and ray parameter t with det = d.(e2 x e1), u det = d.(e2 x t0),
    v det = d.(t0 x e1) and t det = e2.(t0 x e1): three vectors and one number a triangle, so
    a (triangle, pixel) pair costs three dot products.
    """
    e1, e2, t0 = b - a, c - a, -a
    q = _cross(t0, e1)
    coef = np.empty((10, a.shape[1]))
    coef[0:3] = _cross(e2, e1)
    coef[3:6] = _cross(e2, t0)
    coef[6:9] = q
    coef[9] = e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]
    return coef


def _rasterise(proj: _Projector, cells: np.ndarray, camera: Camera, buf: _Buffers) -> None:
    """Box the two triangles of each of ``cells`` in the picture and intersect them with the
    rays of the pixel centres inside their boxes, in batches of candidates."""
    w = proj.z.shape[1]
    r, c = np.divmod(cells, w - 1)
    i00 = r * w + c
    zf = proj.z.ravel()
    x0, x1, y0, y1 = proj.xs[c], proj.xs[c + 1], proj.ys[r], proj.ys[r + 1]
    p00 = np.stack([x0, y0, zf[i00] - proj.ez])
    p01 = np.stack([x1, y0, zf[i00 + 1] - proj.ez])
    p10 = np.stack([x0, y1, zf[i00 + w] - proj.ez])
    p11 = np.stack([x1, y1, zf[i00 + w + 1] - proj.ez])
    # Triangle 0 of a cell is (r,c) (r,c+1) (r+1,c), triangle 1 (r+1,c+1) (r+1,c) (r,c+1):
    # the T = 2 n triangles' vertices a, b, c, each (3, T), first halves before second.
    va = np.concatenate([p00, p11], axis=1)
    vb = np.concatenate([p01, p10], axis=1)
    vc = np.concatenate([p10, p01], axis=1)
    cams = [proj.camera_coords(p[0], p[1], p[2]) for p in (va, vb, vc)]
    uv = [proj.picture(*cam) for cam in cams]
    u = [q[0] for q in uv]
    v = [q[1] for q in uv]
    front = [cam[2] > _NEAR for cam in cams]
    n_front = front[0].astype(np.int8) + front[1] + front[2]
    c0, r0, nw, nh = _pixel_box(
        np.minimum(np.minimum(u[0], u[1]), u[2]),
        np.maximum(np.maximum(u[0], u[1]), u[2]),
        np.minimum(np.minimum(v[0], v[1]), v[2]),
        np.maximum(np.maximum(v[0], v[1]), v[2]),
        camera,
    )
    nw[n_front == 0] = 0
    crossing = np.flatnonzero((n_front > 0) & (n_front < 3))
    if crossing.size:
        cam = np.stack([np.stack([q[crossing] for q in cam], -1) for cam in cams], 1)
        c0[crossing], r0[crossing], nw[crossing], nh[crossing] = _bboxes(cam, camera)
    counts = nw * nh
    keep = np.flatnonzero(counts)  # the triangles with candidates, in order
    if keep.size == 0:
        return
    tris = _Triangles(
        coef=_coefficients(va[:, keep], vb[:, keep], vc[:, keep]),
        row=np.concatenate([r, r])[keep],
        col=np.concatenate([c, c])[keep],
        second=keep >= r.size,
        c0=c0[keep],
        r0=r0[keep],
        nw=nw[keep],
        counts=counts[keep],
    )
    csum = np.cumsum(tris.counts)
    start = 0
    while start < csum.size:
        base = csum[start - 1] if start else 0
        stop = max(int(np.searchsorted(csum, base + _BATCH, side="right")), start + 1)
        _intersect(slice(start, stop), tris, buf)
        start = stop


def _intersect(sel: slice, tris: _Triangles, buf: _Buffers) -> None:
    """Intersect every (triangle, pixel) candidate of the triangles ``sel`` exactly and keep,
    per pixel, the nearest hit if it is nearer than the buffer's."""
    cnt = tris.counts[sel]
    first_tri = sel.start
    t_idx = np.repeat(np.arange(first_tri, first_tri + cnt.size), cnt)
    offs = np.arange(t_idx.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ww = tris.nw[t_idx]
    pix = (tris.r0[t_idx] + offs // ww) * buf.width + (tris.c0[t_idx] + offs % ww)
    k = tris.coef[:, t_idx]
    d = buf.rays[:, pix]
    det = d[0] * k[0] + d[1] * k[1] + d[2] * k[2]
    good = np.abs(det) > 1e-18
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=good)
    u = (d[0] * k[3] + d[1] * k[4] + d[2] * k[5]) * inv
    v = (d[0] * k[6] + d[1] * k[7] + d[2] * k[8]) * inv
    t = k[9] * inv
    hit = good & (u >= -_EPS) & (v >= -_EPS) & (u + v <= 1 + _EPS) & (t > 0)
    if not hit.any():
        return
    pix, u, v, t_idx = pix[hit], u[hit], v[hit], t_idx[hit]
    depth = t[hit] * buf.ray_length[pix]
    np.minimum.at(buf.depth, pix, depth)
    win = depth == buf.depth[pix]  # nearest of this batch, and nearer than earlier ones
    p, tw = pix[win], t_idx[win]
    r, c, second = tris.row[tw], tris.col[tw], tris.second[tw]
    uu, vv = np.clip(u[win], 0, 1), np.clip(v[win], 0, 1)
    buf.row[p] = np.where(second, r + 1 - vv, r + vv)
    buf.col[p] = np.where(second, c + 1 - uu, c + uu)


def _sample(grid: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Bilinear samples of a (H, W[, C]) grid at fractional (rows, cols) inside it.

    Only the four neighbours of each point are read, so a broadcast (constant) albedo or a
    strided normal channel is never copied whole.
    """
    h, w = grid.shape[:2]
    r0 = np.clip(np.floor(rows), 0, max(h - 2, 0)).astype(np.intp)
    c0 = np.clip(np.floor(cols), 0, max(w - 2, 0)).astype(np.intp)
    fr, fc = rows - r0, cols - c0
    r1, c1 = np.minimum(r0 + 1, h - 1), np.minimum(c0 + 1, w - 1)
    if grid.ndim == 3:
        fr, fc = fr[:, None], fc[:, None]
    top = grid[r0, c0] * (1.0 - fc) + grid[r0, c1] * fc
    bottom = grid[r1, c0] * (1.0 - fc) + grid[r1, c1] * fc
    values: np.ndarray = top * (1.0 - fr) + bottom * fr
    return values


def dem_positions(
    elevation: np.ndarray, cell_x: float, cell_y: float, camera: Camera
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel of ``camera``'s picture, the fractional DEM (row, column) it sees and
    whether its ray meets the terrain at all, each (H, W).

    The same render as :func:`perspective_view`'s (so the same point for every pixel): the
    map from the picture to the DEM that per-cell data (horizon angles) is sampled through.
    """
    zbuf, rowf, colf = _render(elevation, cell_x, cell_y, camera)
    hw = (camera.height, camera.width)
    return rowf.reshape(hw), colf.reshape(hw), np.isfinite(zbuf).reshape(hw)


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
    zbuf, rowf, colf = _render(elevation, cell_x, cell_y, cam)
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
