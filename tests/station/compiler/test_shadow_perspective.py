"""Cast shadows and sky light in a perspective view: the banks per pixel, the device's
shadow mask against the exact reference marched from each pixel's point of the DEM."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import compile_aspect
from station.compiler.metrics import wrong_side_share
from station.errors import SceneError
from station.scene.bundle import SceneBundle, build_scene
from station.scene.grid import Dem
from station.scene.horizon import add_horizon, ground_points, has_horizon, reference_light

#: The sun low in the north, behind the ridge (a sector centre).
LOW = Aspect(sun_azimuth=0.0, sun_elevation=10.0, shadows=True, skylight=True)


def _ridge() -> Dem:
    """40 x 40 cells of 30 m, gently rolling, with a ridge 120 m high from row 8 in the west
    to row 20 in the east: a 10 degree sun from the north throws its shadow 680 m (23 cells)
    south of it. Oblique, so that no row of the picture runs along the shadow's edge."""
    rows, cols = np.mgrid[0:40, 0:40].astype(float)
    z = 5.0 * np.sin(cols / 5.0) + 3.0 * np.cos(rows / 7.0)
    z += 120.0 * np.exp(-(((rows - 8.0 - 0.3 * cols) / 1.5) ** 2))
    return Dem(z, np.zeros(z.shape, bool), 30.0, 30.0, {"source": "ridge"})


@pytest.fixture(scope="module")
def ridge_scene() -> SceneBundle:
    scene = build_scene(_ridge(), view="perspective", size=(64, 48))
    add_horizon(scene, _ridge().elevation, sectors=8)
    return scene


def test_the_banks_are_per_pixel_and_their_dem_is_kept(ridge_scene, tmp_path):
    assert has_horizon(ridge_scene.banks) and ridge_scene.banks["horizon_00"].shape == (48, 64)
    assert ridge_scene.meta["horizon"]["dem_shape"] == [40, 40]
    assert ridge_scene.attributes.elevation is None and ridge_scene.dem_elevation is not None
    back = SceneBundle.load(ridge_scene.save(tmp_path / "p.scene"))
    np.testing.assert_array_equal(back.dem_elevation, ridge_scene.dem_elevation)
    np.testing.assert_array_equal(back.banks["horizon_03"], ridge_scene.banks["horizon_03"])
    assert back.codings["skyview"] == ridge_scene.codings["skyview"]
    vis, svf = reference_light(back, LOW)  # the reference of the loaded file, from its DEM
    ref_vis, ref_svf = reference_light(ridge_scene, LOW)
    np.testing.assert_array_equal(vis, ref_vis)
    np.testing.assert_array_equal(svf, ref_svf)


def test_the_device_shows_the_shadow_behind_the_ridge_as_the_reference(ridge_scene):
    program = compile_aspect(ridge_scene, get_profile("gmr270"), LOW.with_(skylight=False))
    device = program.sun_visible()
    vis, _ = reference_light(ridge_scene, LOW.with_(skylight=False))
    assert vis is not None
    z, rows, cols, pix = ground_points(ridge_scene)
    behind = rows - (8.0 + 0.3 * cols)  # cells south of the crest
    south = (behind > 3.0) & (behind < 15.0)  # the ground the ridge shades
    north = behind < -4.0  # in front of it: lit
    assert south.any() and north.any()
    d = device.ravel()[pix]
    assert (d[south] < 0.5).mean() > 0.9 and (d[north] >= 0.5).mean() > 0.95
    assert (vis.ravel()[pix][south] < 0.5).mean() > 0.9
    share = wrong_side_share(device, vis, ridge_scene.attributes.mask)
    assert share < 0.015  # 1 %: an 8-sector scene of 64 x 48 pixels (plan view: 0.75 %)


def test_the_picture_with_shadows_and_sky_light_follows_the_reference(ridge_scene, station_for):
    st = station_for(ridge_scene)
    st.apply(LOW)
    st.verify()
    with_light = st.error()
    st.apply(LOW.with_(shadows=False, skylight=False))
    without = st.error()
    assert with_light.rmse < 1.5 * without.rmse + 1.0


def test_a_perspective_file_without_its_dem_says_how_to_get_one(tmp_path):
    scene = build_scene(_ridge(), view="perspective", size=(32, 24))
    with pytest.raises(SceneError, match="scene build --horizon"):
        add_horizon(scene)  # neither the DEM nor a sample to read it from
    with pytest.raises(SceneError, match="does not give the scene's picture"):
        add_horizon(scene, _ridge().elevation + 1000.0, sectors=8)  # above the eye: unseen
    assert not has_horizon(scene.banks)
