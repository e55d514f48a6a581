"""Synthetic fractal terrain: deterministic, any size, the requested relief."""

from __future__ import annotations

import numpy as np
import pytest

from station.errors import SceneError
from station.scene.dem import load_dem
from station.scene.synthetic import fractal_terrain, synthetic_dem


def test_deterministic_and_seeded() -> None:
    a = fractal_terrain((33, 47), seed=5)
    np.testing.assert_array_equal(a, fractal_terrain((33, 47), seed=5))
    assert not np.array_equal(a, fractal_terrain((33, 47), seed=6))
    assert a.shape == (33, 47)
    assert a.min() == pytest.approx(200.0) and a.max() == pytest.approx(1200.0)


def test_spectrum_is_red() -> None:
    z = fractal_terrain((256, 256), seed=1)
    power = np.abs(np.fft.fft2(z - z.mean())) ** 2
    low = power[1:4, 1:4].mean()
    high = power[60:64, 60:64].mean()
    assert low > 1e3 * high  # |f| ** -3.2: big features dominate, as on real terrain


def test_synthetic_spec() -> None:
    dem = load_dem("synthetic:20x10:4")
    assert dem.shape == (10, 20) and dem.cell_x == 30.0
    np.testing.assert_array_equal(dem.elevation, synthetic_dem((10, 20), seed=4).elevation)
    with pytest.raises(SceneError):
        load_dem("synthetic:banana")
    with pytest.raises(SceneError, match="exceeds"):
        synthetic_dem((5000, 5000), max_cells=1000)
