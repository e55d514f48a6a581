"""Aerial photographs: a synthetic one with known truth, and deshading a photo into albedo.

The photo model (used both to make the synthetic photograph and to deshade a real one)::

    photo_k = 255 * gain * albedo_k * (ambient + (1 - ambient) * max(0, S . N))

``ambient`` (default 0.15) is the skylight a shadowed slope still receives, so shadows are
dark but not black; ``gain`` (default 2.2) is the exposure, high enough that the brightest
sunlit fields saturate at 255 as they do in real photographs. Deshading inverts this model,
so a real photograph needs these two numbers (calibration) for absolute albedo; the
relative albedo pattern does not depend on them.

``albedo_from_photo`` registers the photo to the DEM (``station.scene.registration``),
resamples it onto the DEM grid, estimates the photo's sun if it is not given, and divides
by the shading. Pixels whose albedo the photo cannot tell are flagged and filled from
their neighbours (normalised convolution, widening until every pixel is filled):
``shadowed`` (``S . N`` below ``shadow_threshold``: only the ambient light, too noisy),
``saturated`` (255 in any channel) and ``uncovered`` (outside the photo's footprint).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage, optimize
from skimage import data as skdata
from skimage.transform import resize, warp

from station.errors import SceneError
from station.physics.sun import sun_vector
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.registration import (
    PhotoTransform,
    Registration,
    register_photo,
    shaded_relief,
    to_gray,
)

__all__ = [
    "PHOTO_AMBIENT",
    "PHOTO_GAIN",
    "PhotoAlbedo",
    "SamplePhoto",
    "albedo_from_photo",
    "estimate_sun",
    "read_photo",
    "sample_photo",
    "synthetic_photo",
    "texture_albedo",
]

PHOTO_AMBIENT = 0.15
PHOTO_GAIN = 2.2
SHADOW_THRESHOLD = 0.1  # S.N below which a pixel counts as self-shadowed
_TEXTURES: dict[str, Callable[[], np.ndarray]] = {
    "grass": skdata.grass,
    "gravel": skdata.gravel,
    "brick": skdata.brick,
}
_TINT = ((0.35, 0.45), (0.38, 0.40), (0.30, 0.36))  # per channel (centre, range) of 0..1


def synthetic_photo(
    normals: np.ndarray,
    albedo: np.ndarray,
    sun: tuple[float, float] = (135.0, 40.0),
    shift: tuple[float, float] = (0.0, 0.0),
    rotation_deg: float = 0.0,
    scale: float = 1.0,
    noise: float = 2.0,
    seed: int = 0,
    *,
    gain: float = PHOTO_GAIN,
    ambient: float = PHOTO_AMBIENT,
    output_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Render an aerial photograph of a DEM with a known albedo, pose and noise.

    Parameters
    ----------
    normals : (H, W, 3) array
        Unit DEM normals.
    albedo : (H, W, 3) array
        True albedo 0..1 on the DEM grid.
    sun : (az, el)
        Sun of the photograph, degrees.
    shift, rotation_deg, scale
        The DEM-to-photo similarity (``registration.PhotoTransform`` convention).
    noise : float
        Standard deviation of the Gaussian sensor noise, DN.
    seed : int
        Seed of the noise.
    gain, ambient : float
        The photo model (module docstring).
    output_shape : (h, w), optional
        Photo size (default: the DEM's).

    Returns
    -------
    (h, w, 3) uint8 array
        Pixels outside the DEM's footprint are 0 (no data).
    """
    normals = np.asarray(normals, dtype=np.float64)
    albedo = np.asarray(albedo, dtype=np.float64)
    if normals.shape != albedo.shape or normals.ndim != 3 or normals.shape[2] != 3:
        raise ValueError(
            f"normals and albedo must both be (H, W, 3), not {normals.shape}, {albedo.shape}"
        )
    dem_shape = (int(normals.shape[0]), int(normals.shape[1]))
    out_shape = dem_shape if output_shape is None else (int(output_shape[0]), int(output_shape[1]))
    ortho = 255.0 * gain * albedo * shaded_relief(normals, sun, ambient)[..., None]
    tf = PhotoTransform(shift, rotation_deg, scale).to_skimage(dem_shape, out_shape)
    # warp() wants the output-to-input map: photo -> DEM is the inverse of T.
    img = warp(ortho, tf.inverse, output_shape=out_shape, order=3, mode="edge", preserve_range=True)
    outside = (
        warp(
            np.ones(dem_shape),
            tf.inverse,
            output_shape=out_shape,
            order=0,
            mode="constant",
            cval=0.0,
        )
        < 0.5
    )
    rng = np.random.default_rng(seed)
    img = img + rng.normal(0.0, noise, img.shape)
    img = np.clip(np.rint(img), 1, 255)  # 0 is reserved for "outside the photo"
    img[outside] = 0
    photo: np.ndarray = img.astype(np.uint8)
    return photo


def texture_albedo(
    shape: tuple[int, int], texture: str = "grass", smooth: float = 1.0
) -> np.ndarray:
    """A plausible colour albedo (H, W, 3) in about 0.1..0.6 from a scikit-image photograph.

    The grey texture is resized to ``shape``, lightly smoothed (a photo has about the DEM's
    resolution), stretched to 0..1 and tinted per channel so R, G and B differ (greenish
    vegetation: the channels get different offsets and ranges, and G and B use the texture
    turned by 180 degrees and blurred, so the channels are not proportional).
    """
    if texture not in _TEXTURES:
        raise ValueError(f"texture must be one of {sorted(_TEXTURES)}, not {texture!r}")
    grey = _TEXTURES[texture]().astype(np.float64) / 255.0
    base = resize(grey, shape, order=1, anti_aliasing=True)
    base = ndimage.gaussian_filter(base, smooth) if smooth > 0 else base
    lo, hi = np.percentile(base, [1, 99])
    base = np.clip((base - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    alt = np.clip(resize(grey[::-1, ::-1], shape, order=1, anti_aliasing=True), 0, 1)
    alt = ndimage.gaussian_filter(alt, 4.0)
    alt = (alt - alt.min()) / max(np.ptp(alt), 1e-9)
    channels = [base, 0.7 * base + 0.3 * alt, 0.5 * base + 0.5 * alt]
    out = np.stack(
        [off - rng / 2 + rng * c for (off, rng), c in zip(_TINT, channels, strict=True)], axis=2
    )
    albedo: np.ndarray = np.clip(out, 0.0, 1.0)
    return albedo


def read_photo(path: str | os.PathLike[str]) -> np.ndarray:
    """An aerial photograph file as (h, w, 3) uint8 (grey is repeated, alpha dropped, other
    depths scaled to 0..255); any problem is a :class:`SceneError`."""
    where = repr(os.fspath(path))
    if not Path(path).is_file():
        raise SceneError(f"photo {where}: no such file")
    try:
        # scikit-image's image readers are imported here for start-up speed (not a cycle).
        from skimage import io as skio

        img = np.asarray(skio.imread(os.fspath(path)))
    except Exception as exc:  # imageio/PIL raise assorted types on a bad file
        raise SceneError(f"photo {where}: cannot read: {exc}") from exc
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    if img.ndim != 3 or img.shape[-1] < 3:
        raise SceneError(f"photo {where}: expected an RGB image, got shape {img.shape}")
    img = img[..., :3]
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img / max(float(img.max()), 1.0) * 255), 0, 255).astype(np.uint8)
    return img


@dataclass(frozen=True)
class SamplePhoto:
    """A synthetic photograph of a built-in scene and the truth it was made from."""

    image: np.ndarray  # (H, W, 3) uint8
    sun: tuple[float, float]  # (az, el) degrees
    truth_albedo: np.ndarray  # (H, W, 3) on the DEM grid
    transform: PhotoTransform  # DEM grid -> photo pixels


@dataclass(frozen=True)
class _SampleSpec:
    dem: str
    texture: str
    sun: tuple[float, float]
    transform: PhotoTransform
    noise: float
    seed: int


_SAMPLES = {
    "jacksboro": _SampleSpec(
        dem="sample:jacksboro",
        texture="grass",
        sun=(135.0, 40.0),
        transform=PhotoTransform((3.6, -5.3), 2.5, 1.02),
        noise=2.0,
        seed=1982,
    )
}


def sample_photo(name: str = "jacksboro") -> SamplePhoto:
    """The built-in scene's aerial photograph (deterministic, cached in-process).

    Returned arrays are read-only because they are shared between callers.
    """
    if name not in _SAMPLES:
        raise SceneError(f"no sample photograph {name!r}; known: {', '.join(sorted(_SAMPLES))}")
    return _sample_photo(name)


@lru_cache(maxsize=4)
def _sample_photo(name: str) -> SamplePhoto:
    spec = _SAMPLES[name]
    dem = load_dem(spec.dem)
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    truth = texture_albedo(dem.elevation.shape, spec.texture)
    t = spec.transform
    image = synthetic_photo(
        normals, truth, spec.sun, t.shift, t.rotation_deg, t.scale, spec.noise, spec.seed
    )
    for a in (image, truth):
        a.setflags(write=False)
    return SamplePhoto(image=image, sun=spec.sun, truth_albedo=truth, transform=t)


@dataclass(frozen=True)
class PhotoAlbedo:
    """Albedo recovered from a photograph, on the DEM grid, and what could not be seen.

    Attributes
    ----------
    albedo : (H, W, 3) float64 in 0..1
    registration : Registration
        DEM-to-photo similarity (shift, rotation_deg, scale, residual).
    sun : (az, el)
        The photo's sun used for deshading (given or estimated).
    sun_estimated : bool
    shadowed, saturated, uncovered : (H, W) bool
        Self-shadowed cells, cells touching a saturated photo pixel, cells outside the
        photo. All three (and off-terrain cells) were filled as ``fill`` says.
    fill : str
        How flagged cells got their albedo.
    """

    albedo: np.ndarray
    registration: Registration
    sun: tuple[float, float]
    sun_estimated: bool
    shadowed: np.ndarray
    saturated: np.ndarray
    uncovered: np.ndarray
    fill: str

    @property
    def filled(self) -> np.ndarray:
        """Every cell whose albedo came from its neighbours rather than the photo."""
        filled: np.ndarray = self.shadowed | self.saturated | self.uncovered
        return filled


_FILL = "normalised convolution of the reliable cells (Gaussian, sigma 2, 4, 8, ... px)"


def resample_to_dem(
    photo: np.ndarray, transform: PhotoTransform, dem_shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The photo on the DEM grid (H, W, C) float64, its coverage and its saturation masks.

    Cubic-spline interpolation (it blurs the texture least); a cell is covered when all its
    interpolation support lies inside the photo, and saturated when it touches a pixel that
    is 255 in any channel.
    """
    img = np.asarray(photo)
    img3 = img[..., None] if img.ndim == 2 else img
    tf = transform.to_skimage(dem_shape, img3.shape[:2])
    rows, cols = np.indices(dem_shape, dtype=np.float64)
    q = tf(np.column_stack([cols.ravel(), rows.ravel()]))
    coords = [q[:, 1], q[:, 0]]

    def sample(a: np.ndarray, order: int) -> np.ndarray:
        values: np.ndarray = ndimage.map_coordinates(
            a, coords, order=order, mode="constant", cval=0.0
        )
        return values.reshape(dem_shape)

    channels = np.stack(
        [sample(img3[..., k].astype(np.float64), 3) for k in range(img3.shape[2])], axis=2
    )
    valid = (img3 > 0).any(axis=2).astype(np.float64)
    support = ndimage.minimum_filter(valid, size=3)  # the cubic's neighbourhood
    covered = sample(support, 1) > 0.999
    saturated = (
        sample(ndimage.maximum_filter((img3 >= 255).any(axis=2).astype(np.float64), size=3), 1)
        > 0.0
    )
    return channels, covered, saturated & covered


def estimate_sun(
    photo_on_dem: np.ndarray,
    normals: np.ndarray,
    reliable: np.ndarray,
    *,
    ambient: float = PHOTO_AMBIENT,
) -> tuple[float, float]:
    """The sun of a registered photograph, fitted to its brightness.

    With the photo model, ``log photo = log(gain albedo) + log(shading(S))``; for an albedo
    independent of the terrain's orientation the variance of ``log photo - log shading(S)``
    over the reliable cells is smallest at the true sun. A grid search (15 x 10 degrees)
    then a Nelder-Mead refinement find it.

    Parameters
    ----------
    photo_on_dem : (H, W[, 3]) array
        The photograph resampled onto the DEM grid.
    normals : (H, W, 3) array
    reliable : (H, W) bool array
        Cells to fit: covered, unsaturated, on the terrain.
    ambient : float
        Ambient fraction of the photo model.

    Returns
    -------
    (azimuth, elevation) in degrees.
    """
    gray = to_gray(photo_on_dem)
    sel = np.asarray(reliable, bool) & (gray > 0)
    if sel.sum() < 100:
        raise SceneError("too few reliable photo cells to estimate the sun")
    step = max(1, int(math.sqrt(sel.sum() / 20000)))
    sub = np.zeros_like(sel)
    sub[::step, ::step] = True
    sel &= sub
    log_photo = np.log(gray[sel])
    n = np.asarray(normals, dtype=np.float64)[sel]

    def cost(az: float, el: float) -> float:
        return float(np.var(log_photo - np.log(shaded_relief(n, (az, el), ambient))))

    grid = [
        (cost(az, el), az, el)
        for az in np.arange(0.0, 360.0, 15.0)
        for el in np.arange(5.0, 90.0, 10.0)
    ]
    _, az0, el0 = min(grid)
    res = optimize.minimize(
        lambda v: cost(v[0], min(90.0, max(0.5, v[1]))),
        [az0, el0],
        method="Nelder-Mead",
        options={
            "xatol": 0.02,
            "fatol": 1e-10,
            "initial_simplex": [[az0, el0], [az0 + 10.0, el0], [az0, el0 + 7.0]],
        },
    )
    return float(res.x[0] % 360.0), float(min(90.0, max(0.5, res.x[1])))


def fill_from_neighbours(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Replace unknown cells by a Gaussian-weighted mean of known ones, widening as needed."""
    known = np.asarray(known, bool)
    if not known.any():
        raise SceneError("no reliable photo cell to fill the albedo from")
    out = values.copy()
    todo = ~known
    weight = known.astype(np.float64)
    sigma = 2.0
    while todo.any():
        den = ndimage.gaussian_filter(weight, sigma, mode="nearest")
        ok = todo & (den > 1e-3)
        if ok.any():
            for k in range(values.shape[2]):
                num = ndimage.gaussian_filter(values[..., k] * weight, sigma, mode="nearest")
                out[..., k][ok] = num[ok] / den[ok]
            todo &= ~ok
        sigma *= 2.0
    return out


def albedo_from_photo(
    photo: np.ndarray,
    normals: np.ndarray,
    mask: np.ndarray | None = None,
    sun: tuple[float, float] | None = None,
    *,
    gain: float = PHOTO_GAIN,
    ambient: float = PHOTO_AMBIENT,
    shadow_threshold: float = SHADOW_THRESHOLD,
) -> PhotoAlbedo:
    """Register a photograph to the DEM and deshade it into albedo on the DEM grid.

    Parameters
    ----------
    photo : (h, w, 3) uint8 array
        The aerial photograph; 0 in every channel = outside the picture.
    normals : (H, W, 3) array
        Unit DEM normals.
    mask : (H, W) bool array, optional
        Terrain cells (default: all).
    sun : (az, el), optional
        The photo's sun; estimated from the photo when None.
    gain, ambient : float
        The photo model (module docstring).
    shadow_threshold : float
        ``S . N`` below which a cell is self-shadowed (its albedo is then filled).

    Returns
    -------
    PhotoAlbedo

    Raises
    ------
    SceneError
        If the photo cannot be registered or has no usable pixel.
    """
    normals = np.asarray(normals, dtype=np.float64)
    dem_shape = normals.shape[:2]
    mask = np.ones(dem_shape, bool) if mask is None else np.asarray(mask, bool)
    img = np.asarray(photo)
    if img.ndim != 3 or img.shape[2] != 3:
        raise SceneError(f"photo must be an (h, w, 3) colour image, not {img.shape}")
    if not (gain > 0 and 0.0 <= ambient < 1.0):
        raise ValueError("photo gain must be > 0 and ambient in [0, 1)")

    reg = register_photo(img, normals, mask, sun, ambient=ambient)
    on_dem, covered, saturated = resample_to_dem(img, reg.transform, dem_shape)
    estimated = sun is None
    if estimated:
        sun = estimate_sun(on_dem, normals, covered & ~saturated & mask, ambient=ambient)
        reg = register_photo(img, normals, mask, sun, ambient=ambient, initial=reg.transform)
        on_dem, covered, saturated = resample_to_dem(img, reg.transform, dem_shape)
    assert sun is not None
    cos_i = normals @ sun_vector(*sun)
    shadowed = (cos_i < shadow_threshold) & covered & mask
    shading = ambient + (1.0 - ambient) * np.clip(cos_i, 0.0, 1.0)
    albedo = np.clip(on_dem / (255.0 * gain * shading[..., None]), 0.0, 1.0)
    known = covered & mask & ~shadowed & ~saturated
    albedo = np.clip(fill_from_neighbours(albedo, known), 0.0, 1.0)
    return PhotoAlbedo(
        albedo=albedo,
        registration=reg,
        sun=(float(sun[0]), float(sun[1])),
        sun_estimated=estimated,
        shadowed=shadowed,
        saturated=saturated,
        uncovered=~covered,
        fill=_FILL,
    )
