"""Device pixels against the float64 reference, for every case x coding x method."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from station.aspect import Aspect
from station.compiler.metrics import error_stats
from station.controller import reference_for
from station.scene.attributes import SceneAttributes
from station.scene.bundle import SceneBundle

SUN = dict(sun_azimuth=135.0, sun_elevation=35.0)

# (rmse, max) bounds in DN on the synthetic 48 x 64 scene; the orientation coding dominates
# paper44 (4 + 4 bits), the others come close to the 0.29 DN rounding floor.
BOUNDS = {
    "paper44": (8.0, 45.0),
    "palette": (6.0, 45.0),
    "linear3": (0.6, 3.0),
    "pair88": (0.6, 3.0),
}  # the cliff widens the slope range the codings span
CASES = [
    # (albedo, visibility, monochrome)
    ("constant", math.inf, False),
    ("constant", 4.0, False),
    ("constant", 4.0, True),
    ("photo", math.inf, True),
    ("photo", math.inf, False),
    ("photo", 4.0, True),
    ("photo", 4.0, False),
]


def _profile(coding: str) -> str:
    return "extended" if coding == "pair88" else "gmr270"


def _fits(coding: str, albedo: str, mono: bool) -> bool:
    """Requests that fit gmr270's 8 banks (linear3 + colour albedo: PlanError, tested apart)."""
    return not (coding == "linear3" and albedo == "photo" and not mono)


@pytest.mark.parametrize("method", ["cascade", "multipass"])
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}-{'mono' if c[2] else 'rgb'}")
@pytest.mark.parametrize("coding", ["paper44", "palette", "linear3", "pair88"])
def test_error_against_reference(coding, case, method, scene_for, station_for):
    albedo, vis, mono = case
    if not _fits(coding, albedo, mono):
        pytest.skip("does not fit gmr270 (PlanError tested separately)")
    scene = scene_for(coding, photo=albedo == "photo", sky=True)
    st = station_for(scene, _profile(coding))
    aspect = Aspect(
        **SUN,
        visibility_km=vis,
        albedo=albedo,
        monochrome=mono,
        method=method,
        colour=(0.9, 0.8, 0.6) if not mono else (1.0, 1.0, 1.0),
    )
    st.apply(aspect)
    frame = st.frame()
    err = error_stats(frame, st.reference())
    rmse, mx = BOUNDS[coding]
    if math.isfinite(vis):  # haze compresses the contrast: the same coding errs less
        rmse, mx = max(0.6 * rmse, 0.35), mx
    assert err.rmse <= rmse, err
    assert err.max <= mx, err
    # the sky rows (mask False) show exactly what the reference shows there
    sky = ~np.asarray(scene.attributes.mask)
    assert np.abs(frame[sky] - st.reference()[sky]).max() <= 0.5 + 1e-9


@pytest.mark.parametrize("coding", ["paper44", "linear3", "pair88"])
@pytest.mark.parametrize(
    "case",
    [
        ("constant", 3.0, False),
        ("constant", 3.0, True),
        ("photo", 3.0, True),
        ("photo", math.inf, True),
        ("photo", 3.0, False),
    ],
    ids=lambda c: f"{c[0]}-{c[1]}-{'mono' if c[2] else 'rgb'}",
)
def test_multipass_equals_cascade(coding, case, scene_for, station_for):
    albedo, vis, mono = case
    if coding == "linear3" and albedo == "photo" and not mono:
        pytest.skip("does not fit gmr270")
    scene = scene_for(coding, photo=albedo == "photo", sky=True)
    frames, plans = [], []
    for method in ("multipass", "cascade"):
        st = station_for(scene, _profile(coding))
        report = st.apply(
            Aspect(**SUN, visibility_km=vis, albedo=albedo, monochrome=mono, method=method)
        )
        frames.append(np.asarray(st.link.read_frame()))
        plans.append(report.plan)
    assert plans[0].method == "multipass" and plans[1].method == "cascade"
    if len(plans[0].evaluations) > 1:  # two evaluations: write-back vs PREVIOUS
        assert plans[0].passes != plans[1].passes and plans[1].cascade
    np.testing.assert_array_equal(frames[0], frames[1])


def test_outside_scene_shows_the_sky(scene_for, station_for):
    """Device pixels right and below the scene show the reference's sky value (haze)."""
    scene = scene_for("palette", sky=False)
    st = station_for(scene, size=(80, 72))
    st.apply(Aspect(**SUN, visibility_km=2.0))
    full = np.asarray(st.link.read_frame())
    h, w = np.asarray(scene.attributes.mask).shape
    sky_ref = reference_for(_sky_scene(scene), Aspect(**SUN, visibility_km=2.0), st.tone)[0, 0]
    outside = np.concatenate([full[h:].reshape(-1, 3), full[:h, w:].reshape(-1, 3)])
    assert outside.size and np.all(np.abs(outside - sky_ref) <= 0.5)
    assert sky_ref.max() > 100  # hazy horizon, not black


def _sky_scene(scene: SceneBundle) -> SceneBundle:
    """One sky pixel (no terrain), otherwise ``scene``."""
    sky = SceneAttributes(
        normals=np.array([[[0.0, 0.0, 1.0]]]),
        albedo=np.zeros((1, 1, 3)),
        depth=np.zeros((1, 1)),
        mask=np.zeros((1, 1), bool),
    )
    return dataclasses.replace(scene, attributes=sky)


@pytest.mark.parametrize("tone", [(1.0, 2.2), (1.6, 1.0), (0.7, 1.8)])
@pytest.mark.parametrize(
    "case",
    [
        ("constant", math.inf, False),
        ("constant", 6.0, True),
        ("photo", 6.0, True),
        ("photo", math.inf, False),
    ],
)
def test_tone_curve_is_the_reference_one(tone, case, scene_for):
    from station.controller import Station
    from station.physics.tone import ToneCurve

    from ..device_link import DeviceLink

    albedo, vis, mono = case
    scene = scene_for("pair88", photo=albedo == "photo", sky=True)
    st = Station(
        DeviceLink("extended", engine="staged", size=(64, 64)),
        scene,
        tone=ToneCurve(gain=tone[0], gamma=tone[1]),
    )
    st.apply(Aspect(**SUN, visibility_km=vis, albedo=albedo, monochrome=mono))
    err = error_stats(st.frame(), st.reference())
    assert err.rmse <= 0.6 and err.max <= 3.5, err
