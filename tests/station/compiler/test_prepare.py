"""The prepared scene's linear-time parts give what their sorting definitions give: the
distinct code tuples are ``np.unique`` of the packed codes, and the code spread built from
the sort that frees an orientation code is the one a fresh sort of the re-coded bank gives."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.compiler.prepare import (
    CodeSpread,
    _distinct_tuples,
    _orientation_bank,
    _unique_u32,
    prepare_scene,
)
from station.scene.bundle import SceneBundle

banks_strategy = st.tuples(
    st.integers(1, 4),  # banks
    st.integers(1, 3000),  # pixels
    st.sampled_from([1, 2, 7, 256]),  # distinct codes a bank uses
    st.integers(0, 2**32 - 1),  # seed
)


def _unique_packed(banks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    packed = np.zeros(len(banks[0]), dtype=np.int64)
    for bank in banks:
        packed = (packed << 8) | bank.astype(np.int64)
    return np.unique(packed, return_inverse=True)


@settings(max_examples=60, deadline=None)
@given(case=banks_strategy)
def test_distinct_tuples_are_numpy_unique_of_the_packed_codes(
    case: tuple[int, int, int, int],
) -> None:
    k, n, levels, seed = case
    rng = np.random.default_rng(seed)
    banks = [rng.integers(0, levels, n).astype(np.uint8) for _ in range(k)]
    columns, index = _distinct_tuples(banks, n)
    uniq, inverse = _unique_packed(banks)
    assert index.dtype == np.int32 and np.array_equal(index, inverse.reshape(-1))
    for i, column in enumerate(columns):
        assert column.dtype == np.intp
        assert np.array_equal(column, (uniq >> (8 * (k - 1 - i))) & 0xFF)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 5000), high=st.sampled_from([1, 300, 2**16, 2**31, 2**32]), seed=st.integers()
)
def test_the_radix_unique_is_numpy_unique(n: int, high: int, seed: int) -> None:
    value = np.random.default_rng(abs(seed)).integers(0, high, n, dtype=np.int64)
    uniq, index = _unique_u32(value)
    want, inverse = np.unique(value, return_inverse=True)
    assert np.array_equal(uniq, want) and np.array_equal(index, inverse.reshape(-1))


def test_no_banks_make_one_empty_tuple() -> None:
    columns, index = _distinct_tuples([], 5)
    assert columns == [] and np.array_equal(index, np.zeros(5))


@pytest.mark.parametrize("coding", ["paper44", "palette", "linear3", "pair88"])
def test_scene_tuples_weigh_the_terrain_pixels(
    coding: str, scene_for: Callable[..., SceneBundle]
) -> None:
    scene = scene_for(coding, photo=True, sky=True)
    prep = prepare_scene(scene, (70, 90))  # larger than the scene: off-scene pixels are sky
    names = tuple(sorted(prep.banks))
    tuples = prep.tuples(names)
    banks = [prep.banks[name].reshape(-1) for name in names]
    uniq, inverse = _unique_packed(banks)
    terrain = np.zeros(prep.frame, dtype=bool)
    terrain[: prep.height, : prep.width] = prep.mask
    weight = np.bincount(inverse.reshape(-1), weights=terrain.reshape(-1), minlength=len(uniq))
    assert np.array_equal(tuples.weight, weight)
    sky = np.zeros(len(uniq), dtype=bool)
    for name in names:
        sky |= tuples.codes[name] == prep.sky_code[name]
    assert np.array_equal(tuples.sky, sky) and sky.any()


def _full_palette(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 48 x 64 scene whose orientation codes use all 256 codewords, with some sky."""
    rng = np.random.default_rng(seed)
    codebook = rng.normal(size=(256, 3))
    codebook[:, 2] = np.abs(codebook[:, 2]) + 0.5
    codebook /= np.linalg.norm(codebook, axis=1, keepdims=True)
    codes = rng.permutation(np.resize(np.arange(256), 48 * 64)).reshape(48, 64).astype(np.uint8)
    normals = codebook[codes] + rng.normal(scale=0.05, size=(48, 64, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    mask = rng.random((48, 64)) > 0.05
    codes[~mask] = 0
    codes[:4, :64] = np.arange(64)[None, :]  # every code keeps a terrain pixel
    mask[:4] = True
    return codes, mask, codebook, normals


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_freeing_a_code_moves_its_pixels_to_their_best_other_codeword(seed: int) -> None:
    codes, mask, codebook, normals = _full_palette(seed)
    assert len(np.unique(codes[mask])) == 256
    victim, out, moved, spread = _orientation_bank(codes, mask, codebook, normals, spread=True)
    assert victim not in out[mask] and moved == int(np.sum(codes[mask] == victim))
    same = codes != victim
    assert np.array_equal(out[same], codes[same])
    dots = normals[codes == victim].astype(np.float32) @ codebook.T.astype(np.float32)
    dots[:, victim] = -np.inf
    assert np.array_equal(out[codes == victim], np.argmax(dots, axis=1))
    # the spread made from the same sort is the one a fresh sort of the new bank gives
    fresh = CodeSpread.build(out, normals, mask)
    assert spread is not None
    assert np.array_equal(spread.codes, fresh.codes) and np.array_equal(spread.starts, fresh.starts)
    ends = np.append(fresh.starts[1:], len(fresh.normals))
    for start, end in zip(fresh.starts, ends, strict=True):
        a, b = spread.normals[start:end], fresh.normals[start:end]
        assert np.array_equal(a[np.lexsort(a.T)], b[np.lexsort(b.T)])
    for sun in ([0.3, -0.2, 0.93], [0.9, 0.1, 0.42]):
        s = np.asarray(sun) / np.linalg.norm(sun)
        assert np.array_equal(spread.minimax(s, np.zeros(256)), fresh.minimax(s, np.zeros(256)))


def test_a_bundle_that_gains_banks_is_prepared_again():
    from station.compiler.prepare import prepare_scene
    from station.scene.bundle import build_scene
    from station.scene.horizon import add_horizon

    scene = build_scene("sample:jacksboro")
    first = prepare_scene(scene, (512, 512))
    assert prepare_scene(scene, (512, 512)) is first  # cached
    add_horizon(scene)  # what a station does when an aspect first asks for shadows
    again = prepare_scene(scene, (512, 512))
    assert again is not first and {"horizon_00", "skyview"} <= set(again.banks)
    assert prepare_scene(scene, (512, 512)) is again
