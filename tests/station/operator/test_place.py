"""A scene's place from its bundle's georeferencing, and the model's place from its scene."""

from __future__ import annotations

import copy
from collections.abc import Iterator
from pathlib import Path

import pytest

from station.aspect import Aspect
from station.operator.events import OperatorEvent, SceneLoaded
from station.operator.mapping import DEFAULT_PLACE
from station.operator.model import OperatorModel
from station.operator.place import scene_place
from station.scene.bundle import SceneBundle, build_scene, load_scene
from station.transport.connect import DeviceConnection

from ..device_link import DeviceLink

START = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "small.npz"
    build_scene("synthetic:64x48:1").save(path)
    return path


def _with_dem(scene: SceneBundle, dem: dict[str, object]) -> SceneBundle:
    other = copy.copy(scene)
    other.meta = {**scene.meta, "dem": dem}
    return other


def test_the_sample_is_where_its_grid_says() -> None:
    lat, lon = scene_place(load_scene("sample:jacksboro")) or (0.0, 0.0)
    assert lat == pytest.approx(36.5896, abs=1e-3) and lon == pytest.approx(-84.2458, abs=1e-3)


def test_longitude_from_bounds_or_origin(synthetic: Path) -> None:
    scene = SceneBundle.load(synthetic)
    bounds = {"crs": "geographic", "latitude": 47.0, "bounds": [7.0, 46.5, 8.0, 47.5]}
    assert scene_place(_with_dem(scene, bounds)) == pytest.approx((47.0, 7.5))
    origin = {"crs": "geographic", "latitude": -33.9, "origin": [18.0, -33.5],
              "cell_deg": [0.01, 0.01], "shape": [80, 100]}  # fmt: skip
    assert scene_place(_with_dem(scene, origin)) == pytest.approx((-33.9, 18.5))


def test_no_place_for_projected_or_unlocated_grids(synthetic: Path) -> None:
    scene = SceneBundle.load(synthetic)
    assert scene_place(scene) is None  # synthetic: no georeferencing
    assert scene_place(_with_dem(scene, {"crs": "projected", "latitude": 46.0})) is None
    assert scene_place(_with_dem(scene, {"crs": "geographic", "latitude": 46.0})) is None
    assert scene_place(_with_dem(scene, {"crs": "geographic", "latitude": "x"})) is None


@pytest.fixture
def device() -> Iterator[DeviceLink]:
    link = DeviceLink()
    yield link
    link.close()


def test_the_model_starts_at_the_scene_and_moves_with_a_new_one(
    device: DeviceLink, synthetic: Path
) -> None:
    scene = SceneBundle.load(synthetic)
    alps = _with_dem(scene, {"crs": "geographic", "latitude": 46.5, "longitude": 8.0})
    m = OperatorModel(DeviceConnection(device), alps, START, settle_s=0.05)
    loaded: list[OperatorEvent] = []
    try:
        assert m.state.place == (46.5, 8.0)
        m.subscribe(loaded.append)
        m.open_scene(_with_dem(scene, {"crs": "geographic", "latitude": -20.0, "longitude": 30.0}))
        assert m.wait_idle()
        assert any(isinstance(e, SceneLoaded) for e in loaded)
        assert m.state.place == (-20.0, 30.0)
        m.open_scene(scene)  # no place: keep the last one
        assert m.wait_idle()
        assert m.state.place == (-20.0, 30.0)
    finally:
        m.close()
    fixed = OperatorModel(DeviceConnection(device), scene, START, settle_s=0.05)
    try:
        assert fixed.state.place == DEFAULT_PLACE
    finally:
        fixed.close()
