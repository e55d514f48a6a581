"""Horn's normals and the gdaldem-style hillshade: analytic plane, hand computation, gdaldem."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.physics.sun import sun_vector
from station.scene.orientation import hillshade, horn_gradients, horn_normals


def plane(
    a: float, b: float, h: int = 9, w: int = 11, cx: float = 30.0, cy: float = 20.0
) -> np.ndarray:
    """z = a x + b y with x east (column), y north (row 0 is north)."""
    x = np.arange(w)[None, :] * cx
    y = (h - 1 - np.arange(h))[:, None] * cy
    return a * x + b * y + 100.0


@settings(max_examples=40, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3))
def test_tilted_plane_has_the_exact_normal_everywhere(a: float, b: float) -> None:
    n = horn_normals(plane(a, b), 30.0, 20.0)
    expected = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1)
    np.testing.assert_allclose(n, np.broadcast_to(expected, n.shape), atol=1e-12)


def test_hand_computed_horn_case() -> None:
    z = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]])  # row 0 north
    dzdx, dzdy = horn_gradients(z, 1.0, 2.0)
    # east - west: (3 + 2*6 + 10) - (1 + 2*4 + 7) = 9, over 8 * cell_x.
    assert dzdx[1, 1] == pytest.approx(9 / 8)
    # north - south: (1 + 2*2 + 3) - (7 + 2*8 + 10) = -25, over 8 * cell_y.
    assert dzdy[1, 1] == pytest.approx(-25 / 16)
    n = horn_normals(z, 1.0, 2.0)[1, 1]
    v = np.array([-9 / 8, 25 / 16, 1.0])
    np.testing.assert_allclose(n, v / np.linalg.norm(v))


def test_z_factor_and_replicate_edges() -> None:
    z = plane(0.5, 0.0)
    n2 = horn_normals(z, 30.0, 20.0, z_factor=2.0)
    np.testing.assert_allclose(n2[4, 5], np.array([-1.0, 0, 1]) / math.sqrt(2), atol=1e-12)
    nr = horn_normals(z, 30.0, 20.0, edges="replicate")
    np.testing.assert_allclose(nr[1:-1, 1:-1], horn_normals(z, 30.0, 20.0)[1:-1, 1:-1])
    assert abs(nr[0, 0, 0]) < abs(horn_normals(z, 30.0, 20.0)[0, 0, 0])  # border flattened


def _gdaldem_hillshade(
    z: np.ndarray, res_x: float, res_y: float, az: float, alt: float
) -> np.ndarray:
    """Independent implementation of gdaldem's Horn hillshade (interior cells).

    Written the classical way, from slope and aspect angles with window letters a..i (a b c
    the northern row), as ESRI and gdaldem document it: not from a normal vector.
    """
    a, b, c = z[:-2, :-2], z[:-2, 1:-1], z[:-2, 2:]
    d, f = z[1:-1, :-2], z[1:-1, 2:]
    g, h, i = z[2:, :-2], z[2:, 1:-1], z[2:, 2:]
    dzdx = ((c + 2 * f + i) - (a + 2 * d + g)) / (8 * res_x)
    dzdy = ((g + 2 * h + i) - (a + 2 * b + c)) / (8 * res_y)  # towards the south
    slope = np.arctan(np.hypot(dzdx, dzdy))
    aspect = np.arctan2(dzdy, -dzdx)
    zenith = math.radians(90 - alt)
    azimuth_math = math.radians((360.0 - az + 90.0) % 360.0)
    cang = math.cos(zenith) * np.cos(slope) + math.sin(zenith) * np.sin(slope) * np.cos(
        azimuth_math - aspect
    )
    out = np.zeros_like(z)
    out[1:-1, 1:-1] = 1 + 254 * np.maximum(cang, 0)
    return out


@pytest.mark.parametrize(("az", "alt"), [(315, 45), (0, 30), (90, 60), (200, 15), (45, 80)])
def test_hillshade_matches_gdaldem_formula(az: float, alt: float) -> None:
    from station.scene.dem import load_dem

    dem = load_dem("sample:jacksboro")
    z = dem.elevation[100:180, 150:260]
    ours = hillshade(z, dem.cell_x, dem.cell_y, az, alt)
    ref = _gdaldem_hillshade(z, dem.cell_x, dem.cell_y, az, alt)
    np.testing.assert_allclose(ours, ref, atol=1e-9)
    assert (ours[0] == 0).all() and (ours[:, -1] == 0).all()  # the nodata ring
    assert ours[1:-1, 1:-1].min() >= 1.0
    assert (np.rint(ours) == np.rint(ref)).all()  # pixel for pixel after rounding


def test_hillshade_compute_edges_on_plane() -> None:
    a, b = 0.3, -0.2
    z = plane(a, b)
    hs = hillshade(z, 30.0, 20.0, 135.0, 40.0, compute_edges=True)
    s = sun_vector(135.0, 40.0)
    n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1)
    np.testing.assert_allclose(hs, 1 + 254 * max(0.0, float(n @ s)), atol=1e-9)


def test_sun_vector_convention() -> None:
    np.testing.assert_allclose(sun_vector(90, 0), [1, 0, 0], atol=1e-15)  # east
    np.testing.assert_allclose(sun_vector(0, 0), [0, 1, 0], atol=1e-15)  # north
    np.testing.assert_allclose(sun_vector(0, 90), [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize(("az", "alt"), [(315, 45), (0, 30), (90, 60), (200, 15), (45, 80)])
def test_float32_hillshade_rounds_as_gdaldem(az: float, alt: float) -> None:
    """The 8-bit path (float32, for a PNG) is within 1e-4 DN of the float64 formula, so it
    rounds the same except on a value that close to a half level (gdaldem, float32 too,
    differs there as well)."""
    from station.scene.dem import load_dem

    dem = load_dem("sample:jacksboro")
    z = dem.elevation[100:180, 150:260]
    ours = hillshade(z, dem.cell_x, dem.cell_y, az, alt, dtype=np.float32)
    ref = _gdaldem_hillshade(z, dem.cell_x, dem.cell_y, az, alt)
    assert ours.dtype == np.float32
    np.testing.assert_allclose(ours, ref, atol=1e-4)
    clear = np.abs(np.abs(ref - np.floor(ref)) - 0.5) > 1e-4  # not at a rounding boundary
    assert clear.mean() > 0.99
    assert (np.rint(ours) == np.rint(ref))[clear].all()


@settings(max_examples=30, deadline=None)
@given(
    st.integers(2, 40),
    st.integers(2, 40),
    st.integers(1, 7),
    st.sampled_from(["extrapolate", "replicate"]),
    st.integers(0, 2**32 - 1),
)
def test_row_blocks_equal_one_block(h: int, w: int, rows: int, edges: str, seed: int) -> None:
    """However the rows are split into blocks, the gradients are those of the whole grid."""
    from station.scene.orientation import _horn_blocks

    z = np.random.default_rng(seed).normal(size=(h, w)).cumsum(axis=0) * 10.0
    whole = np.concatenate(
        [gx.copy() for *_, gx, _ in _horn_blocks(z, 3.0, 2.0, 1.5, edges, np.float64, rows=h)]
    )
    spans, parts = [], []
    for r0, r1, gx, _ in _horn_blocks(z, 3.0, 2.0, 1.5, edges, np.float64, rows=rows):
        spans.append((r0, r1))
        parts.append(gx.copy())  # the buffers are reused by the next block
    split = np.concatenate(parts)
    assert spans[0][0] == 0 and spans[-1][1] == h
    np.testing.assert_array_equal(split, whole)
    p = np.pad(z * 1.5, 1, mode="edge") if edges == "replicate" else None
    if p is not None:  # replicate: the textbook stencil on the edge-padded grid
        cols = p[:, 2:] - p[:, :-2]
        ref = (cols[:-2] + 2 * cols[1:-1] + cols[2:]) / (8 * 3.0)
        np.testing.assert_allclose(whole, ref, rtol=1e-12, atol=1e-9)


def test_bad_dtype_and_edges_are_refused() -> None:
    z = plane(0.1, 0.2)
    with pytest.raises(ValueError, match="dtype"):
        hillshade(z, 1.0, 1.0, dtype=np.float16)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="edges"):
        horn_normals(z, 1.0, 1.0, edges="wrap")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="2-D"):
        horn_gradients(np.zeros((1, 5)), 1.0, 1.0)
