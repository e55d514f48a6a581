"""The paper's case 2, visibility alone (``shading=False``): equation (4) over ``I' = R_k``.

Device pixels against the float64 reference, the banks the plan loads (no orientation bank;
no albedo bank for a constant albedo), the wire cost of haze and sun changes, and the
extremes of visibility and albedo.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from datetime import UTC, datetime

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import commands as c
from protocol.commands import DisplayMode
from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import PlanError, compile_aspect
from station.compiler import luts as L
from station.compiler.metrics import error_stats
from station.compiler.program import Alternative
from station.controller import classify_change
from station.physics.atmosphere import DEFAULT_HORIZON

from .scenes import make_scene

DP = L.Datapath.of(get_profile("gmr270"))

SUN = dict(sun_azimuth=135.0, sun_elevation=35.0)
ORIENTATION_BANKS = {"orient", "nx", "ny", "nz", "n_hi", "n_lo"}
FIXTURE = HealthCheck.function_scoped_fixture  # the fixtures are factories, safe to share
# Measured on the 48 x 64 test scene (albedo banks exact, depth coded in 8 bits): rmse
# 0.05 .. 0.29 DN and max 0.57 DN, i.e. the rounding of the output to 8 bits (a nearly
# constant picture may reach 0.36 rmse by rounding alone); at most 2.6 % of the pixels
# differ by 1 DN from the correctly rounded reference (the depth coding, the haze product's
# 13-bit log step), none by more.
RMSE, MAX, OFF_BY_ONE = 0.4, 0.75, 0.03
CASES = [
    (albedo, vis, mono)
    for albedo in ("constant", "photo")
    for vis in (math.inf, 4.0, 0.3)
    for mono in (False, True)
]


def _visibility(**kw: object) -> Aspect:
    kw.setdefault("colour", (0.9, 0.8, 0.6))
    return Aspect(**SUN, shading=False, **kw)  # type: ignore[arg-type]


def _loaded_banks(st_) -> set[int]:
    return {x.bank for x in st_.link.commands if isinstance(x, c.LoadBank)}


def assert_fresh(st_, scene, station_for) -> None:
    """The incrementally updated picture is byte for byte what a fresh device shows."""
    fresh = station_for(scene, st_.profile.name, (st_.profile.height, st_.profile.width))
    fresh.apply(st_.aspect)
    np.testing.assert_array_equal(st_.link.read_frame(), fresh.link.read_frame())


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}-{'mono' if c[2] else 'rgb'}")
@pytest.mark.parametrize("coding", ["paper44", "pair88"])  # pair88 on gmr270: no pair needed
def test_pixels_against_the_reference_both_methods(coding, case, scene_for, station_for):
    albedo, vis, mono = case
    scene = scene_for(coding, photo=albedo == "photo", sky=True)
    frames = []
    for method in ("multipass", "cascade"):
        st_ = station_for(scene, "gmr270")
        rep = st_.apply(
            _visibility(visibility_km=vis, albedo=albedo, monochrome=mono, method=method)
        )
        frame, ref = st_.frame(), st_.reference()
        err = error_stats(frame, ref)
        assert err.rmse <= RMSE and err.max <= MAX, (case, method, err)
        off = np.abs(frame.astype(float) - np.rint(ref))
        assert off.max() <= 1.0 and (off > 0).mean() <= OFF_BY_ONE, (off > 0).mean()
        # no orientation bank in the plan, and none went over the wire
        assert not ORIENTATION_BANKS & set(rep.plan.banks), rep.plan.banks
        assert _loaded_banks(st_) == set(st_.program.banks)
        assert rep.plan.shading is False and list(rep.plan.evaluations) == (
            ["haze_table" if math.isfinite(vis) else "albedo_table"]
            if albedo == "constant"
            else [
                f"{'haze' if math.isfinite(vis) else 'albedo'}_{t}"
                for t in (("grey",) if mono else "rgb")
            ]
        )
        frames.append(np.asarray(st_.link.read_frame()))
    np.testing.assert_array_equal(frames[0], frames[1])


def test_the_picture_ignores_the_sun_and_differs_from_shading(scene_for, station_for):
    """The reference really is unshaded: a shaded aspect of the same scene differs a lot."""
    scene = scene_for("paper44", photo=True, sky=True)
    st_ = station_for(scene)
    aspect = _visibility(visibility_km=40.0, albedo="photo")
    st_.apply(aspect)
    unshaded = st_.frame()
    assert error_stats(unshaded, st_.reference(aspect.with_(shading=True))).rmse > 5.0
    low_sun = st_.reference(aspect.with_(sun_azimuth=10.0, sun_elevation=-20.0))
    np.testing.assert_array_equal(low_sun, st_.reference())


@pytest.mark.parametrize("vis", [math.inf, 5.0])
def test_constant_albedo_loads_only_the_depth_bank(vis, scene_for, station_for):
    scene = scene_for("linear3", photo=True)  # albedo and three orientation banks, unused
    st_ = station_for(scene)
    rep = st_.apply(_visibility(visibility_km=vis))
    assert set(rep.plan.banks) == {"depth"}
    assert rep.wire.banks == 1 and len(_loaded_banks(st_)) == 1
    assert rep.plan.passes == () and rep.plan.display.mode == DisplayMode.LIVE
    assert rep.plan.banks_used == 1
    photo = st_.apply(_visibility(visibility_km=vis, albedo="photo", monochrome=True))
    assert set(photo.plan.banks) == ({"albedo_g", "depth"} if math.isfinite(vis) else {"albedo_g"})


@pytest.mark.parametrize(
    ("albedo", "mono", "method", "passes"),
    [
        ("constant", False, "auto", 0),
        ("constant", True, "cascade", 0),
        ("photo", True, "multipass", 0),
        ("photo", False, "multipass", 3),
        ("photo", False, "cascade", 3),
    ],
)
def test_haze_change_resends_only_the_haze_luts(
    albedo, mono, method, passes, scene_for, station_for
):
    scene = scene_for("paper44", photo=albedo == "photo", sky=True)
    st_ = station_for(scene)
    aspect = _visibility(visibility_km=8.0, albedo=albedo, monochrome=mono, method=method)
    st_.apply(aspect)
    for vis in (40.0, 0.05, 1000.0, 3.0):
        n0 = len(st_.link.commands)
        rep = st_.apply(aspect.with_(visibility_km=vis))
        sent = st_.link.commands[n0:]
        assert rep.change == "haze"
        assert rep.wire.banks == 0 and rep.wire.luts > 0 and rep.wire.passes == passes
        # (the read-back of the new frame, and the link's STATUS: did anyone else change it?)
        kinds = {type(x) for x in sent} - {c.ReadFrame, c.Status}
        allowed = {c.LoadLut, c.Commit, c.TriggerPass}
        if len(st_.program.steps) > 1:  # three channels on two processors: one of them
            allowed |= {c.SetSelector, c.SetRouting}  # switches channel between the steps
            switched = {x.processor for x in sent if isinstance(x, c.SetSelector | c.SetRouting)}
            assert len(switched) <= 1
        assert kinds <= allowed, kinds
        if albedo == "constant":  # the depth -> radiance table: output LUTs only
            assert all(x.kind == c.LutKind.OUTPUT for x in sent if isinstance(x, c.LoadLut))
        assert_fresh(st_, scene, station_for)
        err = error_stats(st_.frame(), st_.reference())
        assert err.rmse <= RMSE and err.max <= MAX, (vis, err)


@pytest.mark.parametrize(
    ("albedo", "mono", "vis"),
    [("constant", False, 6.0), ("photo", False, 6.0), ("photo", True, math.inf)],
)
def test_sun_change_sends_nothing(albedo, mono, vis, scene_for, station_for):
    st_ = station_for(scene_for("palette", photo=albedo == "photo", sky=True))
    aspect = _visibility(visibility_km=vis, albedo=albedo, monochrome=mono)
    st_.apply(aspect)
    for az, el in ((300.0, 10.0), (20.0, -30.0), (180.0, 0.5)):
        n0 = len(st_.link.commands)
        rep = st_.apply(aspect.with_(sun_azimuth=az, sun_elevation=el))
        assert rep.change == "sun"
        assert rep.wire.bytes == 0 and rep.wire.luts == 0 and rep.wire.passes == 0
        assert all(isinstance(x, c.Status) for x in st_.link.commands[n0:])
    timed = Aspect(
        time=datetime(2024, 6, 21, 12, tzinfo=UTC),
        lat=36.7,
        lon=-84.4,
        visibility_km=vis,
        albedo=albedo,
        monochrome=mono,
        colour=(0.9, 0.8, 0.6),
        shading=False,
    )
    st_.apply(timed)
    for hour in (18, 23, 3):  # through sunset and night: still daylight haze, nothing sent
        rep = st_.apply(timed.with_(time=datetime(2024, 6, 21, hour, tzinfo=UTC)))
        assert rep.change == "time" and rep.wire.bytes == 0


def test_switching_shading_on_and_off(scene_for, station_for):
    scene = scene_for("paper44", photo=True, sky=True)
    st_ = station_for(scene)
    base = Aspect(**SUN, visibility_km=4.0, albedo="photo", monochrome=True)
    for aspect in (
        base,
        base.with_(shading=False),
        base.with_(shading=False, monochrome=False),
        base,
        base.with_(shading=False, albedo="constant"),
    ):
        rep = st_.apply(aspect)
        assert_fresh(st_, scene, station_for)
        err = error_stats(st_.frame(), st_.reference())
        assert err.max <= (MAX if not aspect.shading else 45.0), (aspect, err)
        assert ("orient" in rep.plan.banks) == aspect.shading
    assert classify_change(base, base.with_(shading=False)) == "shading"


visibility = st.one_of(st.just(math.inf), st.just(0.01), st.floats(0.01, 1000.0))
unit = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))


@settings(max_examples=30, deadline=None, suppress_health_check=[FIXTURE])
@given(
    vis=visibility,
    colour=st.one_of(st.tuples(unit, unit, unit), st.just(DEFAULT_HORIZON)),
    photo=st.booleans(),
    mono=st.booleans(),
)
def test_any_visibility_and_albedo_is_finite_and_exact(
    vis, colour, photo, mono, scene_for, station_for
):
    """10 m .. inf, albedo 0 .. 1 (and exactly the horizon radiance: I' - I00 = 0)."""
    scene = scene_for("paper44", photo=True, sky=True)  # albedo 0 (a road) and 1 (a corner)
    st_ = station_for(scene)
    aspect = _visibility(
        visibility_km=vis, colour=colour, monochrome=mono, albedo="photo" if photo else "constant"
    )
    st_.apply(aspect)
    ref = st_.reference()
    assert np.isfinite(ref).all()
    err = error_stats(st_.frame(), ref)
    assert err.max <= MAX, (aspect, err)
    for step in st_.program.steps:
        for cfg in step.processors.values():
            assert all(lut.dtype == np.int16 for lut in cfg.luts_in)
            assert cfg.luts_out.dtype == np.uint8


@pytest.mark.parametrize("z", [0.0, 3.912 / 5000.0, 3.912 / 50.0, 391.2])
def test_haze_luts_on_albedo_codes_guard_sign_and_zero(z):
    """``v = code/255 - I00`` crosses 0 (exactly at code 128): sign kept, zero exact."""
    v = np.arange(256) / 255.0 - 128 / 255.0
    depth = np.geomspace(50.0, 60000.0, 256)
    k = np.zeros(256, np.int8)
    reach = np.ones(256, bool)
    a, b, layout = L.haze_luts(DP, v, k, reach, depth, k, reach, z)
    r = DP.index(a[:, None].astype(int) + b[None, :].astype(int), layout.shift) + DP.lo
    got = layout.value(r)
    want = v[:, None] * np.exp(-z * depth[None, :])
    assert np.isfinite(got).all() and (r < DP.hi).all()  # no product reaches the sky entry
    assert np.abs(got - want).max() < 0.5 / 255  # below half a DN
    assert np.all(got[128] == 0.0)  # I' = I00: exactly the horizon
    big = np.abs(want) > 1e-3
    assert np.all(np.sign(got[big]) == np.sign(want[big]))


def test_program_has_no_orientation_bank_even_when_budget_is_tight(scene_for):
    """Colour photo haze: 3 albedo + depth + 3 display banks fit gmr270's 8."""
    prog = compile_aspect(
        scene_for("linear3", photo=True, sky=True),
        get_profile("gmr270").with_size(64, 64),
        _visibility(visibility_km=2.0, albedo="photo"),
    )
    assert set(prog.plan.banks) == {"albedo_r", "albedo_g", "albedo_b", "depth"}
    assert prog.plan.banks_used == 7 and len(prog.passes) == 3


def test_render_no_shading_option():
    from station.apps.render import aspect_from_args, register

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    register(sub)
    args = parser.parse_args(
        [
            "render",
            "--scene",
            "sample:x",
            "--out",
            "o.png",
            "--no-shading",
            "--visibility",
            "7",
            "--albedo",
            "photo",
        ]
    )
    aspect = aspect_from_args(args)  # no sun given: none needed
    assert aspect.shading is False and aspect.visibility_km == 7.0 and aspect.albedo == "photo"
    given_sun = aspect_from_args(
        parser.parse_args(
            [
                "render",
                "--scene",
                "s",
                "--out",
                "o.png",
                "--no-shading",
                "--sun-az",
                "10",
                "--sun-el",
                "20",
            ]
        )
    )
    assert given_sun.shading is False and given_sun.sun() == (10.0, 20.0)
    assert aspect_from_args(
        parser.parse_args(
            ["render", "--scene", "s", "--out", "o.png", "--sun-az", "1", "--sun-el", "2"]
        )
    ).shading
    with pytest.raises(ValueError):  # with shading the sun is still required
        aspect_from_args(parser.parse_args(["render", "--scene", "s", "--out", "o.png"]))
    assert "case 2" in sub.choices["render"].format_help()


def test_over_budget_says_what_would_fit():
    small = dataclasses.replace(get_profile("gmr270"), banks=5).with_size(64, 64)
    scene = make_scene("paper44", photo=True)
    with pytest.raises(PlanError, match="without shading") as info:
        compile_aspect(scene, small, _visibility(visibility_km=3.0, albedo="photo"))
    assert (info.value.banks_needed, info.value.banks_available) == (7, 5)
    # no orientation bank is read: another coding is no alternative
    assert info.value.alternatives == (Alternative.MONOCHROME, Alternative.EXTENDED_PROFILE)
    mono = compile_aspect(
        scene, small, _visibility(visibility_km=3.0, albedo="photo", monochrome=True)
    )
    assert mono.plan.banks_used == 2


def test_constant_albedo_without_depth_bank_reads_one_orientation_bank():
    """Only to tell terrain from sky (no haze); a bank pair cannot do that alone."""
    profile = get_profile("extended").with_size(64, 64)
    for coding, bank in (("paper44", "orient"), ("linear3", "nz")):
        scene = make_scene(coding, sky=True)
        scene = dataclasses.replace(
            scene, banks={k: v for k, v in scene.banks.items() if k != "depth"}
        )
        prog = compile_aspect(scene, profile, _visibility())
        assert set(prog.plan.banks) == {bank}
    scene = make_scene("pair88", sky=True)
    scene = dataclasses.replace(scene, banks={k: v for k, v in scene.banks.items() if k != "depth"})
    with pytest.raises(PlanError, match="marks the sky") as info:
        compile_aspect(scene, profile, _visibility())
    assert info.value.alternatives == (
        Alternative.DEPTH_BANK,
        Alternative.CODING_SINGLE,
        Alternative.CODING_LINEAR3,
    )
    compile_aspect(scene, profile, Aspect(**SUN))  # shading: the pair marks the sky itself


def test_aspect_json_and_with():
    a = _visibility(visibility_km=3.0)
    assert a.to_json()["shading"] is False
    assert a.with_(sun_azimuth=1.0).shading is False
    assert Aspect(**SUN).to_json()["shading"] is True
    assert a.lighting().direct == 1.0 and a.lighting().sky == 1.0
    assert a.lighting() == a.with_(sun_elevation=-40.0).lighting()
