"""Deshading test photographs of every albedo kind, with the sun given and estimated.

The photographs are made here (``albedo_kind`` + ``synthetic_photo``) on a 120 x 150 crop of
the Jacksboro DEM, each with its own sun and pose, so the truth is known.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from station.errors import SceneError
from station.physics.sun import sun_position, sun_vector
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.photo import (
    ALBEDO_KINDS,
    MIN_CORRELATION,
    PhotoAlbedo,
    SunEstimate,
    albedo_from_photo,
    albedo_kind,
    dem_place,
    photo_sun_from_time,
    sun_at_photo_time,
    synthetic_photo,
)
from station.scene.registration import PhotoTransform

POSES = {  # kind: (sun, pose)
    "smooth": ((250.0, 30.0), PhotoTransform((-3.3, 2.1), -4.0, 0.97)),
    "textured": ((60.0, 45.0), PhotoTransform((2.0, 3.5), 1.5, 1.01)),
    "fields": ((160.0, 35.0), PhotoTransform((4.2, -3.1), 3.0, 1.03)),
    "roads": ((320.0, 25.0), PhotoTransform((-1.5, -4.0), -2.0, 0.99)),
}


@pytest.fixture(scope="module")
def normals() -> np.ndarray:
    dem = load_dem("sample:jacksboro")
    n = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    return np.ascontiguousarray(n[110:230, 130:280])


def _photo(kind: str, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sun, t = POSES[kind]
    albedo = albedo_kind(normals.shape[:2], kind, seed=3)
    photo = synthetic_photo(normals, albedo, sun, t.shift, t.rotation_deg, t.scale, 2.0, 5)
    return photo, albedo


def _median_error(result: PhotoAlbedo, truth: np.ndarray) -> float:
    ok = ~result.filled
    return float(np.median(np.abs(result.albedo - truth)[ok] / truth[ok]))


def _angle(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.degrees(math.acos(min(1.0, float(sun_vector(*a) @ sun_vector(*b)))))


def test_albedo_kinds_are_plausible() -> None:
    for kind in ALBEDO_KINDS:
        a = albedo_kind((60, 80), kind, seed=1)
        assert a.shape == (60, 80, 3) and 0.0 < a.min() and a.max() <= 1.0
        np.testing.assert_array_equal(a, albedo_kind((60, 80), kind, seed=1))
    fields = albedo_kind((100, 100), "fields")[..., 0]
    assert 2.0 < np.percentile(fields, 98) / np.percentile(fields, 2) < 5.0  # about 3x
    roads = albedo_kind((100, 100), "roads")
    assert ((roads == 0.55).all(axis=2)).mean() > 0.01  # the concrete roads are there
    with pytest.raises(ValueError, match="albedo kind"):
        albedo_kind((10, 10), "marble")


@pytest.mark.parametrize("kind", ALBEDO_KINDS)
def test_the_sun_and_pose_are_found_on_every_albedo_kind(kind: str, normals: np.ndarray) -> None:
    photo, truth = _photo(kind, normals)
    sun, pose = POSES[kind]
    known = albedo_from_photo(photo, normals, sun=sun)
    blind = albedo_from_photo(photo, normals)
    assert blind.sun_estimated and not known.sun_estimated
    assert known.sun_uncertainty_deg is None and blind.sun_uncertainty_deg is not None
    assert _angle(blind.sun, sun) < 5.0
    for result in (known, blind):
        reg = result.registration
        assert math.hypot(reg.shift[0] - pose.shift[0], reg.shift[1] - pose.shift[1]) < 1.0
        assert abs(reg.rotation_deg - pose.rotation_deg) < 0.5
        assert abs(reg.scale - pose.scale) < 0.01
        assert reg.correlation > MIN_CORRELATION and not result.warnings
    assert _median_error(known, truth) < 0.05
    # Within 1.5x of the sun-given error, except on fine texture everywhere (grass), whose
    # dense albedo gradients bias the elevation by a degree or two.
    ratio = 2.5 if kind == "textured" else 1.5
    assert _median_error(blind, truth) < ratio * _median_error(known, truth)


def test_a_photo_of_elsewhere_is_refused_unless_forced(normals: np.ndarray) -> None:
    dem = load_dem("synthetic:150x120:7")
    other = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    photo = synthetic_photo(other, albedo_kind((120, 150), "fields"), (160.0, 35.0), seed=2)
    with pytest.raises(SceneError, match=r"registers poorly.*correlation.*--force"):
        albedo_from_photo(photo, normals, sun=(160.0, 35.0))
    kept = albedo_from_photo(photo, normals, sun=(160.0, 35.0), force=True)
    assert len(kept.warnings) == 1 and "--force" in kept.warnings[0]
    q = kept.quality()
    assert q["correlation"] == kept.registration.correlation < MIN_CORRELATION
    assert q["sun_estimated"] is False and q["sun_uncertainty_deg"] is None


def test_the_sun_of_a_photo_time() -> None:
    when = datetime(2024, 4, 20, 16, 0, tzinfo=UTC)
    sun, info = sun_at_photo_time(when, 36.59, -84.25)
    pos = sun_position(when, 36.59, -84.25)
    assert sun == (pos.azimuth, pos.elevation)
    assert info == {"photo_time": "2024-04-20T16:00:00+00:00", "photo_place": [36.59, -84.25]}
    with pytest.raises(SceneError, match="sun is .* high"):
        sun_at_photo_time(datetime(2024, 4, 20, 4, 0, tzinfo=UTC), 36.59, -84.25)  # night
    with pytest.raises(SceneError, match="photo time"):
        sun_at_photo_time(datetime(1850, 1, 1), 0.0, 0.0)
    meta = {"latitude": 36.59, "bounds": [-84.4, 36.4, -84.1, 36.7]}
    lat, lon = dem_place(meta)
    assert lat == 36.59 and lon == pytest.approx(-84.25)
    assert photo_sun_from_time(when, meta)[0] == pytest.approx(sun, abs=0.05)
    assert photo_sun_from_time(when, {}, 36.59, -84.25)[0] == sun
    with pytest.raises(SceneError, match="--photo-lon"):
        photo_sun_from_time(when, {"latitude": 36.59})


def test_sun_estimate_validates() -> None:
    assert SunEstimate(10.0, 20.0, 0.5, 0.3).sun == (10.0, 20.0)
    with pytest.raises(ValueError):
        SunEstimate(math.nan, 20.0, 0.5, 0.3)
    with pytest.raises(ValueError):
        SunEstimate(10.0, 20.0, -1.0, 0.3)
