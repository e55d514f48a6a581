"""The scene passes in blocks and threads give the codes of one block in one thread.

The fits' ranges, the encoders, the depth coding, Horn's normals, the hillshade strips and
the DEM checks run over blocks of rows split between two threads; every block is computed
alike, so tiny blocks and two threads on a small scene must give exactly what one block in
one thread gives (with outliers, nodata holes and sky, where the code paths differ).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from station.errors import SceneError
from station.scene import codings, dem, orientation, parallel
from station.scene.codings import ORIENTATION_CODINGS, DepthCoding, fit_orientation
from station.scene.orientation import hillshade, hillshade_rows, horn_normals
from station.scene.parallel import in_threads, ordered_strips

N = 96


def _terrain(cliff: bool) -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N] / N
    z: np.ndarray = 400 * np.exp(-((x - 0.45) ** 2 + (y - 0.55) ** 2) / 0.08) + 80 * np.sin(
        6 * x + 2 * y
    )
    if cliff:
        z[:, N // 2 :] += 5000.0
    return z


def _small_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of a few values, and two threads even on a tiny scene."""
    monkeypatch.setattr(codings, "BLOCK_NORMALS", 37)
    monkeypatch.setattr(parallel, "THREADS", 2)
    monkeypatch.setattr(parallel, "THREAD_CELLS", 1)


def _fit_and_encode(
    coding: str, normals: np.ndarray, mask: np.ndarray
) -> tuple[dict[str, object], dict[str, np.ndarray]]:
    c = fit_orientation(coding, normals, mask)
    return c.to_json(), c.encode(normals)


@pytest.mark.parametrize("coding", list(ORIENTATION_CODINGS))
@pytest.mark.parametrize("cliff", [False, True])
@pytest.mark.parametrize("holes", [False, True])
def test_codings_in_blocks_and_threads_equal_one_block(
    monkeypatch: pytest.MonkeyPatch, coding: str, cliff: bool, holes: bool
) -> None:
    normals = horn_normals(_terrain(cliff), 30.0, 30.0)
    mask = np.ones((N, N), dtype=bool)
    if holes:
        mask[10:30, 5:60] = False
        mask[::7, ::5] = False
    monkeypatch.setattr(parallel, "THREADS", 1)
    want_json, want_banks = _fit_and_encode(coding, normals, mask)
    _small_blocks(monkeypatch)
    got_json, got_banks = _fit_and_encode(coding, normals, mask)
    assert got_json == want_json
    assert set(got_banks) == set(want_banks)
    for name, bank in want_banks.items():
        assert got_banks[name].dtype == np.uint8
        np.testing.assert_array_equal(got_banks[name], bank, err_msg=name)


def test_depth_coding_in_blocks_equals_the_whole_array_formula(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.0, 5e4, size=(N, N + 3))
    mask = rng.random(depth.shape) > 0.2
    _small_blocks(monkeypatch)
    dc = DepthCoding.fit(depth, mask)
    logd = np.log(np.maximum(depth[mask], 1e-3))
    assert (dc.lo, dc.hi) == (float(np.exp(logd.min())), float(np.exp(logd.max())))
    assert dc.sky_code == 255
    whole = np.log(np.maximum(depth, 1e-3)) - np.log(dc.lo)
    whole *= dc.levels / (np.log(dc.hi) - np.log(dc.lo))
    want = np.clip(whole, 0, dc.levels - 1).astype(np.uint8)
    want[~mask] = 255
    np.testing.assert_array_equal(dc.encode(depth, mask), want)


@pytest.mark.parametrize("shape", [(3, 5), (97, 41), (64, 200)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hillshade_strips_in_two_threads_equal_one_thread(
    monkeypatch: pytest.MonkeyPatch, shape: tuple[int, int], dtype: type[np.floating]
) -> None:
    z = np.cumsum(np.cumsum(np.random.default_rng(5).normal(size=shape), 0), 1) * 20.0
    monkeypatch.setattr(parallel, "THREADS", 1)
    want = hillshade(z, 30.0, 20.0, 300.0, 35.0, dtype=dtype)
    want_n = horn_normals(z, 30.0, 20.0)
    _small_blocks(monkeypatch)
    monkeypatch.setattr(orientation, "_STRIP_CELLS", 3 * shape[1])  # many strips
    monkeypatch.setattr(orientation, "BLOCK_CELLS", 2 * shape[1])  # two rows a block
    np.testing.assert_array_equal(hillshade(z, 30.0, 20.0, 300.0, 35.0, dtype=dtype), want)
    np.testing.assert_array_equal(horn_normals(z, 30.0, 20.0), want_n)


def test_an_abandoned_strip_loop_stops_its_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """The leak check (conftest) fails this test if the helper thread outlives it."""
    _small_blocks(monkeypatch)
    monkeypatch.setattr(orientation, "_STRIP_CELLS", 64)
    rows = hillshade_rows(np.random.default_rng(1).normal(size=(200, 32)), 1.0, 1.0)
    for _ in range(3):
        next(rows)
    rows.close()


def test_an_error_in_a_thread_is_raised_in_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    _small_blocks(monkeypatch)

    def work(span: tuple[int, int]) -> None:
        if span[0] > 0:
            raise ValueError("second half")

    with pytest.raises(ValueError, match="second half"):
        in_threads(work, 10, 10)

    def make_fill(strips: Sequence[tuple[int, int]]) -> Callable[[int, int, np.ndarray], None]:
        def fill(r0: int, r1: int, out: np.ndarray) -> None:
            if r0 >= 4:
                raise ValueError("strip 4")
            out[...] = r0

        return fill

    strips = [(r, r + 2) for r in range(0, 10, 2)]
    seen = []
    with pytest.raises(ValueError, match="strip 4"):
        for r0, _, out in ordered_strips(strips, (2, 3), np.float64, make_fill, 10):
            seen.append((r0, float(out[0, 0])))
    assert seen == [(0, 0.0), (2, 2.0)]


def test_slope_check_in_threads_names_the_first_steep_block(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    z = np.zeros((64, 8))
    z[40, 3] = 1e12  # slope 1e12 in the later half
    z[20, 3] = 5e11  # and 5e11 in the first: the one a single thread reports first
    _small_blocks(monkeypatch)
    monkeypatch.setattr(dem, "_SCAN_CELLS", 16)
    with pytest.raises(SceneError, match="a slope of 5e"):
        dem._check_slopes("test", z, 1.0, 1.0)
