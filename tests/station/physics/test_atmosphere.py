"""Koschmieder + Angstrom scattering: values, limits and stability from 10 m to infinity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.physics.atmosphere import DEFAULT_HORIZON, Atmosphere, kruse_exponent


def test_koschmieder_and_wavelength_dependence() -> None:
    atm = Atmosphere.from_visibility(20.0)
    zr, zg, zb = atm.scattering
    assert zg == pytest.approx(3.912 / 20000.0, rel=1e-3)
    assert zr < zg < zb  # blue scatters most
    assert zb / zg == pytest.approx((450.0 / 550.0) ** -1.3)
    assert atm.horizon == DEFAULT_HORIZON
    assert atm.visibility_km == pytest.approx(20.0)
    # At the visibility distance the green contrast is 2% (the definition of V).
    assert atm.transmittance(np.array(20000.0))[1] == pytest.approx(0.02)


def test_overrides_and_kruse() -> None:
    atm = Atmosphere.from_visibility(3.0, horizon=(0.5, 0.5, 0.5), wavelength_exponent=0.0)
    assert atm.horizon == (0.5, 0.5, 0.5)
    assert atm.scattering[0] == atm.scattering[1] == atm.scattering[2]
    kr = Atmosphere.from_visibility(3.0, wavelength_exponent="kruse")
    q = kruse_exponent(3.0)
    assert q == pytest.approx(0.585 * 3.0 ** (1 / 3))
    assert kr.scattering[2] / kr.scattering[1] == pytest.approx((450 / 550) ** -q)
    assert kruse_exponent(100.0) == 1.6 and kruse_exponent(10.0) == 1.3


def test_clear_is_exact() -> None:
    for atm in (Atmosphere.from_visibility(math.inf), Atmosphere.clear()):
        assert atm.is_clear and atm.scattering == (0.0, 0.0, 0.0)
        assert atm.visibility_km == math.inf
        t = atm.transmittance(np.array([0.0, 1e3, 1e9, math.inf]))
        assert np.all(t == 1.0)
    assert not Atmosphere.from_visibility(1e6).is_clear


@settings(max_examples=150, deadline=None)
@given(
    st.one_of(st.floats(0.01, 1e7), st.just(math.inf)),
    st.lists(st.one_of(st.floats(0.0, 1e7), st.just(math.inf)), min_size=1, max_size=8),
)
def test_transmittance_is_bounded_and_monotonic(vis: float, depths: list[float]) -> None:
    atm = Atmosphere.from_visibility(vis)
    d = np.sort(np.array(depths))
    t = atm.transmittance(d)
    assert t.shape == (len(depths), 3)
    assert np.all(np.isfinite(t)) and np.all((t >= 0.0) & (t <= 1.0))
    assert np.all(np.diff(t, axis=0) <= 0.0)


def test_bad_input() -> None:
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError):
            Atmosphere.from_visibility(bad)
    with pytest.raises(ValueError):
        Atmosphere.from_visibility(5.0, horizon=(1.2, 0.5, 0.5))
    with pytest.raises(ValueError):
        Atmosphere(scattering=(-1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        Atmosphere.clear().transmittance(np.array([math.nan]))
