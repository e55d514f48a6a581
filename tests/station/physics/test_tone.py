"""The tone curve the output LUTs use: exact formula, range, monotonic, invertible."""

from __future__ import annotations

import numpy as np
import pytest

from station.physics.tone import ToneCurve


def test_formula() -> None:
    r = np.linspace(-0.5, 2.0, 251)
    for gain, gamma in ((1.0, 1.0), (1.7, 2.2), (0.6, 0.8)):
        dn = ToneCurve(gain, gamma).apply(r)
        expected = 255.0 * np.clip(gain * r, 0.0, 1.0) ** (1.0 / gamma)
        np.testing.assert_array_equal(dn, expected)
        assert dn.dtype == np.float64
        assert dn.min() == 0.0 and dn.max() == 255.0
        assert np.all(np.diff(dn) >= 0.0)


def test_inverse_round_trip() -> None:
    tone = ToneCurve(1.4, 2.2)
    r = np.linspace(0.0, 1.0 / 1.4, 50)
    np.testing.assert_allclose(tone.inverse(tone.apply(r)), r, atol=1e-12)


@pytest.mark.parametrize("kwargs", [{"gain": 0.0}, {"gamma": -1.0}, {"gain": float("inf")}])
def test_bad_parameters(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        ToneCurve(**kwargs)
