"""Bank codings: decoded values for the compiler, manifest round trips, measured error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.errors import SceneError
from station.scene.codings import (
    AlbedoCoding,
    DepthCoding,
    Linear3Coding,
    OrientationKind,
    Pair88Coding,
    PaletteCoding,
    Paper44Coding,
    coding_from_json,
    fit_orientation,
)
from station.scene.orientation import horn_normals
from station.scene.palette import assign
from station.scene.quality import coding_error, coding_error_table


@pytest.fixture(scope="module")
def terrain() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    y, x = np.mgrid[0:40, 0:50].astype(float)
    z = 200 * np.sin(x / 6) * np.cos(y / 5) + rng.normal(0, 3, x.shape)
    n = horn_normals(z, 30.0, 30.0)
    mask = np.ones(z.shape, bool)
    mask[:3] = False
    return n, mask


@pytest.mark.parametrize("name", ["paper44", "palette", "linear3", "pair88"])
def test_round_trip_and_decoded_tables(name: str, terrain: tuple[np.ndarray, np.ndarray]) -> None:
    n, mask = terrain
    coding = fit_orientation(name, n, mask)
    banks = coding.encode(n)
    for bank, arr in banks.items():
        assert arr.dtype == np.uint8 and arr.shape == n.shape[:2]
        per_bank = coding.bank_codings()[bank]
        again = coding_from_json(per_bank.to_json())
        assert again.to_json() == per_bank.to_json()
    if name in ("paper44", "palette"):
        table = coding.normals()
        assert table.shape == (256, 3)
        np.testing.assert_allclose(np.linalg.norm(table, axis=1), 1.0)
        np.testing.assert_allclose(coding.decode(banks), table[banks["orient"]])
    elif name == "pair88":
        table = coding.normals()
        assert table.shape == (65536, 3)
        idx = banks["n_hi"].astype(int) * 256 + banks["n_lo"]
        np.testing.assert_allclose(coding.decode(banks), table[idx])
    else:
        for bank in ("nx", "ny", "nz"):
            assert coding.bank_codings()[bank].values().shape == (256,)
    # The decoded normal is close to the true one on terrain pixels.
    d = coding.decode(banks)[mask]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(d * n[mask], axis=1), -1, 1)))
    assert angle.max() < (12 if name in ("paper44", "palette") else 1.0)


def test_paper44_layout_is_16_i1_plus_i2(terrain: tuple[np.ndarray, np.ndarray]) -> None:
    n, mask = terrain
    c = Paper44Coding.fit(n, mask)
    codes = c.encode(n)["orient"][mask]
    p = n[mask][:, 0] / n[mask][:, 2]
    q = n[mask][:, 1] / n[mask][:, 2]
    i1 = np.clip(np.floor((p - c.p_range[0]) / (c.p_range[1] - c.p_range[0]) * 16), 0, 15)
    i2 = np.clip(np.floor((q - c.q_range[0]) / (c.q_range[1] - c.q_range[0]) * 16), 0, 15)
    np.testing.assert_array_equal(codes, (16 * i1 + i2).astype(np.uint8))
    # Code 16 i1 + i2 decodes to the centre of cell (i1, i2).
    table = c.normals()
    k = 16 * 3 + 5
    pc = c.p_range[0] + 3.5 * (c.p_range[1] - c.p_range[0]) / 16
    qc = c.q_range[0] + 5.5 * (c.q_range[1] - c.q_range[0]) / 16
    np.testing.assert_allclose(table[k], np.array([pc, qc, 1]) / math.sqrt(pc**2 + qc**2 + 1))


def test_linear3_rounds_to_the_nearest_level(terrain: tuple[np.ndarray, np.ndarray]) -> None:
    n, mask = terrain
    c = Linear3Coding.fit(n, mask)
    banks = c.encode(n)
    for i, comp in enumerate((c.x, c.y, c.z)):
        values = comp.values()
        v = n[mask][:, i]
        decoded = values[banks[f"n{comp.component}"][mask]]
        nearest = values[np.argmin(np.abs(v[:, None] - values[None, :]), axis=1)]
        np.testing.assert_allclose(decoded, nearest)
        assert np.abs(decoded - v).max() <= (comp.hi - comp.lo) / 512 + 1e-12


def test_palette_assignment_is_the_exact_nearest_codeword(
    terrain: tuple[np.ndarray, np.ndarray],
) -> None:
    n, mask = terrain
    c = PaletteCoding.fit(n, mask)
    rng = np.random.default_rng(5)
    v = rng.normal(size=(20000, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.3
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for vectors in (v, n.reshape(-1, 3)):
        got = assign(vectors, c.codebook)
        best = np.max(vectors @ c.codebook.T, axis=1)
        np.testing.assert_allclose(np.sum(vectors * c.codebook[got], axis=1), best, atol=1e-12)


def test_palette_of_a_flat_scene() -> None:
    n = np.zeros((10, 10, 3))
    n[..., 2] = 1.0
    c = PaletteCoding.fit(n, np.ones((10, 10), bool))
    assert c.normals().shape == (256, 3)
    np.testing.assert_allclose(c.decode(c.encode(n)), n)


def test_albedo_coding() -> None:
    a = AlbedoCoding("g")
    values = a.values()
    assert values[0] == 0.0 and values[255] == 1.0
    x = np.array([0.0, 0.5, 1.0, 1.5, -0.1])
    np.testing.assert_array_equal(a.encode(x), [0, 128, 255, 255, 0])
    assert coding_from_json(a.to_json()) == a


@settings(max_examples=30, deadline=None)
@given(st.floats(1.0, 1e4), st.floats(1.01, 1e3))
def test_depth_coding_is_log_uniform_and_monotonic(near: float, ratio: float) -> None:
    depth = np.geomspace(near, near * ratio, 1000).reshape(10, 100)
    mask = np.ones(depth.shape, bool)
    c = DepthCoding.fit(depth, mask)
    codes = c.encode(depth, mask)
    assert c.sky_code is None
    assert (np.diff(codes.ravel().astype(int)) >= 0).all()
    values = c.values()
    assert (np.diff(values) > 0).all()
    # Relative error at most half a log step.
    step = math.log(c.hi / c.lo) / 256
    rel = np.abs(np.log(values[codes] / depth))
    assert rel.max() <= step / 2 + 1e-9
    assert coding_from_json(c.to_json()) == c


def test_depth_coding_reserves_a_sky_code() -> None:
    depth = np.linspace(100, 5000, 200).reshape(10, 20)
    mask = np.ones(depth.shape, bool)
    mask[0] = False
    c = DepthCoding.fit(depth, mask)
    codes = c.encode(depth, mask)
    assert c.sky_code == 255
    assert (codes[0] == 255).all() and codes[1:].max() == 254
    assert c.values()[255] >= 1e8
    assert c.values()[254] < 5000 * 1.01


def test_haze_error_of_log_coding_is_uniform_over_visibility() -> None:
    """The reason for the log coding: bounded transmittance error at every visibility."""
    depth = np.geomspace(200.0, 40000.0, 20000)
    mask = np.ones(depth.shape, bool)
    c = DepthCoding.fit(depth, mask)
    decoded = c.values()[c.encode(depth, mask)]
    lin_lo, lin_hi = depth.min(), depth.max()
    lin = lin_lo + (np.floor((depth - lin_lo) / (lin_hi - lin_lo) * 256).clip(0, 255) + 0.5) * (
        (lin_hi - lin_lo) / 256
    )
    worst_log, worst_lin = 0.0, 0.0
    for visibility in (0.5e3, 2e3, 10e3, 50e3):
        z = 3.912 / visibility
        t = np.exp(-z * depth)
        worst_log = max(worst_log, float(np.abs(np.exp(-z * decoded) - t).max()))
        worst_lin = max(worst_lin, float(np.abs(np.exp(-z * lin) - t).max()))
    assert worst_log < 0.01
    assert worst_log < worst_lin / 3


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("paper44", OrientationKind.SINGLE),
        ("palette", OrientationKind.SINGLE),
        ("pair88", OrientationKind.PAIR),
        ("linear3", OrientationKind.LINEAR3),
    ],
)
def test_orientation_kind_names_the_banks_written(
    name: str, kind: OrientationKind, terrain: tuple[np.ndarray, np.ndarray]
) -> None:
    n, mask = terrain
    coding = fit_orientation(name, n, mask)
    assert coding.orientation_kind is kind
    assert tuple(coding.encode(n)) == kind.banks == tuple(coding.bank_codings())
    assert OrientationKind.of_banks([*kind.banks, "depth"]) is kind
    assert OrientationKind(kind.value) is kind  # the name reports print reads back


def test_orientation_kind_of_banks() -> None:
    # one bank wins over a pair or components left beside it (as the compiler reads it)
    assert OrientationKind.of_banks(["nx", "ny", "nz", "orient"]) is OrientationKind.SINGLE
    assert [k.value for k in OrientationKind] == ["single", "pair", "linear3"]
    with pytest.raises(SceneError, match="no orientation banks"):
        OrientationKind.of_banks(["nx", "ny", "depth"])


def test_unknown_coding() -> None:
    with pytest.raises(SceneError, match="unknown orientation coding"):
        fit_orientation("nope", np.zeros((3, 3, 3)), np.ones((3, 3), bool))
    with pytest.raises(SceneError):
        coding_from_json({"type": "nope"})
    with pytest.raises(SceneError):
        coding_from_json({"type": "palette", "codebook": [[0, 0, 1]]})


def test_pair88_beats_paper44_on_the_same_terrain(terrain: tuple[np.ndarray, np.ndarray]) -> None:
    n, mask = terrain
    e44 = coding_error(n, mask, Paper44Coding.fit(n, mask))
    e88 = coding_error(n, mask, Pair88Coding.fit(n, mask))
    assert e88["angle_max_deg"] < e44["angle_max_deg"] / 8


def test_coding_error_table_on_jacksboro() -> None:
    """DESIGN section 6 targets, measured here on the unrounded Lambert term."""
    rows = {r["coding"]: r for r in coding_error_table("sample:jacksboro")}
    p44, pal, lin, p88 = rows["paper44"], rows["palette"], rows["linear3"], rows["pair88"]
    assert 3.0 < p44["shade_rms_dn"] < 5.5 and 9 < p44["shade_max_dn"] < 16
    assert pal["shade_rms_dn"] <= 0.75 * p44["shade_rms_dn"]
    assert pal["shade_max_dn"] <= p44["shade_max_dn"]
    assert pal["angle_rms_deg"] < p44["angle_rms_deg"]
    assert lin["shade_rms_dn"] < 0.4 and lin["shade_max_dn"] < 1.5
    assert p88["shade_rms_dn"] < 0.4 and p88["shade_max_dn"] < 1.0
    for r in rows.values():
        assert r["pixels"] == 344 * 403 and r["suns"] == 40
