"""The exact shadow and sky-view reference, and how the reference renderer uses them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from station.physics.lighting import Lighting
from station.physics.reference import render_radiance
from station.physics.shadows import (
    SKY_SHARE,
    disc_fraction,
    sky_view_reference,
    sun_visibility,
)


@given(st.floats(-3, 3), st.floats(-3, 3))
def test_the_visible_share_of_the_disc_rises_with_the_sun(a, b):
    lo, hi = sorted((a, b))
    fa, fb = disc_fraction([lo, hi])
    assert 0.0 <= fa <= fb <= 1.0


def test_disc_fraction_ends():
    assert disc_fraction([-1.0, 0.0, 1.0]).tolist() == pytest.approx([0.0, 0.5, 1.0])


def test_flat_ground_is_lit_and_sees_the_whole_sky():
    z = np.zeros((12, 12))
    assert (sun_visibility(z, 30.0, 30.0, 123.0, 5.0) == 1.0).all()
    up = np.zeros((12, 12, 3))
    up[..., 2] = 1.0
    svf = sky_view_reference(z, 30.0, 30.0, up, azimuths=8)
    assert svf == pytest.approx(1.0, abs=1e-3)


def test_a_wall_shadows_the_ground_behind_it_from_a_low_sun_only():
    z = np.zeros((20, 10))
    z[2, :] = 100.0  # a wall 100 m high across row 2, 30 m cells; the sun in the north
    low = sun_visibility(z, 30.0, 30.0, 0.0, 10.0)
    high = sun_visibility(z, 30.0, 30.0, 0.0, 60.0)
    # 100 m at 10 degrees reaches 567 m = 18.9 cells behind the wall
    assert (low[4:18, 2:8] == 0.0).all()
    assert (high[6:, :] == 1.0).all()


def test_shadow_and_sky_light_in_the_radiance():
    n = np.zeros((1, 2, 3))
    n[..., 2] = 1.0
    light = Lighting.from_sun(0.0, 30.0)
    rad = render_radiance(
        n,
        None,
        np.zeros((1, 2)),
        np.ones((1, 2), bool),
        lighting=light,
        sun_visible=np.array([[0.0, 1.0]]),
        sky_view=np.array([[0.5, 1.0]]),
    )
    assert rad[0, 0, 0] == pytest.approx(SKY_SHARE * 0.5)
    assert rad[0, 1, 0] == pytest.approx((1 - SKY_SHARE) * 0.5 + SKY_SHARE)
