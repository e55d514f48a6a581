"""A third profile, a 16-bit ALU in front of the same 8192-entry output LUTs, compiles and
renders every paper case within gmr270's error targets (the profile is data: no code names
it).  The output LUT then reads the top 13 bits of the ALU result (SPEC section 1)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler.metrics import error_stats
from station.controller import Station

from ..device_link import DeviceLink
from .test_pixels import BOUNDS

ALU16 = dataclasses.replace(get_profile("gmr270"), name="alu16", alu_bits=16)
SUN = dict(sun_azimuth=135.0, sun_elevation=35.0)
CASES = {  # the paper's cases: (albedo, visibility, monochrome, shading)
    "illumination": ("constant", math.inf, False, True),
    "albedo-x-shading-mono": ("photo", math.inf, True, True),
    "albedo-x-shading-colour": ("photo", math.inf, False, True),
    "case2-visibility": ("photo", 4.0, False, False),
    "eq5-mono": ("photo", 4.0, True, True),
    "eq5-colour": ("photo", 4.0, False, True),
}


def _render(profile: object, scene: object, aspect: Aspect) -> tuple[Station, DeviceLink]:
    link = DeviceLink(profile, engine="staged", size=(64, 64))  # type: ignore[arg-type]
    st = Station(link, scene)  # type: ignore[arg-type]
    st.apply(aspect)
    return st, link


def test_the_profile_differs_only_in_its_alu():
    assert ALU16.output_shift == 3 and get_profile("gmr270").output_shift == 0
    assert ALU16.output_lut_entries == get_profile("gmr270").output_lut_entries


@pytest.mark.parametrize("method", ["cascade", "multipass"])
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("coding", ["paper44", "palette", "linear3"])
def test_every_paper_case_within_the_gmr270_targets(coding, case, method, scene_for):
    albedo, vis, mono, shading = CASES[case]
    if coding == "linear3" and albedo == "photo" and not mono and shading:
        pytest.skip("does not fit 8 banks on either profile (PlanError tested separately)")
    if not shading and coding != "paper44":
        pytest.skip("case 2 reads no orientation bank: one coding is enough")
    scene = scene_for(coding, photo=albedo == "photo", sky=True)
    aspect = Aspect(
        **SUN,
        visibility_km=vis,
        albedo=albedo,
        monochrome=mono,
        method=method,
        shading=shading,
        colour=(0.9, 0.8, 0.6) if not mono else (1.0, 1.0, 1.0),
    )
    errors = []
    for profile in ("gmr270", ALU16):
        st, link = _render(profile, scene, aspect)
        try:
            frame = st.frame()
            errors.append(error_stats(frame, st.reference()))
            sky = ~np.asarray(scene.attributes.mask)
            assert np.abs(frame[sky] - st.reference()[sky]).max() <= 0.5 + 1e-9
        finally:
            link.close()
    gmr, alu16 = errors
    rmse, mx = BOUNDS[coding]
    if math.isfinite(vis):  # haze compresses the contrast (as in test_pixels)
        rmse = max(0.6 * rmse, 0.35)
    assert alu16.rmse <= rmse and alu16.max <= mx, alu16
    # and it is as good as gmr270's, give or take a wider bin of the log domain
    assert alu16.rmse <= gmr.rmse + 0.05 and alu16.max <= gmr.max + 1.0, (gmr, alu16)


def test_the_alu16_program_shifts_less_and_scales_more():
    """The same aspect on both profiles: a product's ALU shift absorbs the 3 dropped bits."""
    from station.compiler import compile_aspect

    from .scenes import make_scene

    scene = make_scene("paper44", photo=True, sky=True)
    aspect = Aspect(**SUN, albedo="photo", monochrome=True)
    shifts = []
    for profile in (get_profile("gmr270"), ALU16):
        prog = compile_aspect(scene, profile.with_size(64, 64), aspect)
        shifts.append([cfg.shift for s in prog.steps for cfg in s.processors.values()])
    assert shifts == [[2], [0]]
