"""The reference of the paper's case 2, visibility alone: ``I' = R`` hazed by equation (4)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.reference import render_radiance, render_reference
from station.physics.tone import ToneCurve


class Scene(NamedTuple):
    """The renderer's four arrays, in its argument order."""

    normals: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def _scene(shape: tuple[int, int] = (6, 7), seed: int = 3) -> Scene:
    """Tilted terrain (NaN normals off the terrain), a sky row and a nodata hole."""
    rng = np.random.default_rng(seed)
    n = rng.normal(size=shape + (3,))
    n[..., 2] = np.abs(n[..., 2]) + 0.3
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    mask = np.ones(shape, bool)
    mask[0] = False
    mask[2, 4] = False
    n[~mask] = np.nan
    albedo = rng.uniform(0, 1, shape + (3,))
    albedo[1, :2] = 0.0
    albedo[1, 2:4] = 1.0
    return Scene(normals=n, albedo=albedo, depth=rng.uniform(10.0, 40000.0, shape), mask=mask)


def test_without_haze_the_picture_is_the_albedo() -> None:
    s = _scene()
    light = Lighting.from_sun(135.0, 5.0)  # a low sun: shading would darken most pixels
    out = render_reference(*s, lighting=light, tone=ToneCurve(), shading=False)
    m = s.mask
    np.testing.assert_allclose(out[m], 255.0 * s.albedo[m], rtol=1e-13, atol=1e-12)
    assert np.all(out[~m] == 0.0)  # clear sky stays black
    const = render_reference(
        s.normals,
        None,
        s.depth,
        s.mask,
        lighting=light,
        tone=ToneCurve(),
        constant_albedo=(0.2, 0.5, 0.9),
        shading=False,
    )
    np.testing.assert_allclose(const[m], np.broadcast_to([51.0, 127.5, 229.5], const[m].shape))


@pytest.mark.parametrize("visibility", [0.01, 0.5, 10.0, 300.0])
def test_equation_4_over_the_unshaded_albedo(visibility: float) -> None:
    s = _scene()
    atm = Atmosphere.from_visibility(visibility)
    light = Lighting.from_sun(250.0, -3.0)  # twilight: the sky scale still applies
    out = render_radiance(*s, lighting=light, atmosphere=atm, shading=False)
    h = np.asarray(atm.horizon) * light.sky
    t = np.exp(-np.asarray(atm.scattering) * s.depth[..., None])
    expected = h + (s.albedo - h) * t
    m = s.mask
    np.testing.assert_allclose(out[m], expected[m], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out[~m], np.broadcast_to(h, out[~m].shape), rtol=1e-12)


def test_the_sun_does_not_matter_without_shading() -> None:
    s = _scene()
    atm = Atmosphere.from_visibility(3.0)
    a, b, c = (
        render_reference(*s, lighting=light, atmosphere=atm, tone=ToneCurve(), shading=False)
        for light in (
            Lighting.from_sun(10.0, 60.0),
            Lighting.from_sun(200.0, 15.0),
            Lighting(sun=np.array([0.0, 0.0, 1.0]), direct=0.3),
        )
    )
    # (``direct`` is a sun term too)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_shading_true_is_the_default_and_unchanged() -> None:
    s = _scene()
    light, atm = Lighting.from_sun(135.0, 40.0), Atmosphere.from_visibility(5.0)
    default = render_reference(*s, lighting=light, atmosphere=atm, tone=ToneCurve(gamma=2.2))
    explicit = render_reference(
        *s, lighting=light, atmosphere=atm, tone=ToneCurve(gamma=2.2), shading=True
    )
    np.testing.assert_array_equal(default, explicit)
    cos_i = np.clip(np.nan_to_num(s.normals @ light.sun), 0, None)
    lit = np.where(s.mask[..., None], s.albedo * cos_i[..., None], 0.0)
    h = np.asarray(atm.horizon) * light.sky
    rad = h + (lit - h) * np.exp(-np.asarray(atm.scattering) * s.depth[..., None])
    np.testing.assert_allclose(default[s.mask], ToneCurve(gamma=2.2).apply(rad)[s.mask], rtol=1e-12)
    assert not np.array_equal(
        default,
        render_reference(
            *s, lighting=light, atmosphere=atm, tone=ToneCurve(gamma=2.2), shading=False
        ),
    )


@settings(max_examples=40, deadline=None)
@given(
    vis=st.one_of(st.floats(0.01, 1e4), st.just(math.inf)),
    albedo=st.tuples(*(st.floats(0.0, 1.0),) * 3),
    depth=st.floats(0.0, 1e6),
)
def test_finite_and_between_albedo_and_horizon(
    vis: float, albedo: tuple[float, float, float], depth: float
) -> None:
    s = Scene(
        normals=np.array([[[0.0, 0.0, 1.0]]]),
        albedo=np.array([[albedo]]),
        depth=np.array([[depth]]),
        mask=np.ones((1, 1), bool),
    )
    atm = Atmosphere.from_visibility(vis)
    out = render_radiance(*s, lighting=Lighting.from_sun(0.0, 45.0), atmosphere=atm, shading=False)[
        0, 0
    ]
    assert np.all(np.isfinite(out))
    h = np.asarray(atm.horizon)
    lo, hi = np.minimum(albedo, h), np.maximum(albedo, h)
    assert np.all(out >= lo - 1e-12) and np.all(out <= hi + 1e-12)
