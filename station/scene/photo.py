"""Aerial photographs: a synthetic one with known truth, and deshading a photo into albedo.

The photo model (used both to make the synthetic photograph and to deshade a real one)::

    photo_k = 255 * gain * albedo_k * (ambient + (1 - ambient) * max(0, S . N))

``ambient`` (default 0.15) is the skylight a shadowed slope still receives, so shadows are
dark but not black; ``gain`` (default 2.2) is the exposure, high enough that the brightest
sunlit fields saturate at 255 as they do in real photographs. Deshading inverts this model,
so a real photograph needs these two numbers (calibration) for absolute albedo; the
relative albedo pattern does not depend on them.

``albedo_from_photo`` registers the photo to the DEM (``station.scene.registration``),
resamples it onto the DEM grid, estimates the photo's sun if it is not given (robustly, from
the log ratios of neighbouring cells, which field boundaries and roads do not dominate;
``sun_at_photo_time`` gives it from the acquisition time instead), and divides by the
shading. A registration whose correlation is below ``MIN_CORRELATION`` is refused unless
forced: its albedo would be the photo's shading, not the ground's.

Pixels whose albedo the photo cannot tell are flagged and filled from
their neighbours (normalised convolution, widening until every pixel is filled):
``shadowed`` (``S . N`` below ``shadow_threshold``: only the ambient light, too noisy),
``saturated`` (255 in any channel) and ``uncovered`` (outside the photo's footprint).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage, optimize
from skimage import data as skdata
from skimage.transform import resize, warp

from station.errors import SceneError
from station.physics.sun import sun_position, sun_vector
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
    "ALBEDO_KINDS",
    "MAX_SUN_UNCERTAINTY_DEG",
    "MIN_CORRELATION",
    "PHOTO_AMBIENT",
    "PHOTO_GAIN",
    "PhotoAlbedo",
    "SamplePhoto",
    "SunEstimate",
    "albedo_from_photo",
    "albedo_kind",
    "dem_place",
    "estimate_sun",
    "photo_sun_from_time",
    "read_photo",
    "sample_photo",
    "sun_at_photo_time",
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


#: The kinds of albedo :func:`albedo_kind` makes (the test photographs' and the benchmark's).
ALBEDO_KINDS: tuple[str, ...] = ("smooth", "textured", "fields", "roads")


def albedo_kind(shape: tuple[int, int], kind: str, seed: int = 0) -> np.ndarray:
    """A colour albedo (H, W, 3) of one kind, to test deshading against ground truth.

    - ``smooth``: slow variations (Gaussian-filtered noise, 20 px), 0.15..0.4;
    - ``textured``: :func:`texture_albedo` (grass), fine texture everywhere;
    - ``fields``: farmland, Voronoi parcels of about 25 px whose albedo spans 3x
      (0.12..0.36) with a gentle tint each, and 8% grain inside;
    - ``roads``: the same fields crossed by straight roads about 2 px wide (bright
      concrete 0.55 or dark asphalt 0.08): long edges across the relief.
    """
    if kind not in ALBEDO_KINDS:
        raise ValueError(f"albedo kind must be one of {', '.join(ALBEDO_KINDS)}, not {kind!r}")
    h, w = int(shape[0]), int(shape[1])
    rng = np.random.default_rng(seed)
    if kind == "textured":
        return texture_albedo((h, w), "grass")
    if kind == "smooth":
        noise = ndimage.gaussian_filter(rng.normal(0.0, 1.0, (h, w, 3)), (20.0, 20.0, 0.0))
        noise /= max(float(noise.std()), 1e-12)
        mix = 0.6 * noise[..., :1] + 0.4 * noise  # correlated but not proportional channels
        smooth: np.ndarray = np.clip(0.27 + 0.05 * mix, 0.15, 0.4)
        return smooth
    from scipy.spatial import cKDTree  # only the test photographs need it

    count = max(4, h * w // 625)
    centres = rng.uniform((0.0, 0.0), (h, w), (count, 2))
    rows, cols = np.indices((h, w))
    _, label = cKDTree(centres).query(np.column_stack([rows.ravel(), cols.ravel()]))
    label = label.reshape(h, w)
    base = np.exp(rng.uniform(math.log(0.12), math.log(0.36), count))
    tint = rng.uniform(0.85, 1.15, (count, 3))
    albedo = base[label][..., None] * tint[label]
    grain = ndimage.gaussian_filter(rng.normal(0.0, 1.0, (h, w)), 0.7)
    albedo *= (1.0 + 0.08 * grain / max(float(grain.std()), 1e-12))[..., None]
    if kind == "roads":
        for k in range(max(2, (h + w) // 100)):
            y0, x0 = rng.uniform((0.0, 0.0), (h, w))
            theta = rng.uniform(0.0, math.pi)
            across = np.abs((rows - y0) * math.cos(theta) - (cols - x0) * math.sin(theta))
            albedo[across < 1.0] = 0.55 if k % 2 == 0 else 0.08
    out: np.ndarray = np.clip(albedo, 0.02, 1.0)
    return out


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
    sun_uncertainty_deg : float or None
        Standard error of an estimated sun's direction (:class:`SunEstimate`); None when
        the sun was given.
    warnings : tuple of str
        One line each: a registration below :data:`MIN_CORRELATION` kept by ``force``, an
        estimated sun less certain than :data:`MAX_SUN_UNCERTAINTY_DEG`.
    """

    albedo: np.ndarray
    registration: Registration
    sun: tuple[float, float]
    sun_estimated: bool
    shadowed: np.ndarray
    saturated: np.ndarray
    uncovered: np.ndarray
    fill: str
    sun_uncertainty_deg: float | None = None
    warnings: tuple[str, ...] = ()

    @property
    def filled(self) -> np.ndarray:
        """Every cell whose albedo came from its neighbours rather than the photo."""
        filled: np.ndarray = self.shadowed | self.saturated | self.uncovered
        return filled

    def quality(self) -> dict[str, object]:
        """What a build reports of the deshading: the registration's fit and the sun."""
        reg = self.registration
        return {
            "correlation": float(reg.correlation),
            "residual": float(reg.residual),
            "sun": [float(v) for v in self.sun],
            "sun_estimated": bool(self.sun_estimated),
            "sun_uncertainty_deg": self.sun_uncertainty_deg,
            "filled_fraction": float(np.mean(self.filled)),
        }

    def summary(self) -> str:
        """One line of :meth:`quality` in the user's terms."""
        reg = self.registration
        sun = f"sun {self.sun[0]:.1f}, {self.sun[1]:.1f}"
        if self.sun_estimated:
            sun += f" estimated +-{self.sun_uncertainty_deg or 0.0:.1f} deg"
        return (
            f"photo registration correlation {reg.correlation:.2f}, residual "
            f"{reg.residual:.2f}; {sun}"
        )


#: A registration whose correlation (log photo against the shaded relief) is below this is
#: refused: on every albedo kind of :func:`albedo_kind` a right pose gives 0.45..0.9 and a
#: wrong one under 0.1.
MIN_CORRELATION = 0.3
#: An estimated sun less certain than this (degrees) is warned about.
MAX_SUN_UNCERTAINTY_DEG = 3.0


def sun_at_photo_time(
    when: datetime, lat: float, lon: float
) -> tuple[tuple[float, float], dict[str, object]]:
    """The sun of a photograph taken at ``when`` (naive = UTC) at ``lat``, ``lon``
    (:func:`~station.physics.sun.sun_position`), and what a build records of it.

    Raises
    ------
    SceneError
        For a time or place the sun model does not cover, or a sun below the horizon
        (a daylight photograph cannot have been taken then).
    """
    try:
        pos = sun_position(when, lat, lon)
    except ValueError as exc:
        raise SceneError(f"photo time: {exc}") from None
    stamp = when.isoformat()
    if pos.elevation <= 0.5:
        raise SceneError(
            f"photo time {stamp}: the sun is {pos.elevation:.1f} deg high at "
            f"{lat:.4f}, {lon:.4f}, so no daylight photograph was taken then "
            "(times without a zone are UTC)"
        )
    info: dict[str, object] = {"photo_time": stamp, "photo_place": [float(lat), float(lon)]}
    return (pos.azimuth, pos.elevation), info


def dem_place(meta: Mapping[str, object]) -> tuple[float | None, float | None]:
    """The latitude and longitude a DEM's metadata gives (centre), each None if unknown."""

    def number(key: str) -> float | None:
        v = meta.get(key)
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None

    lat, lon = number("latitude"), number("longitude")
    bounds = meta.get("bounds")
    if lon is None and isinstance(bounds, (list, tuple)) and len(bounds) == 4:
        lon = 0.5 * (float(bounds[0]) + float(bounds[2]))
    return lat, lon


def photo_sun_from_time(
    when: datetime,
    meta: Mapping[str, object],
    lat: float | None = None,
    lon: float | None = None,
) -> tuple[tuple[float, float], dict[str, object]]:
    """:func:`sun_at_photo_time` at ``lat``, ``lon``, or where the DEM says it is."""
    here = dem_place(meta)
    lat = here[0] if lat is None else lat
    lon = here[1] if lon is None else lon
    if lat is None or lon is None:
        missing = " and ".join(
            n for n, v in (("--photo-lat", lat), ("--photo-lon", lon)) if v is None
        )
        raise SceneError(f"photo time given but the DEM does not say where it is: give {missing}")
    return sun_at_photo_time(when, lat, lon)


_ROUNDS = 2  # alternations of sun and pose estimation when the sun is not given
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


@dataclass(frozen=True)
class SunEstimate:
    """A photograph's sun fitted to its shading, and how well the photo pins it down.

    Attributes
    ----------
    azimuth, elevation : float
        Degrees.
    uncertainty_deg : float
        Jackknife standard error of the sun direction (angle) over the photo's tiles: how
        much the estimate moves when one part of the photo is left out.
    cost : float
        Mean robust cost of the fit (0 = shading explains every gradient, 1 = none).
    """

    azimuth: float
    elevation: float
    uncertainty_deg: float
    cost: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.azimuth, self.elevation)):
            raise ValueError("an estimated sun must be finite")
        if not self.uncertainty_deg >= 0.0:
            raise ValueError("a sun's uncertainty must be >= 0")

    @property
    def sun(self) -> tuple[float, float]:
        return (self.azimuth, self.elevation)


class _GradientFit:
    """The robust gradient-domain fit of the sun (see :func:`estimate_sun`)."""

    def __init__(
        self, log_photo: np.ndarray, normals: np.ndarray, reliable: np.ndarray, ambient: float
    ) -> None:
        self.ambient = ambient
        pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        h, w = reliable.shape
        rows, cols = np.indices((h, w))
        for dy, dx in _PAIR_OFFSETS:
            a = (slice(0, h - dy), slice(0, w - dx))
            b = (slice(dy, h), slice(dx, w))
            ok = reliable[a] & reliable[b]
            pairs.append(
                (
                    (log_photo[b] - log_photo[a])[ok],
                    normals[a][ok],
                    normals[b][ok],
                    np.column_stack([rows[a][ok], cols[a][ok]]),
                )
            )
        self.d_photo = np.concatenate([p[0] for p in pairs])
        self.n0 = np.concatenate([p[1] for p in pairs])
        self.n1 = np.concatenate([p[2] for p in pairs])
        where = np.concatenate([p[3] for p in pairs])
        if self.d_photo.size > _MAX_PAIRS:
            pick = np.random.default_rng(0).choice(self.d_photo.size, _MAX_PAIRS, replace=False)
            pick.sort()
            self.d_photo, self.n0, self.n1 = self.d_photo[pick], self.n0[pick], self.n1[pick]
            where = where[pick]
        tile_r = np.minimum(where[:, 0] * _TILES // h, _TILES - 1)
        tile_c = np.minimum(where[:, 1] * _TILES // w, _TILES - 1)
        self.tile = tile_r * _TILES + tile_c
        self.scale = 1.0
        self.use(np.ones(self.d_photo.size, bool))

    def use(self, select: np.ndarray) -> None:
        """Fit only the selected pairs from now on."""
        self.d, self.m0, self.m1 = self.d_photo[select], self.n0[select], self.n1[select]

    def residual(self, sun: tuple[float, float]) -> np.ndarray:
        s = sun_vector(*sun)
        a = self.ambient
        l0 = np.log(a + (1.0 - a) * np.clip(self.m0 @ s, 0.0, 1.0))
        l1 = np.log(a + (1.0 - a) * np.clip(self.m1 @ s, 0.0, 1.0))
        out: np.ndarray = self.d - (l1 - l0)
        return out

    def cost(self, sun: tuple[float, float]) -> float:
        x = self.residual(sun) / self.scale
        return float(np.mean(x * x / (1.0 + x * x)))  # Geman-McClure: bounded, redescending

    def set_scale(self, sun: tuple[float, float] | None) -> None:
        """Scale the loss by the residual's robust spread at ``sun`` (None: of the photo's
        own log ratios, which no sun has shaped yet)."""
        r = self.d if sun is None else self.residual(sun)
        self.scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-4)

    def refine(
        self, start: tuple[float, float], step: tuple[float, float], xatol: float = 0.01
    ) -> tuple[float, float]:
        res = optimize.minimize(
            lambda v: self.cost((v[0], min(89.5, max(0.5, v[1])))),
            list(start),
            method="Nelder-Mead",
            options={
                "xatol": xatol,
                "fatol": 1e-9,
                "initial_simplex": [
                    list(start),
                    [start[0] + step[0], start[1]],
                    [start[0], start[1] + step[1]],
                ],
            },
        )
        return float(res.x[0] % 360.0), float(min(89.5, max(0.5, res.x[1])))


#: Cells whose log ratio is fitted: 3 apart, so the blur of resampling the photo (which
#: flattens the shading of next neighbours, i.e. raises the sun) matters little.
_PAIR_OFFSETS = ((0, 3), (3, 0))
_MAX_PAIRS = 40000
_GRID_PAIRS = 6000  # pairs the coarse grid search looks at
_TILES = 4  # the jackknife leaves out one of 4 x 4 tiles at a time


def estimate_sun(
    photo_on_dem: np.ndarray,
    normals: np.ndarray,
    reliable: np.ndarray,
    *,
    ambient: float = PHOTO_AMBIENT,
    start: tuple[float, float] | None = None,
) -> SunEstimate:
    """The sun of a registered photograph, fitted to its shading, robust to albedo edges.

    With the photo model, ``log photo = log(gain albedo) + log(shading(S))``: the log ratio
    of two neighbouring cells is the shading's log ratio plus the albedo's. Inside a field
    the albedo's is small (grain, noise); across a field boundary or a road it is large,
    but such pairs are few. So the sun is the one whose shading best explains the log
    ratios of neighbouring cells under a bounded, redescending loss (Geman-McClure, scaled
    by the median absolute residual), which gives the edges no say. A grid search
    (15 x 10 degrees, or around ``start``), then Nelder-Mead; the uncertainty is the
    jackknife over 4 x 4 tiles of the photo.

    Parameters
    ----------
    photo_on_dem : (H, W[, 3]) array
        The photograph resampled onto the DEM grid.
    normals : (H, W, 3) array
    reliable : (H, W) bool array
        Cells to fit: covered, unsaturated, on the terrain.
    ambient : float
        Ambient fraction of the photo model.
    start : (az, el), optional
        A sun close to the answer (searched within 30 degrees of it instead of everywhere).

    Returns
    -------
    SunEstimate

    Raises
    ------
    SceneError
        If too few reliable cells remain.
    """
    gray = to_gray(photo_on_dem)
    sel = np.asarray(reliable, bool) & (gray > 0)
    if sel.sum() < 100:
        raise SceneError("too few reliable photo cells to estimate the sun")
    log_photo = np.log(np.where(sel, np.maximum(gray, 1.0), 1.0))
    fit = _GradientFit(log_photo, np.asarray(normals, dtype=np.float64), sel, ambient)
    if start is None:
        grid = [
            (float(az), float(el))
            for az in np.arange(0.0, 360.0, 15.0)
            for el in np.arange(5.0, 90.0, 10.0)
        ]
    else:
        grid = [
            (start[0] + daz, float(el))
            for daz in np.arange(-30.0, 31.0, 10.0)
            for el in np.arange(5.0, 90.0, 10.0)
        ]
    every = np.ones(fit.d_photo.size, bool)
    fit.use(np.arange(fit.d_photo.size) % max(1, fit.d_photo.size // _GRID_PAIRS) == 0)
    fit.set_scale(None)
    best = min(grid, key=fit.cost)
    fit.use(every)
    fit.set_scale(best)
    sun = fit.refine(best, (10.0, 7.0))
    fit.set_scale(sun)
    sun = fit.refine(sun, (2.0, 2.0))
    cost = fit.cost(sun)
    # Jackknife over the tiles: refit without each one in turn.
    leave_out = []
    v = sun_vector(*sun)
    for k in range(_TILES * _TILES):
        keep = fit.tile != k
        if keep.sum() < 50 or keep.all():
            continue
        fit.use(keep)
        s = fit.refine(sun, (1.0, 1.0), xatol=0.05)
        leave_out.append(math.degrees(math.acos(min(1.0, float(sun_vector(*s) @ v)))))
    n = len(leave_out)
    spread = math.sqrt((n - 1) / n * float(np.sum(np.square(leave_out)))) if n > 1 else 90.0
    return SunEstimate(sun[0], sun[1], spread, cost)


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
    min_correlation: float = MIN_CORRELATION,
    force: bool = False,
) -> PhotoAlbedo:
    """Register a photograph to the DEM and deshade it into albedo on the DEM grid.

    Without a sun, the pose is found under the best of the generic suns
    (:func:`~station.scene.registration.register_photo`), then the sun given that pose
    (:func:`estimate_sun`), then the pose again given that sun, and so on twice.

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
    min_correlation : float
        The registration's correlation below which the photo is refused.
    force : bool
        Keep a registration below ``min_correlation`` (with a warning) instead.

    Returns
    -------
    PhotoAlbedo

    Raises
    ------
    SceneError
        If the photo cannot be registered, registers below ``min_correlation`` (unless
        ``force``) or has no usable pixel.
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
    estimate: SunEstimate | None = None
    if estimated:
        for _ in range(_ROUNDS):  # sun given the pose, then the pose given the sun
            estimate = estimate_sun(
                on_dem,
                normals,
                covered & ~saturated & mask,
                ambient=ambient,
                start=None if estimate is None else estimate.sun,
            )
            reg = register_photo(
                img, normals, mask, estimate.sun, ambient=ambient, initial=reg.transform
            )
            on_dem, covered, saturated = resample_to_dem(img, reg.transform, dem_shape)
        sun = estimate.sun if estimate is not None else None
    assert sun is not None
    warnings = []
    if reg.correlation < min_correlation:
        how = (
            f"sun {sun[0]:.1f}, {sun[1]:.1f} estimated"
            if estimated
            else f"with the given sun {sun[0]:.1f}, {sun[1]:.1f}"
        )
        line = (
            f"the photo registers poorly to the DEM: correlation {reg.correlation:.2f} < "
            f"{min_correlation:g} (residual {reg.residual:.2f}, {how}), so its albedo "
            "would be wrong"
        )
        if not force:
            hint = "give the photo's sun (--photo-sun or --photo-time) or " if estimated else ""
            raise SceneError(f"{line}; {hint}use --force to build anyway")
        warnings.append(line + " (kept: --force)")
    if estimate is not None and estimate.uncertainty_deg > MAX_SUN_UNCERTAINTY_DEG:
        warnings.append(
            f"the photo's sun {sun[0]:.1f}, {sun[1]:.1f} is uncertain by "
            f"{estimate.uncertainty_deg:.1f} deg; give --photo-sun or --photo-time"
        )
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
        sun_uncertainty_deg=None if estimate is None else estimate.uncertainty_deg,
        warnings=tuple(warnings),
    )
