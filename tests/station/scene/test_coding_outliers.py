"""A coding's range is robust to outliers: one 5000 m cliff or spike in a smooth hill."""

from __future__ import annotations

import numpy as np
import pytest

from station.scene.codings import (
    ORIENTATION_CODINGS,
    Linear3Coding,
    Pair88Coding,
    Paper44Coding,
    coding_from_json,
    fit_orientation,
)
from station.scene.dem import load_dem
from station.scene.orientation import horn_normals
from station.scene.quality import coding_error

N = 160


def _hill() -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N] / N
    return 400 * np.exp(-((x - 0.45) ** 2 + (y - 0.55) ** 2) / 0.08) + 80 * np.sin(6 * x + 2 * y)


def _scenes() -> dict[str, np.ndarray]:
    cliff, spike = _hill(), _hill()
    cliff[:, N // 2 :] += 5000.0
    spike[N // 3, N // 3] += 5000.0
    return {"cliff": horn_normals(cliff, 30.0, 30.0), "spike": horn_normals(spike, 30.0, 30.0)}


@pytest.fixture(scope="module")
def jacksboro() -> dict[str, float]:
    dem = load_dem("sample:jacksboro")
    n = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    mask = ~dem.nodata
    return {c: coding_error(n, mask, c)["shade_rms_dn"] for c in ORIENTATION_CODINGS}


@pytest.mark.parametrize("coding", list(ORIENTATION_CODINGS))
def test_cliff_and_spike_code_within_1_5x_of_jacksboro(coding, jacksboro):
    for name, normals in _scenes().items():
        mask = np.ones(normals.shape[:2], bool)
        rms = coding_error(normals, mask, coding)["shade_rms_dn"]
        assert rms <= 1.5 * jacksboro[coding], (name, coding, rms, jacksboro[coding])


def test_ordinary_terrain_keeps_the_plain_full_range_coding():
    """Jacksboro has no outliers: the paper's coding spans its whole slope range as before."""
    dem = load_dem("sample:jacksboro")
    n = horn_normals(dem.elevation, dem.cell_x, dem.cell_y)
    mask = ~dem.nodata
    c = fit_orientation("paper44", n, mask)
    assert isinstance(c, Paper44Coding) and not c.outliers
    p = n[..., 0] / n[..., 2]
    assert c.p_range == (float(p.min()), float(p.max()))


@pytest.mark.parametrize("cls", [Paper44Coding, Pair88Coding, Linear3Coding])
def test_outlier_codes_survive_the_manifest(cls):
    normals = _scenes()["cliff"]
    mask = np.ones(normals.shape[:2], bool)
    c = cls.fit(normals, mask)
    again = coding_from_json(c.to_json())
    assert again == c
    banks = c.encode(normals)
    decoded = c.decode(banks)
    # the cliff's pixels get codes of their own: their decoded normals are near-horizontal
    cliff = np.abs(normals[..., 0]) > 0.9
    assert cliff.any() and np.all(np.abs(decoded[cliff][:, 0]) > 0.9)
