"""The float64 reference renderer: equations (3)-(5), the sky rule, stability, monotonicity."""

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
    """The renderer's four arrays, in its argument order: ``render_reference(*scene, ...)``."""

    normals: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def _scene(shape: tuple[int, int] = (6, 7), seed: int = 0) -> Scene:
    """Random tilted terrain with a sky row and a nodata hole."""
    rng = np.random.default_rng(seed)
    n = rng.normal(size=shape + (3,))
    n[..., 2] = np.abs(n[..., 2]) + 0.3
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    mask = np.ones(shape, bool)
    mask[0] = False
    mask[3, 3] = False
    n[~mask] = np.nan  # whatever lies off the terrain must not leak
    return Scene(
        normals=n,
        albedo=rng.uniform(0, 1, shape + (3,)),
        depth=rng.uniform(100.0, 30000.0, shape),
        mask=mask,
    )


def test_equation_3_exact() -> None:
    s = _scene()
    light = Lighting.from_sun(135.0, 40.0)
    out = render_reference(*s, lighting=light, tone=ToneCurve())
    cos_i = np.clip(np.nan_to_num(s.normals @ light.sun), 0, None)
    expected = 255.0 * np.clip(s.albedo * cos_i[..., None], 0, 1)
    m = s.mask
    np.testing.assert_allclose(out[m], expected[m], rtol=1e-13, atol=1e-12)
    assert np.all(out[~m] == 0.0)  # clear sky is black
    clear = render_reference(*s, lighting=light, atmosphere=Atmosphere.clear(), tone=ToneCurve())
    np.testing.assert_array_equal(out, clear)


def test_equation_4_exact_and_sky_rule() -> None:
    s = _scene()
    light = Lighting.from_sun(250.0, -3.0)  # twilight: no direct light, dimmed sky
    atm = Atmosphere.from_visibility(8.0)
    rad = render_radiance(*s, lighting=light, atmosphere=atm)
    h = np.array(atm.horizon) * light.sky
    trans = np.exp(-np.array(atm.scattering) * s.depth[..., None])
    cos_i = np.clip(np.nan_to_num(s.normals @ light.sun), 0, None)
    lit = s.albedo * light.direct * cos_i[..., None]
    expected = h + (lit - h) * trans
    np.testing.assert_allclose(rad[s.mask], expected[s.mask], rtol=1e-12)
    np.testing.assert_allclose(rad[~s.mask], np.broadcast_to(h, rad[~s.mask].shape), rtol=1e-15)


def test_constant_albedo_and_tone() -> None:
    s = _scene()
    light = Lighting.from_sun(90.0, 60.0)
    tone = ToneCurve(gain=1.5, gamma=2.2)
    a = render_reference(
        s.normals, None, s.depth, s.mask, lighting=light, tone=tone, constant_albedo=(0.2, 0.4, 0.6)
    )
    s2 = s._replace(albedo=np.broadcast_to([0.2, 0.4, 0.6], s.albedo.shape))
    np.testing.assert_array_equal(a, render_reference(*s2, lighting=light, tone=tone))
    white = render_reference(s.normals, None, s.depth, s.mask, lighting=light, tone=tone)
    np.testing.assert_array_equal(
        white,
        render_reference(*s._replace(albedo=np.ones_like(s.albedo)), lighting=light, tone=tone),
    )
    with pytest.raises(ValueError, match="not both"):  # an albedo array and a constant
        render_reference(*s, lighting=light, tone=tone, constant_albedo=(0.2, 0.4, 0.6))


visibilities = st.one_of(st.floats(0.01, 1000.0), st.just(math.inf))
suns = st.tuples(st.floats(-720.0, 720.0), st.floats(-90.0, 90.0))


@settings(max_examples=60, deadline=None)
@given(suns, visibilities, st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.integers(0, 10))
def test_stable_bounded_and_monotonic_in_albedo(
    sun: tuple[float, float], vis: float, a1: float, a2: float, seed: int
) -> None:
    s = _scene(seed=seed)
    light, atm, tone = Lighting.from_sun(*sun), Atmosphere.from_visibility(vis), ToneCurve()
    lo, hi = sorted((a1, a2))
    out_lo, out_hi = (
        render_reference(
            s.normals,
            None,
            s.depth,
            s.mask,
            lighting=light,
            atmosphere=atm,
            tone=tone,
            constant_albedo=(a,) * 3,
        )
        for a in (lo, hi)
    )
    for out in (out_lo, out_hi):
        assert np.all(np.isfinite(out)) and out.min() >= 0.0 and out.max() <= 255.0
    assert np.all(out_hi >= out_lo)


@settings(max_examples=60, deadline=None)
@given(suns, st.lists(visibilities, min_size=2, max_size=5), st.integers(0, 10))
def test_haze_moves_radiance_monotonically_to_the_horizon(
    sun: tuple[float, float], vis: list[float], seed: int
) -> None:
    s = _scene(seed=seed)
    light = Lighting.from_sun(*sun)
    h = np.array(Atmosphere.clear().horizon) * light.sky
    gaps = [
        np.abs(render_radiance(*s, lighting=light, atmosphere=Atmosphere.from_visibility(v)) - h)
        for v in sorted(vis, reverse=True)
    ]  # clearest first
    for farther, nearer in zip(gaps, gaps[1:], strict=False):
        assert np.all(nearer <= farther + 1e-15)


def test_shape_checks() -> None:
    s = _scene()
    light = Lighting.from_sun(0, 45)
    with pytest.raises(ValueError, match="albedo"):
        render_reference(*s._replace(albedo=s.albedo[:, :2]), lighting=light, tone=ToneCurve())
    with pytest.raises(ValueError, match="depth"):
        render_reference(
            *s._replace(depth=s.depth[:2]),
            lighting=light,
            atmosphere=Atmosphere.from_visibility(5),
            tone=ToneCurve(),
        )
    with pytest.raises(ValueError, match="mask"):
        render_reference(*s._replace(mask=s.mask[:, :3]), lighting=light, tone=ToneCurve())
    with pytest.raises(TypeError):  # the options are keywords, not positions
        render_reference(*s, light, None, ToneCurve())  # type: ignore[call-arg]


def test_accepts_the_scene_attributes_of_a_real_dem() -> None:
    from station.scene.attributes import SceneAttributes
    from station.scene.dem import load_dem
    from station.scene.orientation import horn_normals

    dem = load_dem("sample:jacksboro")
    normals = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    h, w = dem.elevation.shape
    rows = np.arange(h, dtype=np.float64)[:, None]
    attrs = SceneAttributes(
        normals=normals,
        albedo=np.full((h, w, 3), 0.4),
        depth=np.broadcast_to(2000.0 + 90.0 * rows, (h, w)).copy(),
        mask=~dem.nodata,
    )
    out = render_reference(
        attrs.normals,
        attrs.albedo,
        attrs.depth,
        attrs.mask,
        lighting=Lighting.from_sun(135.0, 40.0),
        atmosphere=Atmosphere.from_visibility(15),
        tone=ToneCurve(gain=1.5),
    )
    assert out.shape == (h, w, 3) and np.all(np.isfinite(out))
    # Haze: farther rows (larger depth) are closer to the horizon colour.
    horizon_dn = ToneCurve(gain=1.5).apply(np.array(Atmosphere.clear().horizon))
    near, far = out[:20].mean(axis=(0, 1)), out[-20:].mean(axis=(0, 1))
    assert np.all(np.abs(far - horizon_dn) < np.abs(near - horizon_dn))
