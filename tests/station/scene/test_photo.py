"""Synthetic photograph, built-in sample, sun estimation and deshading against known albedo."""

from __future__ import annotations

import numpy as np
import pytest

from station.errors import SceneError
from station.physics.sun import sun_vector
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.photo import (
    PHOTO_AMBIENT,
    PHOTO_GAIN,
    PhotoAlbedo,
    albedo_from_photo,
    fill_from_neighbours,
    sample_photo,
    synthetic_photo,
    texture_albedo,
)


@pytest.fixture(scope="module")
def normals() -> np.ndarray:
    dem = load_dem("sample:jacksboro")
    return horn_normals(dem.elevation, dem.cell_x, dem.cell_y)


@pytest.fixture(scope="module")
def deshaded(normals: np.ndarray) -> PhotoAlbedo:
    sample = sample_photo()
    return albedo_from_photo(sample.image, normals, sun=sample.sun)


@pytest.fixture(scope="module")
def low_sun(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A photo with a low sun: many self-shadowed slopes, gravel albedo, another pose."""
    albedo = texture_albedo(normals.shape[:2], "gravel")
    photo = synthetic_photo(
        normals, albedo, (300.0, 12.0), (-2.3, 1.7), -1.5, 0.98, noise=2.0, seed=7
    )
    return photo, albedo


def _median_rel_error(result: PhotoAlbedo, truth: np.ndarray) -> float:
    ok = ~result.filled
    return float(np.median(np.abs(result.albedo - truth)[ok] / truth[ok]))


def test_synthetic_photo_follows_the_documented_model(normals: np.ndarray) -> None:
    albedo = texture_albedo(normals.shape[:2])
    photo = synthetic_photo(normals, albedo, (135.0, 40.0), noise=0.0)
    shade = PHOTO_AMBIENT + (1 - PHOTO_AMBIENT) * np.clip(normals @ sun_vector(135, 40), 0, 1)
    expected = np.clip(np.rint(255 * PHOTO_GAIN * albedo * shade[..., None]), 1, 255)
    assert photo.dtype == np.uint8 and photo.shape == albedo.shape
    assert np.abs(photo.astype(float) - expected).max() <= 1.0
    turned = synthetic_photo(normals, albedo, (135.0, 40.0), rotation_deg=10.0, noise=2.0)
    corners = turned[[0, 0, -1, -1], [0, -1, 0, -1]]
    assert np.all(corners == 0)  # outside the DEM's footprint: no data
    assert (turned == 255).any()  # the exposure saturates the brightest fields


def test_texture_albedo_is_plausible_colour() -> None:
    albedo = texture_albedo((120, 150), "brick")
    assert albedo.shape == (120, 150, 3)
    assert albedo.min() >= 0.1 and albedo.max() <= 0.6
    means = albedo.reshape(-1, 3).mean(axis=0)
    assert len(set(np.round(means, 3))) == 3
    assert np.corrcoef(albedo[..., 0].ravel(), albedo[..., 2].ravel())[0, 1] < 0.99
    with pytest.raises(ValueError):
        texture_albedo((10, 10), "marble")


def test_sample_photo_is_deterministic_cached_and_read_only() -> None:
    a, b = sample_photo("jacksboro"), sample_photo()
    assert a is b
    assert a.image.shape == a.truth_albedo.shape and a.image.dtype == np.uint8
    assert a.sun == (135.0, 40.0)
    assert not a.image.flags.writeable
    assert a.transform.rotation_deg != 0.0 and a.transform.shift != (0.0, 0.0)
    with pytest.raises(SceneError):
        sample_photo("matterhorn")


def test_deshading_recovers_the_albedo(deshaded: PhotoAlbedo) -> None:
    truth = sample_photo().truth_albedo
    assert deshaded.albedo.shape == truth.shape
    assert np.all(np.isfinite(deshaded.albedo))
    assert deshaded.albedo.min() >= 0.0 and deshaded.albedo.max() <= 1.0
    assert _median_rel_error(deshaded, truth) < 0.05
    assert deshaded.saturated.any() and deshaded.uncovered.any()
    assert not deshaded.sun_estimated and deshaded.sun == sample_photo().sun
    # Filled cells are plausible too (from their neighbours), if less exact.
    filled = deshaded.saturated & ~deshaded.uncovered
    assert np.median(np.abs(deshaded.albedo - truth)[filled] / truth[filled]) < 0.25


def test_saturated_cells_are_flagged_where_the_photo_clips(
    deshaded: PhotoAlbedo, normals: np.ndarray
) -> None:
    truth = sample_photo().truth_albedo
    shade = PHOTO_AMBIENT + (1 - PHOTO_AMBIENT) * np.clip(normals @ sun_vector(135, 40), 0, 1)
    clipping = (255 * PHOTO_GAIN * truth * shade[..., None] > 262).any(axis=2)
    clipping &= ~deshaded.uncovered
    assert clipping.any()
    assert deshaded.saturated[clipping].mean() > 0.95


def test_shadows_are_flagged_and_filled_and_the_sun_is_estimated(
    low_sun: tuple[np.ndarray, np.ndarray], normals: np.ndarray
) -> None:
    photo, truth = low_sun
    known = albedo_from_photo(photo, normals, sun=(300.0, 12.0))
    cos_i = normals @ sun_vector(300.0, 12.0)
    np.testing.assert_array_equal(known.shadowed, (cos_i < 0.1) & ~known.uncovered)
    assert known.shadowed.mean() > 0.2
    assert _median_rel_error(known, truth) < 0.05
    blind = albedo_from_photo(photo, normals)
    assert blind.sun_estimated
    az, el = blind.sun
    assert abs((az - 300.0 + 180.0) % 360.0 - 180.0) < 3.0 and abs(el - 12.0) < 3.0
    assert _median_rel_error(blind, truth) < 0.05
    reg = blind.registration
    assert abs(reg.rotation_deg + 1.5) < 0.5 and abs(reg.scale - 0.98) < 0.005
    assert np.hypot(reg.shift[0] + 2.3, reg.shift[1] - 1.7) < 0.5


def test_fill_from_neighbours() -> None:
    values = np.zeros((20, 30, 3))
    values[..., 0] = 0.4
    values[..., 1] = np.linspace(0.1, 0.5, 30)[None, :]
    known = np.ones((20, 30), bool)
    known[5:15, 10:20] = False
    values[~known] = 9.0  # must not leak into the result
    out = fill_from_neighbours(values, known)
    assert np.all(np.isfinite(out)) and out.max() < 1.0
    np.testing.assert_allclose(out[..., 0], 0.4)
    np.testing.assert_array_equal(out[known], values[known])
    with pytest.raises(SceneError):
        fill_from_neighbours(values, np.zeros((20, 30), bool))


def test_bad_inputs(normals: np.ndarray) -> None:
    with pytest.raises(SceneError):
        albedo_from_photo(np.ones((50, 50), np.uint8), normals)
    with pytest.raises(ValueError):
        synthetic_photo(normals, np.zeros((3, 3, 3)))
