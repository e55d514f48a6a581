"""The sunlit evaluation: the horizon interpolated between two sector banks through LUTs.

Its input LUTs and the ALU give the share of the sun's disc that the float model
(``bracket_visibility``) gives, for every horizon, sun and weight; the codes far from the
sun do not follow a sun move; and on a small scene the device's mask at an azimuth midway
between two sector centres is closer to the exact march than the nearest sector's bank.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import make_scene, terrain

from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import compile_aspect
from station.compiler import luts as L
from station.compiler.metrics import wrong_side_share
from station.physics.shadows import (
    BRACKET_CLIP_DEG,
    BRACKET_MIN_UNIT,
    SUN_RADIUS_DEG,
    bracket_visibility,
    disc_fraction,
    sun_visibility,
)
from station.scene.horizon import add_horizon, sector_bank

DP = L.Datapath.of(get_profile("gmr270"))
NORMAL = np.zeros(256, dtype=np.int8)
#: 256 horizon angles (degrees) of one bank's codes: uniform, or bunched near one angle.
HORIZON = st.builds(
    lambda seed, spread: (
        np.random.default_rng(seed).uniform(-5.0, 40.0, 256) * spread + (1.0 - spread) * 12.0
    ),
    st.integers(0, 2**32 - 1),
    st.sampled_from([1.0, 0.1, 0.01]),
)


def _share(ha: np.ndarray, hb: np.ndarray, el: float, w: float) -> np.ndarray:
    """The share of the disc at codes (i, i) as the ALU and the layout produce it."""
    a, b, layout = L.sunlit_luts(DP, ha, NORMAL, hb, NORMAL, el, w)
    r = DP.index(a.astype(np.int64) + b, layout.shift) + DP.lo
    return layout.value(r)


@settings(max_examples=60, deadline=None)
@given(HORIZON, HORIZON, st.floats(0.0, 30.0), st.floats(0.0, 1.0))
def test_the_luts_compute_the_float_model(ha, hb, el, w) -> None:
    want = bracket_visibility(ha, hb, w, el)
    # a level of the sum (1/32 of the unit) and the rounding are at most 0.04 of the share
    np.testing.assert_allclose(_share(ha, hb, el, w), want, atol=0.04)


@settings(max_examples=60, deadline=None)
@given(HORIZON, st.floats(2.0, 30.0), st.floats(-1.0, 1.0), st.floats(BRACKET_MIN_UNIT, 0.5))
def test_codes_far_from_the_sun_do_not_follow_a_sun_move(h, el, d_el, w) -> None:
    w2 = min(w + 0.2, 0.5)
    one = L.sunlit_luts(DP, h, NORMAL, h, NORMAL, el, w)
    two = L.sunlit_luts(DP, h, NORMAL, h, NORMAL, el + d_el, w2)
    # path B holds the smaller weight: its horizon alone, whatever the weights
    far = np.abs(h - el) > BRACKET_CLIP_DEG + abs(d_el)
    np.testing.assert_array_equal(one[1][far], two[1][far])
    # path A is clipped outside a band of T n / (1 - w) degrees around the sun (n = w here)
    far_a = np.abs(h - el) > BRACKET_CLIP_DEG * w2 / (1 - w2) + abs(d_el) + 1e-9
    np.testing.assert_array_equal(one[0][far_a], two[0][far_a])


def test_a_sunlit_sum_is_the_exact_interpolation_where_nothing_is_clipped() -> None:
    ha, hb = np.full(256, 10.1), np.full(256, 9.8)
    w = 0.3
    exact = disc_fraction((10.0 - ((1 - w) * ha + w * hb)) / SUN_RADIUS_DEG)
    np.testing.assert_allclose(bracket_visibility(ha, hb, w, 10.0), exact)
    np.testing.assert_allclose(_share(ha, hb, 10.0, w), exact, atol=0.04)


@pytest.fixture(scope="module")
def ridges():
    scene = make_scene("paper44", h=64, w=64)
    scene.meta["geometry"] = {"view": "plan", "cell": [30.0, 30.0]}
    add_horizon(scene, terrain(64, 64), sectors=16)
    return scene


def test_the_device_mask_midway_between_centres_follows_the_exact_march(ridges) -> None:
    z = ridges.attributes.elevation
    mask = ridges.attributes.mask
    az, el = 13.5 * 22.5, 12.0  # midway between the centres of sectors 13 and 14 of 16
    program = compile_aspect(
        ridges, get_profile("gmr270"), Aspect(sun_azimuth=az, sun_elevation=el, shadows=True)
    )
    plan = program.plan.shadow
    assert plan is not None and plan.banks == (sector_bank(14), sector_bank(13))
    assert plan.weight == pytest.approx(0.5)
    exact = sun_visibility(z, 30.0, 30.0, az, el)
    device = wrong_side_share(program.sun_visible(), exact, mask)
    nearest = ridges.codings[sector_bank(13)].values()[np.asarray(ridges.banks[sector_bank(13)])]
    one_bank = wrong_side_share(disc_fraction((el - nearest) / SUN_RADIUS_DEG), exact, mask)
    assert device <= 0.05 and device < 0.7 * one_bank, (device, one_bank)


def test_the_device_mask_is_the_float_model_of_its_banks(ridges) -> None:
    az, el = 100.0, 12.0
    program = compile_aspect(
        ridges, get_profile("gmr270"), Aspect(sun_azimuth=az, sun_elevation=el, shadows=True)
    )
    plan = program.plan.shadow
    assert plan is not None and plan.banks is not None and plan.bracket == (4, 5)
    ha, hb = (ridges.codings[b].values()[np.asarray(ridges.banks[b])] for b in plan.banks)
    w_b = plan.weight if plan.banks[1] == sector_bank(5) else 1.0 - plan.weight
    model = bracket_visibility(ha, hb, w_b, el)
    np.testing.assert_allclose(program.sun_visible(), model, atol=0.05)
    assert "horizon banks horizon_04 and horizon_05" in " ".join(program.plan.notes())
    assert f"weight {plan.weight:.3f}" in " ".join(program.plan.notes())


@pytest.mark.parametrize("skylight", [False, True])
def test_linear3_reads_the_shading_and_the_sunlit_share_both_ways(station_for, skylight) -> None:
    scene = make_scene("linear3")
    scene.meta["geometry"] = {"view": "plan", "cell": [30.0, 30.0]}
    add_horizon(scene, terrain(), sectors=8)
    aspect = Aspect(sun_azimuth=200.0, sun_elevation=15.0, shadows=True, skylight=skylight)
    frames = []
    for method in ("cascade", "multipass"):
        st = station_for(scene)
        report = st.apply(aspect.with_(method=method, monochrome=True))
        # the shadow evaluation reads two others: final by a bank, sunlit by either way
        assert report.plan.evaluations[:4] == ("sunlit", "partial", "final", "shadow")
        st.verify()
        frames.append(st.predicted_frame())
    np.testing.assert_array_equal(frames[0], frames[1])


@pytest.mark.integration
def test_a_bracket_change_loads_one_bank_over_a_pty(ridges) -> None:
    from station.controller import Station
    from station.transport.device_process import DeviceProcess
    from station.transport.link import Link

    low = Aspect(sun_azimuth=300.0, sun_elevation=12.0, shadows=True)  # sectors 13 and 14
    bank = ridges.shape[0] * ridges.shape[1]
    with (
        DeviceProcess.start(timing="fast", extra_args=("--size", "64x64")) as proc,
        Link.open(proc.port, timeout=5.0) as link,
    ):
        st = Station(link, ridges)
        st.apply(low)
        sent = []
        for az, el in ((306.0, 13.0), (320.0, 13.0)):  # within the bracket, then the next
            before = link.stats.bytes_sent
            report = st.apply(low.with_(sun_azimuth=az, sun_elevation=el))
            sent.append((report.wire.banks, link.stats.bytes_sent - before))
        st.verify()
    (banks_within, within), (banks_across, across) = sent
    assert banks_within == 0 and within <= 1024
    assert banks_across == 1 and bank < across <= bank + 1024
