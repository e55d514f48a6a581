"""Cast shadows and sky light on the device: bytes both ways, the wire of a sun move, the
banks the planner loads, and the picture against the exact reference."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import make_scene, terrain

from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import compile_aspect
from station.errors import PlanError
from station.scene.horizon import add_horizon

LOW = Aspect(sun_azimuth=300.0, sun_elevation=12.0, shadows=True, skylight=True)


@pytest.fixture(scope="module")
def lit_scene():
    scene = make_scene("paper44")
    scene.meta["geometry"] = {"view": "plan", "cell": [30.0, 30.0]}
    add_horizon(scene, terrain(), sectors=16)
    return scene


def test_multipass_and_cascade_show_the_same_bytes(lit_scene, station_for):
    frames = []
    for method in ("cascade", "multipass"):
        st = station_for(lit_scene)
        report = st.apply(LOW.with_(method=method, visibility_km=6.0, monochrome=True))
        assert report.plan.method == method
        st.verify()
        frames.append(st.predicted_frame())
    np.testing.assert_array_equal(frames[0], frames[1])


def test_a_sun_move_within_a_sector_sends_luts_only_and_the_next_sector_one_bank(
    lit_scene, station_for
):
    st = station_for(lit_scene)
    st.apply(LOW)
    within = st.apply(LOW.with_(sun_azimuth=302.0, sun_elevation=13.0)).wire
    assert within.banks == 0 and within.bytes <= 1024
    across = st.apply(LOW.with_(sun_azimuth=320.0, sun_elevation=13.0)).wire
    assert across.banks == 1
    st.verify()


def test_the_picture_follows_the_exact_reference(lit_scene, station_for):
    st = station_for(lit_scene)
    st.apply(LOW.with_(sun_azimuth=292.5))  # a sector centre
    with_light = st.error()
    st.apply(Aspect(sun_azimuth=292.5, sun_elevation=12.0))
    without = st.error()
    assert with_light.rmse < 1.5 * without.rmse + 1.0


def test_no_horizon_bank_when_no_cell_can_be_shadowed(lit_scene):
    high = compile_aspect(lit_scene, get_profile("gmr270"), LOW.with_(sun_elevation=80.0))
    assert high.plan.shadow is not None and high.plan.shadow.bank is None
    assert not any(b.startswith("horizon_") for b in high.plan.scene_banks)
    assert "no horizon bank" in " ".join(high.plan.notes())
    low = compile_aspect(lit_scene, get_profile("gmr270"), LOW)
    assert sum(b.startswith("horizon_") for b in low.plan.scene_banks) == 1
    plain = compile_aspect(lit_scene, get_profile("gmr270"), Aspect(sun_azimuth=1, sun_elevation=9))
    assert plain.plan.shadow is None and len(plain.plan.scene_banks) == 1


def test_a_scene_without_horizon_banks_says_how_to_get_them():
    with pytest.raises(PlanError, match="--horizon"):
        compile_aspect(make_scene("paper44"), get_profile("gmr270"), LOW)


def test_the_budget_says_what_fits(lit_scene):
    scene = make_scene("paper44", photo=True)
    scene.meta["geometry"] = {"view": "plan", "cell": [30.0, 30.0]}
    add_horizon(scene, terrain(), sectors=8)
    with pytest.raises(PlanError, match="would fit") as exc:
        compile_aspect(scene, get_profile("gmr270"), LOW.with_(albedo="photo", visibility_km=5.0))
    assert "no shadows or sky light" in str(exc.value) or "monochrome" in str(exc.value)


def test_a_shadow_or_sky_light_toggle_is_named_as_such():
    from station.controller import classify_change

    plain = LOW.with_(shadows=False, skylight=False)
    assert classify_change(plain, LOW.with_(skylight=False)) == "shadows"
    assert classify_change(plain, LOW.with_(shadows=False)) == "skylight"
    assert classify_change(plain, LOW.with_(sun_azimuth=301.0)) == "sun+shadows+skylight"
