"""Registration of a synthetic aerial photograph to the Jacksboro DEM against known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from station.errors import SceneError
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.photo import sample_photo, synthetic_photo, texture_albedo
from station.scene.registration import PhotoTransform, Registration, register_photo


@pytest.fixture(scope="module")
def normals() -> np.ndarray:
    dem = load_dem("sample:jacksboro")
    return horn_normals(dem.elevation, dem.cell_x, dem.cell_y)


def _assert_close(
    reg: Registration,
    truth: PhotoTransform,
    shift_px: float = 0.5,
    rotation_deg: float = 0.5,
    scale: float = 0.005,
) -> None:
    dy, dx = reg.shift
    assert math.hypot(dy - truth.shift[0], dx - truth.shift[1]) < shift_px
    assert abs(reg.rotation_deg - truth.rotation_deg) < rotation_deg
    assert abs(reg.scale - truth.scale) < scale


def test_sample_photo_registers_with_its_sun(normals: np.ndarray) -> None:
    sample = sample_photo("jacksboro")
    reg = register_photo(sample.image, normals, sun=sample.sun)
    _assert_close(reg, sample.transform)
    assert reg.sun == sample.sun
    assert 0.0 < reg.residual < 1.0 and reg.correlation > 0.5
    assert reg.residual == pytest.approx(math.sqrt(2 * (1 - reg.correlation)))


@pytest.mark.parametrize(
    "truth, sun, texture, blind",
    [
        (PhotoTransform((-6.2, 4.4), -3.0, 0.96), (210.0, 30.0), "gravel", True),
        (PhotoTransform((0.7, 0.3), 0.0, 1.0), (60.0, 35.0), "brick", False),
    ],
)
def test_other_poses(
    normals: np.ndarray, truth: PhotoTransform, sun: tuple[float, float], texture: str, blind: bool
) -> None:
    albedo = texture_albedo(normals.shape[:2], texture)
    photo = synthetic_photo(
        normals, albedo, sun, truth.shift, truth.rotation_deg, truth.scale, noise=2.0, seed=3
    )
    _assert_close(register_photo(photo, normals, sun=sun), truth)
    if blind:
        # A generic sun: the pose is found, biased a little by the wrong shading (the
        # deshading re-registers with the estimated sun, see test_photo.py).
        reg = register_photo(photo, normals)
        _assert_close(reg, truth, shift_px=2.0, rotation_deg=1.0, scale=0.01)
        assert abs((reg.sun[0] - sun[0] + 180.0) % 360.0 - 180.0) <= 45.0


def test_refinement_recovers_from_a_poor_guess(normals: np.ndarray) -> None:
    sample = sample_photo()
    t = sample.transform
    guess = PhotoTransform(
        (t.shift[0] + 3.0, t.shift[1] - 2.0), t.rotation_deg + 2.0, t.scale * 1.02
    )
    _assert_close(register_photo(sample.image, normals, sun=sample.sun, initial=guess), t)


def test_transform_convention() -> None:
    tf = PhotoTransform((2.0, -3.0), 90.0, 2.0).to_skimage((11, 21))
    centre = np.array([[10.0, 5.0]])
    np.testing.assert_allclose(tf(centre), [[7.0, 7.0]])  # centre moves by (dx, dy)
    # One column to the east of the centre turns clockwise on screen: to below it.
    np.testing.assert_allclose(tf(centre + [1.0, 0.0]), [[7.0, 9.0]], atol=1e-12)
    with pytest.raises(ValueError):
        PhotoTransform(scale=0.0)


def test_bad_photos(normals: np.ndarray) -> None:
    with pytest.raises(SceneError):
        register_photo(np.zeros((100, 100, 3), np.uint8), normals)
    with pytest.raises(SceneError):
        register_photo(np.ones((8, 8, 3), np.uint8), normals)
    with pytest.raises(SceneError):
        register_photo(np.ones((100, 100, 3), np.uint8), normals[..., :2])
