"""The accuracy targets on the Jacksboro DEM (constant albedo, sun 315/45, DESIGN section 6)."""

from __future__ import annotations

import dataclasses

import pytest

from protocol.profile import Profile, get_profile
from station.aspect import Aspect
from station.compiler.metrics import ErrorStats
from station.controller import Station

pytestmark = pytest.mark.slow

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


ALU16 = dataclasses.replace(get_profile("gmr270"), name="alu16", alu_bits=16)


def _error(coding: str, profile: str | Profile = "gmr270") -> ErrorStats:
    from station.scene.bundle import load_scene

    from ..device_link import DeviceLink

    scene = load_scene("sample:jacksboro", coding=coding)
    st = Station(DeviceLink(profile, engine="staged"), scene)
    st.apply(SUN)
    return st.error()


@pytest.mark.parametrize("profile", ["gmr270", ALU16], ids=["gmr270", "alu16"])
def test_jacksboro_targets(profile: str | Profile) -> None:
    paper = _error("paper44", profile)
    assert 3.0 <= paper.rmse <= 5.0  # the paper's coding: about 4-5 DN RMS
    palette = _error("palette", profile)
    assert palette.rmse <= 0.75 * paper.rmse
    assert palette.max <= paper.max + 1.0
    linear3 = _error("linear3", profile)
    assert linear3.rmse <= 0.6 and linear3.max <= 2.0
    pair = _error("pair88", "extended")
    assert pair.rmse <= 0.4 and pair.max <= 1.0
