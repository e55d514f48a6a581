"""Registration of an aerial photograph to the DEM grid (similarity: shift, rotation, scale).

The photograph and the DEM share no pixel values, but they share the terrain's shading: a
photo is albedo times shading, so its logarithm is ``log albedo + log shading`` and the
albedo acts as noise uncorrelated with the relief. We therefore register the log photo
against a shaded relief rendered from the DEM normals with the photo model of
``station.scene.photo`` (the photo's sun if known; otherwise the generic sun, of twelve
azimuths, whose coarse pose correlates best), in three steps:

1. rotation and scale: phase correlation of the log-polar resampled Fourier magnitudes
   (translation-invariant; Reddy & Chatterji 1996), both orientations of its 180-degree
   ambiguity tried;
2. translation: phase correlation (sub-pixel, upsampled) after undoing rotation and scale;
3. refinement: robust Gauss-Newton (Lucas-Kanade) on the four parameters together with a
   photometric gain and offset, i.e. least squares on the normalised cross-correlation
   (NCC) over the covered terrain, reweighted (Tukey's biweight) so that albedo edges the
   relief cannot explain (field boundaries, roads) do not steer it, with the relief's
   gradients in the Jacobian and steps halved until the robust cost falls; first on
   smoother images (wide basin), then finer.

Convention (shared with ``synthetic_photo``): a DEM grid point ``p = (x, y)`` (column, row)
appears in the photo at ``T(p) = s R(theta) (p - c_dem) + c_photo + (dx, dy)``, with ``c``
the image centres. On the screen (row 0 on top) a positive ``rotation_deg`` turns the
terrain clockwise; ``shift = (dy, dx)`` moves it down and right, in photo pixels.
The residual is the RMS difference of the two standardised images after alignment,
``sqrt(2 (1 - NCC))``: 0 for a perfect match, about 1.41 for unrelated images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from skimage.registration import phase_cross_correlation
from skimage.transform import SimilarityTransform, warp_polar

from station.errors import SceneError
from station.physics.sun import sun_vector

__all__ = ["PhotoTransform", "Registration", "register_photo", "shaded_relief", "to_gray"]

#: The suns tried when the photo's is unknown: the pose comes out right under a sun within
#: about 45 degrees of azimuth of the true one, and wrong (with a far lower correlation)
#: under the others; the elevation matters little.
GENERIC_SUNS = tuple((float(az), 40.0) for az in range(0, 360, 30))
_MIN_OVERLAP = 0.25  # fraction of the DEM grid the aligned photo must cover
_TUKEY = 4.685  # Tukey's biweight constant, in robust standard deviations of the residual


def _tukey_weight(x: np.ndarray) -> np.ndarray:
    """Tukey's biweight ``(1 - x^2)^2`` for ``|x| < 1``, else 0."""
    w: np.ndarray = np.where(np.abs(x) < 1.0, (1.0 - x * x) ** 2, 0.0)
    return w


def _tukey_rho(x: np.ndarray) -> np.ndarray:
    """Tukey's biweight loss, scaled to 1 for ``|x| >= 1`` (a bounded cost per cell)."""
    rho: np.ndarray = np.where(np.abs(x) < 1.0, 1.0 - (1.0 - x * x) ** 3, 1.0)
    return rho


@dataclass(frozen=True)
class PhotoTransform:
    """Similarity from DEM grid to photo pixels (see the module docstring)."""

    shift: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        dy, dx = (float(v) for v in self.shift)
        object.__setattr__(self, "shift", (dy, dx))
        if not all(math.isfinite(v) for v in (dy, dx, self.rotation_deg, self.scale)):
            raise ValueError("photo transform parameters must be finite")
        if not self.scale > 0.0:
            raise ValueError(f"photo scale must be > 0, not {self.scale}")

    def to_skimage(
        self, dem_shape: tuple[int, int], photo_shape: tuple[int, int] | None = None
    ) -> SimilarityTransform:
        """The map DEM (x, y) -> photo (x, y) as a scikit-image transform."""
        photo_shape = dem_shape if photo_shape is None else photo_shape
        c_dem = np.array([(dem_shape[1] - 1) / 2.0, (dem_shape[0] - 1) / 2.0])
        c_photo = np.array([(photo_shape[1] - 1) / 2.0, (photo_shape[0] - 1) / 2.0])
        dy, dx = self.shift
        centre = SimilarityTransform(translation=-c_dem)
        turn = SimilarityTransform(scale=self.scale, rotation=math.radians(self.rotation_deg))
        place = SimilarityTransform(translation=c_photo + np.array([dx, dy]))
        return SimilarityTransform((centre + turn + place).params)


@dataclass(frozen=True)
class Registration:
    """The estimated DEM-to-photo similarity and how well it fits.

    Attributes
    ----------
    shift : (dy, dx)
        Photo pixels (see the module docstring for the convention).
    rotation_deg, scale : float
    residual : float
        RMS difference of the standardised aligned images, ``sqrt(2 (1 - correlation))``.
    correlation : float
        NCC of log photo and log shaded relief over the covered terrain.
    sun : (az, el)
        The sun of the shaded relief that was matched.
    """

    shift: tuple[float, float]
    rotation_deg: float
    scale: float
    residual: float
    correlation: float
    sun: tuple[float, float]

    @property
    def transform(self) -> PhotoTransform:
        return PhotoTransform(self.shift, self.rotation_deg, self.scale)


def to_gray(photo: np.ndarray) -> np.ndarray:
    """Mean of the colour channels as float64 (the photo's brightness in DN)."""
    p = np.asarray(photo, dtype=np.float64)
    return p.mean(axis=2) if p.ndim == 3 else p


def shaded_relief(normals: np.ndarray, sun: tuple[float, float], ambient: float) -> np.ndarray:
    """``ambient + (1 - ambient) max(0, S.N)``: the photo model's shading, (H, W)."""
    s = sun_vector(*sun)
    shading: np.ndarray = ambient + (1.0 - ambient) * np.clip(np.asarray(normals) @ s, 0.0, 1.0)
    return shading


def _standardise(img: np.ndarray, weight: np.ndarray) -> np.ndarray:
    w = weight / max(weight.sum(), 1e-12)
    mean = float((img * w).sum())
    std = math.sqrt(max(float((((img - mean) ** 2) * w).sum()), 1e-24))
    return np.where(weight > 0, (img - mean) / std, 0.0)


def _logpolar_magnitude(img: np.ndarray, radius: int) -> np.ndarray:
    win = np.outer(np.hanning(img.shape[0]), np.hanning(img.shape[1]))
    spectrum = np.abs(np.fft.fftshift(np.fft.fft2((img - img.mean()) * win)))
    # Emphasise the mid frequencies: DC and the lowest ones carry the window, not the scene.
    fy = np.fft.fftshift(np.fft.fftfreq(img.shape[0]))[:, None]
    fx = np.fft.fftshift(np.fft.fftfreq(img.shape[1]))[None, :]
    radial = np.hypot(fy, fx)
    spectrum *= 1.0 - np.cos(np.pi * np.clip(radial / 0.5, 0.0, 1.0)) ** 2
    square = _centre_square(spectrum, 2 * radius + 1)
    polar: np.ndarray = warp_polar(
        np.log1p(square), radius=radius, output_shape=(360, radius), scaling="log", order=1
    )
    return polar


def _centre_square(img: np.ndarray, size: int) -> np.ndarray:
    """The central ``size`` x ``size`` block of a spectrum, zero-padded if needed."""
    out = np.zeros((size, size))
    cy, cx = img.shape[0] // 2, img.shape[1] // 2
    h = size // 2
    ys = slice(max(cy - h, 0), min(cy + h + 1, img.shape[0]))
    xs = slice(max(cx - h, 0), min(cx + h + 1, img.shape[1]))
    out[ys.start - cy + h : ys.stop - cy + h, xs.start - cx + h : xs.stop - cx + h] = img[ys, xs]
    return out


@dataclass
class _PhotoCache:
    """Photo-side work shared between the suns tried: per smoothing sigma, the smoothed log
    photo with its gradients (d/drow, d/dcol), and its log-polar Fourier magnitude."""

    levels: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    logpolar: dict[float, np.ndarray] = field(default_factory=dict)


def _smooth(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing by ``sigma`` pixels (none for 0)."""
    if sigma <= 0:
        return image
    out: np.ndarray = ndimage.gaussian_filter(image, sigma)
    return out


class _Problem:
    """The images to align, the NCC objective and a Gauss-Newton refinement."""

    # Set by set_level (smoothing sigma and sampling stride of the current level):
    photo: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    ref_image: np.ndarray
    ref: np.ndarray
    ref_grad: tuple[np.ndarray, np.ndarray]
    sample_mask: np.ndarray
    u: np.ndarray
    grid_shape: tuple[int, ...]
    stride: int
    sigma: float

    def __init__(
        self,
        photo_gray: np.ndarray,
        normals: np.ndarray,
        mask: np.ndarray,
        sun: tuple[float, float],
        ambient: float,
        sigma: float,
        cache: _PhotoCache | None = None,
    ) -> None:
        self.cache = _PhotoCache() if cache is None else cache
        self.dem_shape = mask.shape
        self.photo_shape = photo_gray.shape
        self.valid = photo_gray > 0  # 0 DN everywhere = outside the photo
        self.raw_photo = np.log(
            np.where(self.valid, np.maximum(photo_gray, 1.0), np.median(photo_gray[self.valid]))
        )
        self.raw_ref = np.log(shaded_relief(normals, sun, ambient))
        self.mask = mask
        self.sun = sun
        self.ref_cache: dict[float, np.ndarray] = {}
        self.c_photo = np.array([(self.photo_shape[1] - 1) / 2.0, (self.photo_shape[0] - 1) / 2.0])
        self.set_level(sigma, 1)

    def set_level(self, sigma: float, stride: int) -> None:
        """Smooth both images by ``sigma`` and match on every ``stride``-th row and column."""
        if sigma not in self.cache.levels:
            photo = _smooth(self.raw_photo, sigma)
            grad_y, grad_x = np.gradient(photo)
            self.cache.levels[sigma] = (photo, grad_y, grad_x)
        self.photo, self.grad_y, self.grad_x = self.cache.levels[sigma]
        if sigma not in self.ref_cache:
            self.ref_cache[sigma] = _smooth(self.raw_ref, sigma)
        self.ref_image = self.ref_cache[sigma]
        rows, cols = np.mgrid[0 : self.dem_shape[0] : stride, 0 : self.dem_shape[1] : stride]
        self.u = np.stack(
            [
                cols.ravel() - (self.dem_shape[1] - 1) / 2.0,
                rows.ravel() - (self.dem_shape[0] - 1) / 2.0,
            ]
        ).astype(np.float64)
        self.ref = self.ref_image[rows, cols].ravel()
        ref_gy, ref_gx = np.gradient(self.ref_image)
        self.ref_grad = (ref_gx[rows, cols].ravel(), ref_gy[rows, cols].ravel())
        self.sample_mask = self.mask[rows, cols].ravel()
        self.grid_shape = rows.shape
        self.stride = stride
        self.sigma = sigma

    def _coords(self, t: PhotoTransform) -> np.ndarray:
        phi = math.radians(t.rotation_deg)
        rot = t.scale * np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        q: np.ndarray = rot @ self.u + (self.c_photo + np.array([t.shift[1], t.shift[0]]))[:, None]
        return q  # (2, N): photo x, y of every DEM cell

    def _sample(self, img: np.ndarray, q: np.ndarray, order: int = 1) -> np.ndarray:
        values: np.ndarray = ndimage.map_coordinates(img, [q[1], q[0]], order=order, mode="nearest")
        return values

    def aligned(self, t: PhotoTransform) -> tuple[np.ndarray, np.ndarray]:
        """Log photo resampled onto the DEM grid, and its coverage weight (flat arrays)."""
        q = self._coords(t)
        h, w = self.photo_shape
        inside = (q[0] >= 0) & (q[0] <= w - 1) & (q[1] >= 0) & (q[1] <= h - 1)
        iy = np.clip(np.rint(q[1]).astype(np.intp), 0, h - 1)
        ix = np.clip(np.rint(q[0]).astype(np.intp), 0, w - 1)
        valid = self.valid[iy, ix]
        weight = (inside & valid & self.sample_mask).astype(np.float64)
        return self._sample(self.photo, q), weight

    def correlation(self, t: PhotoTransform) -> float:
        img, weight = self.aligned(t)
        if weight.sum() < _MIN_OVERLAP * weight.size:
            return -1.0
        a, b = _standardise(img, weight), _standardise(self.ref, weight)
        return float((a * b * weight).sum() / weight.sum())

    def spectrum_match(self, upsample: int = 1) -> tuple[float, float, float]:
        """Log-polar phase correlation of the Fourier magnitudes: (angle, log-radius shift,
        normalised error). Blind to translation, and to the sun's 180-degree ambiguity."""
        radius = min(self.dem_shape + self.photo_shape) // 2 - 1
        lp_ref = _logpolar_magnitude(self.ref_image, radius)
        if self.sigma not in self.cache.logpolar:
            self.cache.logpolar[self.sigma] = _logpolar_magnitude(self.photo, radius)
        lp_photo = self.cache.logpolar[self.sigma]
        (d_angle, d_logr), error, _ = phase_cross_correlation(
            lp_ref[:180], lp_photo[:180], upsample_factor=upsample, normalization=None
        )
        return float(d_angle), float(d_logr), float(error)

    def coarse(self) -> PhotoTransform:
        """Rotation/scale by log-polar phase correlation, then translation."""
        radius = min(self.dem_shape + self.photo_shape) // 2 - 1
        d_angle, d_logr, _ = self.spectrum_match(upsample=4)
        # A clockwise turn of the terrain turns its spectrum the same way; a photo larger
        # by s has a spectrum smaller by s, i.e. shifted along log radius.
        scale = math.exp(d_logr * math.log(radius) / radius)
        self.set_level(self.sigma, 2)  # translation and the 180-degree choice at half size
        ref = self.ref.reshape(self.grid_shape)
        best: tuple[float, PhotoTransform] | None = None
        for rotation in (-d_angle, 180.0 - d_angle):
            rot = (rotation + 180.0) % 360.0 - 180.0
            guess = PhotoTransform((0.0, 0.0), rot, scale)
            img, weight = self.aligned(guess)
            img = np.where(weight > 0, img, (img * weight).sum() / max(weight.sum(), 1.0))
            (sy, sx), _, _ = phase_cross_correlation(
                ref, img.reshape(self.grid_shape), upsample_factor=4
            )
            # A shift (sy, sx) of the DEM-grid image is a shift -s R (sx, sy) in the photo.
            tf = SimilarityTransform(scale=scale, rotation=math.radians(rot))
            dx, dy = tf.params[:2, :2] @ (-self.stride * np.array([sx, sy]))
            candidate = PhotoTransform((float(dy), float(dx)), rot, scale)
            score = self.correlation(candidate)
            if best is None or score > best[0]:
                best = (score, candidate)
        assert best is not None
        return best[1]

    def refine(self, start: PhotoTransform, iterations: int = 30) -> PhotoTransform:
        """Robust Gauss-Newton on (dx, dy, rotation, log scale) with a photometric gain and
        offset: least squares on the NCC, reweighted (Tukey) so that albedo edges, which the
        shaded relief cannot explain, do not steer it.

        The Jacobian uses the shaded relief's gradients rather than the photo's (at the
        optimum ``alpha photo(T(p)) ~ relief(p)``, so ``alpha grad photo = R grad relief / s``):
        they hold no albedo edge. A step that does not lower the robust cost is halved.
        """
        v = np.array(
            [
                start.shift[1],
                start.shift[0],
                math.radians(start.rotation_deg),
                math.log(start.scale),
            ]
        )
        ref = self.ref
        ref_gx, ref_gy = self.ref_grad
        ux, uy = self.u

        def params(p: np.ndarray) -> PhotoTransform:
            return PhotoTransform((p[1], p[0]), math.degrees(p[2]), math.exp(p[3]))

        def fit(p: np.ndarray, scale: float | None) -> tuple[float, np.ndarray, np.ndarray, float]:
            """Robust cost, residual, weights and the residual scale at parameters ``p``."""
            img, weight = self.aligned(params(p))
            if weight.sum() < _MIN_OVERLAP * weight.size:
                raise SceneError("the photograph does not overlap the DEM enough to register")
            w = weight.copy()
            c = 1.0
            for _ in range(3):  # photometric fit ref ~ alpha img + beta, reweighted
                sw = w.sum()
                mi, mr = (w * img).sum() / sw, (w * ref).sum() / sw
                var = max(float((w * (img - mi) ** 2).sum()), 1e-24)
                alpha = float((w * (img - mi) * (ref - mr)).sum()) / var
                resid = ref - mr - alpha * (img - mi)
                if scale is None:
                    mad = float(np.median(np.abs(resid[weight > 0])))
                    c = _TUKEY * max(1.4826 * mad, 1e-6)
                else:
                    c = scale
                w = weight * _tukey_weight(resid / c)
            rho = _tukey_rho(resid / c)
            cost = float((weight * rho).sum() / weight.sum())
            return cost, resid, w, c

        cost, resid, w, c = fit(v, None)
        for _ in range(iterations):
            s, phi = math.exp(v[3]), v[2]
            cos_p, sin_p = math.cos(phi), math.sin(phi)
            # alpha * photo gradient at T(p), in photo (x, y): R(phi) grad relief / s.
            gx = (cos_p * ref_gx - sin_p * ref_gy) / s
            gy = (sin_p * ref_gx + cos_p * ref_gy) / s
            dq_phi = (s * (-sin_p * ux - cos_p * uy), s * (cos_p * ux - sin_p * uy))
            dq_sig = (s * (cos_p * ux - sin_p * uy), s * (sin_p * ux + cos_p * uy))
            sel = w > 0
            if sel.sum() < 16:
                break
            img, _ = self.aligned(params(v))
            a_mat = np.stack(
                [
                    gx[sel],
                    gy[sel],
                    gx[sel] * dq_phi[0][sel] + gy[sel] * dq_phi[1][sel],
                    gx[sel] * dq_sig[0][sel] + gy[sel] * dq_sig[1][sel],
                    img[sel],
                    np.ones(int(sel.sum())),
                ],
                axis=1,
            )
            ws = w[sel]
            normal = a_mat.T @ (a_mat * ws[:, None])
            rhs = a_mat.T @ (ws * resid[sel])
            try:
                step = np.linalg.solve(normal, rhs)[:4]
            except np.linalg.LinAlgError:
                break
            accepted = False
            for _ in range(6):
                trial = v + step
                try:
                    t_cost, t_resid, t_w, _ = fit(trial, c)
                except SceneError:
                    t_cost = math.inf
                if t_cost < cost:
                    v, cost, resid, w = trial, t_cost, t_resid, t_w
                    accepted = True
                    break
                step = step / 2.0
            if not accepted or (
                abs(step[0]) + abs(step[1]) < 1e-3 and abs(step[2]) + abs(step[3]) < 1e-6
            ):
                break
        return PhotoTransform(
            (float(v[1]), float(v[0])), float(math.degrees(v[2])), float(math.exp(v[3]))
        )


def register_photo(
    photo: np.ndarray,
    normals: np.ndarray,
    mask: np.ndarray | None = None,
    sun: tuple[float, float] | None = None,
    *,
    ambient: float = 0.15,
    smooth: float = 1.0,
    initial: PhotoTransform | None = None,
) -> Registration:
    """Estimate the similarity that maps the DEM grid onto a photograph.

    Parameters
    ----------
    photo : (h, w, 3) or (h, w) array
        The photograph (DN); pixels that are 0 in every channel count as outside it.
    normals : (H, W, 3) array
        Unit DEM normals (x east, y north, z up).
    mask : (H, W) bool array, optional
        Terrain cells to match (default: all).
    sun : (az, el), optional
        The photo's sun; if None, the generic sun (``GENERIC_SUNS``) under which the coarse
        pose correlates best is used (refine with the estimated sun afterwards for full
        accuracy, as ``station.scene.photo.albedo_from_photo`` does).
    ambient : float
        Ambient fraction of the photo model (``station.scene.photo``).
    smooth : float
        Gaussian sigma (pixels) applied to both log images before matching.
    initial : PhotoTransform, optional
        A known approximate transform: skips the coarse (Fourier) stage.

    Returns
    -------
    Registration

    Raises
    ------
    SceneError
        If the photo does not overlap the DEM enough to be registered.

    Examples
    --------
    >>> from station.scene.photo import sample_photo
    >>> from station.scene.dem import load_dem
    >>> from station.scene.orientation import horn_normals
    >>> dem, sample = load_dem("sample:jacksboro"), sample_photo("jacksboro")
    >>> n = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    >>> reg = register_photo(sample.image, n, sun=sample.sun)
    >>> round(reg.rotation_deg, 1), sample.transform.rotation_deg
    (2.5, 2.5)
    """
    gray = to_gray(photo)
    normals = np.asarray(normals, dtype=np.float64)
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise SceneError(f"normals must be (H, W, 3), not {normals.shape}")
    mask = np.ones(normals.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if mask.shape != normals.shape[:2]:
        raise SceneError(f"mask must be {normals.shape[:2]}, not {mask.shape}")
    if gray.ndim != 2 or min(gray.shape) < 16:
        raise SceneError(
            f"photo must be an (h, w[, 3]) image of at least 16x16, not {np.shape(photo)}"
        )
    if not (gray > 0).any():
        raise SceneError("the photograph is empty (every pixel is 0)")
    cache = _PhotoCache()
    suns = [sun] if sun is not None else list(GENERIC_SUNS)
    best: tuple[float, PhotoTransform, _Problem] | None = None
    for s in suns:
        problem = _Problem(gray, normals, mask, (float(s[0]), float(s[1])), ambient, smooth, cache)
        guess = problem.coarse() if initial is None else initial
        problem.set_level(smooth, 2)
        score = problem.correlation(guess)
        if best is None or score > best[0]:
            best = (score, guess, problem)
    assert best is not None
    _, result, problem = best
    for sigma, stride in ((3.0 * smooth, 3), (smooth, 2)):  # a wide basin first, then detail
        problem.set_level(sigma, stride)
        result = problem.refine(result)
    problem.set_level(smooth, 1)
    ncc = problem.correlation(result)
    if ncc <= 0.0:
        raise SceneError(
            "the photograph could not be registered to the DEM "
            "(no positive correlation with the shaded relief)"
        )
    return Registration(
        shift=result.shift,
        rotation_deg=result.rotation_deg,
        scale=result.scale,
        residual=math.sqrt(max(0.0, 2.0 * (1.0 - ncc))),
        correlation=ncc,
        sun=problem.sun,
    )
