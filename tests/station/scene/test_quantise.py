"""Uniform codes in row blocks: the same codes as the whole-array formula, for any shape."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.scene import quantise
from station.scene.quantise import uniform_codes


def _whole(values: np.ndarray, lo: float, hi: float, levels: int) -> np.ndarray:
    k = np.clip((np.asarray(values, dtype=np.float64) - lo) * (levels / (hi - lo)), 0, levels - 1)
    return k.astype(np.uint8 if levels <= 256 else np.uint16)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(1, 9), min_size=1, max_size=3),
    st.sampled_from([16, 255, 256, 4096]),
    st.integers(1, 50),
    st.integers(0, 2**32 - 1),
)
def test_blocks_give_the_whole_array_codes(
    shape: list[int], levels: int, block: int, seed: int
) -> None:
    values = np.random.default_rng(seed).normal(size=shape) * 2.0
    old = quantise.BLOCK_VALUES
    try:
        quantise.BLOCK_VALUES = block
        got = uniform_codes(values, -1.5, 2.0, levels)
    finally:
        quantise.BLOCK_VALUES = old
    want = _whole(values, -1.5, 2.0, levels)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(got, want)


def test_strided_empty_and_scalar_values() -> None:
    normals = np.random.default_rng(1).normal(size=(40, 30, 3))
    np.testing.assert_array_equal(
        uniform_codes(normals[..., 1], -1, 1, 256), _whole(normals[..., 1], -1, 1, 256)
    )
    assert uniform_codes(np.zeros((0, 4)), 0, 1, 16).shape == (0, 4)
    assert int(uniform_codes(np.array(0.3), 0.0, 1.0, 16)) == 4


@pytest.mark.parametrize("value", [-10.0, 10.0])
def test_out_of_range_values_take_the_end_codes(value: float) -> None:
    assert int(uniform_codes(np.array([value]), 0.0, 1.0, 256)[0]) == (0 if value < 0 else 255)
