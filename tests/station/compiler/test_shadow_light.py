"""Cast shadows and sky light on the device: bytes both ways, the wire of a sun move, the
banks the planner loads, and the picture against the exact reference."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import make_scene, terrain

from protocol import commands as c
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


@pytest.mark.parametrize("skylight", [False, True])
def test_multipass_and_cascade_show_the_same_bytes(lit_scene, station_for, skylight):
    frames = []
    for method in ("cascade", "multipass"):
        st = station_for(lit_scene)
        aspect = LOW.with_(method=method, visibility_km=6.0, monochrome=True, skylight=skylight)
        report = st.apply(aspect)
        assert report.plan.method == method
        st.verify()
        frames.append(st.predicted_frame())
    np.testing.assert_array_equal(frames[0], frames[1])


@pytest.mark.parametrize("method", ["cascade", "multipass"])
def test_a_sun_move_within_a_bracket_sends_luts_only_and_the_next_bracket_one_bank(
    lit_scene, station_for, method
):
    st = station_for(lit_scene)
    shadows = LOW.with_(skylight=False, method=method)  # 292.5 .. 315: sectors 13 and 14 of 16
    first = st.apply(shadows)
    assert first.plan.shadow is not None and first.plan.shadow.bracket == (13, 14)
    slots = {b: first.plan.scene_banks[b] for b in ("horizon_14", "horizon_13")}
    within = st.apply(shadows.with_(sun_azimuth=306.0, sun_elevation=13.0)).wire
    assert within.banks == 0 and within.bytes <= 1024
    n0 = len(st.link.commands)
    across = st.apply(shadows.with_(sun_azimuth=320.0, sun_elevation=13.0))
    loads = [x for x in st.link.commands[n0:] if isinstance(x, c.LoadBank)]
    assert across.wire.banks == 1 and [x.bank for x in loads] == [slots["horizon_13"]]
    assert across.plan.shadow is not None and across.plan.shadow.bracket == (14, 15)
    assert across.plan.scene_banks["horizon_14"] == slots["horizon_14"]  # stays in its slot
    assert across.plan.scene_banks["horizon_15"] == slots["horizon_13"]
    st.verify()
    # with sky light too: three evaluations on two processors take two steps, still no bank
    sky = st.apply(shadows.with_(sun_azimuth=320.0, sun_elevation=13.0, skylight=True))
    assert sky.plan.steps == 2
    within = st.apply(shadows.with_(sun_azimuth=322.0, sun_elevation=14.0, skylight=True)).wire
    assert within.banks == 0
    st.verify()


def test_the_picture_follows_the_exact_reference(lit_scene, station_for):
    st = station_for(lit_scene)
    st.apply(LOW.with_(sun_azimuth=292.5))  # a sector's centre
    with_light = st.error()
    st.apply(Aspect(sun_azimuth=292.5, sun_elevation=12.0))
    without = st.error()
    assert with_light.rmse < 1.5 * without.rmse + 1.0


def test_no_horizon_bank_when_no_cell_can_be_shadowed(lit_scene):
    high = compile_aspect(lit_scene, get_profile("gmr270"), LOW.with_(sun_elevation=80.0))
    assert high.plan.shadow is not None and high.plan.shadow.banks is None
    assert not any(b.startswith("horizon_") for b in high.plan.scene_banks)
    assert "no horizon bank" in " ".join(high.plan.notes()) and high.sun_mask is None
    assert (high.sun_visible() == 1.0).all()
    low = compile_aspect(lit_scene, get_profile("gmr270"), LOW)
    assert sorted(b for b in low.plan.scene_banks if b.startswith("horizon_")) == [
        "horizon_13",
        "horizon_14",
    ]
    night = compile_aspect(lit_scene, get_profile("gmr270"), LOW.with_(sun_elevation=-8.0))
    assert night.plan.shadow is not None and night.plan.shadow.reason == "no direct light"
    plain = compile_aspect(lit_scene, get_profile("gmr270"), Aspect(sun_azimuth=1, sun_elevation=9))
    assert plain.plan.shadow is None and len(plain.plan.scene_banks) == 1


def test_a_sun_rising_above_every_horizon_or_sky_light_loads_no_horizon_bank(
    lit_scene, station_for
):
    st = station_for(lit_scene)
    st.apply(LOW.with_(skylight=False))
    high = st.apply(LOW.with_(skylight=False, sun_elevation=80.0))  # no horizon bank needed
    assert high.plan.shadow is not None and high.plan.shadow.banks is None
    assert high.wire.banks == 0  # the orientation bank keeps its device bank
    st.apply(LOW.with_(skylight=False))
    sky = st.apply(LOW)  # sky light on: the sky-view bank only, the horizon banks stay
    assert sky.wire.banks == 1 and sky.plan.scene_banks["horizon_14"] == 7  # gmr270's last
    st.verify()


def test_the_sun_is_above_both_sectors_horizons_or_it_needs_them(lit_scene):
    tops = [lit_scene.codings[f"horizon_{k:02d}"].top for k in (13, 14)]
    above = max(tops) + 1.0
    program = compile_aspect(lit_scene, get_profile("gmr270"), LOW.with_(sun_elevation=above))
    assert program.plan.shadow is not None and program.plan.shadow.banks is None
    assert max(tops) - min(tops) > 1.0  # 63.7 and 65.3 degrees
    between = 0.5 * (min(tops) + max(tops))  # above one sector's horizons only: both banks
    program = compile_aspect(lit_scene, get_profile("gmr270"), LOW.with_(sun_elevation=between))
    assert program.plan.shadow is not None and program.plan.shadow.banks is not None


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


def test_a_station_gives_a_sample_scene_its_horizon_banks_when_asked(station_for):
    from station.errors import SceneError
    from station.scene.bundle import build_scene
    from station.scene.horizon import has_horizon

    scene = build_scene("sample:jacksboro")  # not the shared one other tests give banks to
    st = station_for(scene, "gmr270", (512, 512))
    st.apply(LOW.with_(skylight=False, shadows=False))  # prepared without horizon banks
    assert not has_horizon(scene.banks)
    rep = st.apply(LOW.with_(skylight=False))  # the console's check box, a session's line
    assert has_horizon(scene.banks) and rep.plan.shadow is not None
    assert rep.plan.shadow.bank is not None
    # a scene whose DEM is not at hand says how to get the banks, in one line
    other = make_scene("paper44")
    st2 = station_for(other)
    with pytest.raises(SceneError, match="scene build --horizon") as err:
        st2.apply(LOW.with_(skylight=False))
    assert "\n" not in str(err.value)
