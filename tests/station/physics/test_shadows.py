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


@given(
    st.integers(0, 2**16),
    st.floats(0.0, 360.0),
    st.sampled_from([-90.0, 0.0, 10.0]),
    st.sampled_from([0.0, 1.0 / 64]),
)
def test_the_compiled_march_is_the_plain_march(seed, azimuth, above, growth):
    from station.physics.shadows import horizon_reference

    z = np.random.default_rng(seed).normal(0.0, 30.0, (7, 9)).cumsum(axis=0)
    got = horizon_reference(z, 25.0, 25.0, azimuth, above=above, growth=growth)
    plain = [
        [_plain_point_horizon(z, 25.0, azimuth, above, growth, i, j) for j in range(9)]
        for i in range(7)
    ]
    np.testing.assert_allclose(got, plain, atol=1e-9)


def _plain_point_horizon(z, cell, azimuth, above, growth, r0, c0):
    """The march from one point (fractional row, column; bilinear height), plain Python."""
    import math

    from station.physics.shadows import R_EFF, START_CELLS, STEP_CELLS

    h, w = z.shape

    def height(r, c):
        ri, ci = min(max(int(math.floor(r)), 0), h - 2), min(max(int(math.floor(c)), 0), w - 2)
        fr, fc = r - ri, c - ci
        return (z[ri, ci] * (1 - fc) + z[ri, ci + 1] * fc) * (1 - fr) + (
            z[ri + 1, ci] * (1 - fc) + z[ri + 1, ci + 1] * fc
        ) * fr

    a = math.radians(azimuth)
    dr, dc = -math.cos(a) / cell, math.sin(a) / cell
    step = STEP_CELLS * cell
    near = 1.0 / max(abs(dr), abs(dc))
    floor = math.tan(math.radians(max(above, -89.0)))
    zp = height(r0, c0)
    best, t = -math.inf, START_CELLS * near - max(step, growth * START_CELLS * near)
    while True:
        t += max(step, growth * t)
        r, c = r0 + dr * t, c0 + dc * t
        if not (0 <= r <= h - 1 and 0 <= c <= w - 1):
            break
        if (z.max() - zp) / t - t / (2 * R_EFF) <= max(best, floor):
            break
        best = max(best, (height(r, c) - zp) / t - t / (2 * R_EFF))
    return math.degrees(math.atan(best)) if best > -math.inf else -90.0


@given(
    st.integers(0, 2**16),
    st.floats(0.0, 360.0),
    st.sampled_from([-90.0, 0.0, 10.0]),
    st.sampled_from([0.0, 1.0 / 64]),
)
def test_the_compiled_point_march_is_the_plain_march(seed, azimuth, above, growth):
    from station.physics.shadows import horizon_reference, horizon_reference_points

    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, 30.0, (7, 9)).cumsum(axis=0)
    rows, cols = rng.uniform(0, 6, 12), rng.uniform(0, 8, 12)
    got = horizon_reference_points(z, 25.0, 25.0, azimuth, rows, cols, above=above, growth=growth)
    plain = [
        _plain_point_horizon(z, 25.0, azimuth, above, growth, r, c)
        for r, c in zip(rows, cols, strict=True)
    ]
    np.testing.assert_allclose(got, plain, atol=1e-9)
    # on the cell centres the points' march is the cells' one
    r, c = np.mgrid[0:7, 0:9]
    cells = horizon_reference_points(z, 25.0, 25.0, azimuth, r.ravel(), c.ravel(), above=above)
    np.testing.assert_array_equal(
        cells, horizon_reference(z, 25.0, 25.0, azimuth, above=above).ravel()
    )


def test_point_references_of_a_wall():
    from station.physics.shadows import (
        sky_view_reference,
        sky_view_reference_points,
        sun_visibility_points,
    )

    z = np.zeros((20, 10))
    z[2, :] = 100.0
    vis = sun_visibility_points(z, 30.0, 30.0, 0.0, 10.0, [6.5, 1.0], [4.25, 4.0])
    assert vis.tolist() == [0.0, 1.0]  # 4.5 cells behind the wall, and in front of it
    up = np.zeros((20, 10, 3))
    up[..., 2] = 1.0
    grid = sky_view_reference(z, 30.0, 30.0, up, azimuths=8)
    pts = sky_view_reference_points(z, 30.0, 30.0, [5.0, 12.0], [3.0, 7.0], up[:2, 0], azimuths=8)
    np.testing.assert_allclose(pts, [grid[5, 3], grid[12, 7]], atol=1e-12)
