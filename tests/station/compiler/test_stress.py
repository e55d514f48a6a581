"""No NaN, no wrap-around, bounded error: for any sun (night too), haze 10 m .. inf, albedo
0 .. 1 (hypothesis over random aspects on a small scene)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import compile_aspect
from station.compiler import luts as L
from station.compiler.metrics import error_stats
from station.physics.tone import ToneCurve

FIXTURE = HealthCheck.function_scoped_fixture  # the fixtures are factories, safe to share
visibility = st.one_of(
    st.just(math.inf), st.just(0.01), st.floats(0.01, 500.0).map(lambda v: float(v))
)
unit = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))
aspects = st.builds(
    lambda az, el, vis, colour, photo, method: Aspect(
        sun_azimuth=az,
        sun_elevation=el,
        visibility_km=vis,
        colour=colour,
        albedo="photo" if photo else "constant",
        monochrome=True,
        method=method,
    ),
    st.floats(0.0, 360.0),
    st.one_of(st.floats(-90.0, 90.0), st.sampled_from([-3.0, 0.0, 1.0])),
    visibility,
    st.tuples(unit, unit, unit),
    st.booleans(),
    st.sampled_from(["cascade", "multipass"]),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[FIXTURE])
@given(aspect=aspects)
def test_any_aspect_is_finite_and_close_to_the_reference(aspect, scene_for, station_for):
    scene = scene_for("pair88", photo=True, sky=True)
    st_ = station_for(scene, "extended")
    st_.apply(aspect)
    frame = st_.frame()
    ref = st_.reference()
    assert np.isfinite(ref).all()
    err = error_stats(frame, ref)
    assert err.max <= 3.0, (aspect, err)


@settings(max_examples=40, deadline=None, suppress_health_check=[FIXTURE])
@given(aspect=aspects, gamma=st.sampled_from([1.0, 2.2]), gain=st.sampled_from([0.7, 1.0, 1.6]))
def test_program_luts_stay_in_range_and_guards_hold(aspect, gamma, gain, scene_for):
    scene = scene_for("paper44", photo=True, sky=True)
    prog = compile_aspect(
        scene, get_profile("gmr270").with_size(64, 64), aspect, ToneCurve(gain=gain, gamma=gamma)
    )
    for step in prog.steps:
        for cfg in step.processors.values():
            for lut in cfg.luts_in:
                assert lut.dtype == np.int16
            assert cfg.luts_out.dtype == np.uint8 and cfg.luts_out.shape == (3, 8192)
            # the zero guard (r = -4096) never shows anything brighter than the horizon
            if cfg.label.startswith("mult") and cfg.route.name == "DISPLAY":
                assert cfg.luts_out[0, 0] == 0


ALU16 = dataclasses.replace(get_profile("gmr270"), name="alu16", alu_bits=16)
DATAPATHS = [L.Datapath.of(get_profile("gmr270")), L.Datapath.of(ALU16)]


def _levels(dp: L.Datapath, a: np.ndarray, b: np.ndarray, shift: int) -> np.ndarray:
    """Every (code A, code B) sum through the device's datapath, as levels."""
    return dp.index(a[:, None].astype(int) + b[None, :].astype(int), shift) + dp.lo


def test_builders_clip_instead_of_wrapping():
    dp = DATAPATHS[0]
    huge = np.array([1e9, -1e9, np.nan, 0.5])
    assert dp.to_lut(huge).tolist() == [32767, -32768, 0, 0]
    assert L.to_uint8(np.array([300.0, -5.0, 254.6])).tolist() == [255, 0, 255]
    kinds = np.zeros(4, np.int8)
    sky = np.array([0, 0, 0, L.SKY], np.int8)
    a, b, layout = L.linear_luts(dp, huge, sky, huge, kinds, 4000.0)
    assert (_levels(dp, a, b, layout.shift)[3] == dp.hi).all()  # the sky stays distinct


@pytest.mark.parametrize("dp", DATAPATHS, ids=["gmr270", "alu16"])
def test_linear_sky_guard_holds_on_every_datapath(dp):
    """Shading 0..1 plus the offset: data inside the levels, a sky code saturates to hi."""
    va = np.linspace(0.0, 1.0, 256)
    ka = np.zeros(256, np.int8)
    ka[255] = L.SKY
    a, b, layout = L.linear_luts(
        dp, va, ka, np.zeros(256), np.zeros(256, np.int8), dp.shade_scale, dp.shade_offset
    )
    r = _levels(dp, a, b, layout.shift)[:, 0]
    assert r[255] == dp.hi and (r[:255] < dp.hi - 1).all() and (r[:255] > dp.lo).all()
    np.testing.assert_allclose(layout.value(r[:255]), va[:255], atol=1.0 / dp.shade_scale)


@pytest.mark.parametrize("dp", DATAPATHS, ids=["gmr270", "alu16"])
def test_log_guard_gives_exact_zero(dp):
    x = np.array([0.0, -0.2, 0.1, 1.0])
    k = np.zeros(4, np.int8)
    reach = np.ones(4, bool)
    a, b, layout = L.log_luts(dp, x, k, reach, x, k, reach)
    v = layout.value(_levels(dp, a, b, layout.shift))
    assert np.all(v[:2, :] == 0) and np.all(v[:, :2] == 0)  # zero or negative -> exactly 0
    np.testing.assert_allclose(v[2:, 2:], np.outer(x[2:], x[2:]), rtol=3e-3)


@pytest.mark.parametrize("dp", DATAPATHS, ids=["gmr270", "alu16"])
def test_haze_sign_ranges_do_not_collide(dp):
    v = np.linspace(-0.7, 0.3, 256)
    depth = np.geomspace(100.0, 50000.0, 256)
    k = np.zeros(256, np.int8)
    reach = np.ones(256, bool)
    z = 3.912 / 5000.0
    a, b, layout = L.haze_luts(dp, v, k, reach, depth, k, reach, z)
    got = layout.value(_levels(dp, a, b, layout.shift))
    want = v[:, None] * np.exp(-z * depth[None, :])
    # < 0.5 DN; a 16-bit ALU leaves the zero guard half the levels: bins twice as wide
    assert np.abs(got - want).max() < (2e-3 if dp.zero_top(dp.frac(2)) > dp.hi else 4e-3)
    assert np.all(np.sign(got[np.abs(want) > 1e-3]) == np.sign(want[np.abs(want) > 1e-3]))


@pytest.mark.parametrize("el", [-90.0, -18.0, -6.0, -0.5, 0.0, 0.3, 5.0])
def test_twilight_and_night_match_the_reference(el, scene_for, station_for):
    st_ = station_for(scene_for("pair88", sky=True), "extended")
    st_.apply(Aspect(sun_azimuth=250.0, sun_elevation=el, visibility_km=5.0))
    err = error_stats(st_.frame(), st_.reference())
    assert err.max <= 1.5, err


@pytest.mark.parametrize("el", [-2.0, 0.5, 30.0, 89.0])
def test_shading_output_luts_are_monotonic(el, scene_for):
    prog = compile_aspect(
        scene_for("palette"),
        get_profile("gmr270").with_size(64, 64),
        Aspect(sun_azimuth=10.0, sun_elevation=el, colour=(0.3, 0.7, 1.0)),
    )
    cfg = prog.steps[0].processors[0]
    data = cfg.luts_out[:, : 4095 + 4096]  # every result but the sky's
    assert np.all(np.diff(data.astype(int), axis=1) >= 0)  # brighter shading, brighter pixel
    dp = DATAPATHS[0]
    zero = dp.shade_offset - dp.lo  # entry of S.N = 0
    assert np.all(cfg.luts_out[:, : zero + 1] == 0)  # S.N <= 0: black, never wrapped to white
    top = zero + int(dp.shade_scale)
    assert np.all(cfg.luts_out[:, -2] == cfg.luts_out[:, top])  # clipped at 1


@settings(max_examples=12, deadline=None, suppress_health_check=[FIXTURE])
@given(
    seq=st.lists(
        st.builds(
            lambda az, el, vis, photo, mono, method: Aspect(
                sun_azimuth=az,
                sun_elevation=el,
                visibility_km=vis,
                albedo="photo" if photo else "constant",
                monochrome=mono,
                method=method,
            ),
            st.floats(0.0, 360.0),
            st.floats(-5.0, 90.0),
            st.sampled_from([math.inf, 0.5, 5.0, 50.0]),
            st.booleans(),
            st.booleans(),
            st.sampled_from(["auto", "cascade", "multipass"]),
        ),
        min_size=2,
        max_size=4,
    )
)
def test_incremental_updates_equal_a_fresh_device(seq, scene_for, station_for):
    """Whatever the sequence of aspects, sending only the difference gives the same bytes."""
    scene = scene_for("paper44", photo=True, sky=True)
    st_ = station_for(scene)
    for aspect in seq:
        st_.apply(aspect)
        fresh = station_for(scene)
        fresh.apply(aspect)
        np.testing.assert_array_equal(st_.link.read_frame(), fresh.link.read_frame())
