"""Incremental updates: only what changed goes on the wire, and only the passes it needs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import commands as c
from station.aspect import Aspect
from station.compiler.metrics import error_stats

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)


def assert_fresh(st, scene, station_for) -> None:
    """The incrementally updated picture is byte for byte what a fresh device shows."""
    fresh = station_for(scene, st.profile.name, (st.profile.height, st.profile.width))
    fresh.apply(st.aspect)
    np.testing.assert_array_equal(st.link.read_frame(), fresh.link.read_frame())


@pytest.mark.parametrize("coding", ["paper44", "palette"])
def test_sun_move_costs_under_a_kilobyte_and_no_bank(coding, scene_for, station_for):
    st = station_for(scene_for(coding))
    first = st.apply(SUN)
    assert first.wire.banks == 1 and first.change == "scene"
    for az, el in ((300.0, 40.0), (200.0, 20.0), (90.0, 60.0), (250.0, 0.5), (250.0, -3.0)):
        n0 = len(st.link.commands)
        rep = st.apply(SUN.with_(sun_azimuth=az, sun_elevation=el))
        sent = st.link.commands[n0:]
        assert rep.change == "sun"
        assert rep.wire.bytes < 1024, rep.wire
        assert rep.wire.banks == 0 and rep.wire.passes == 0
        assert not any(isinstance(x, c.LoadBank) for x in sent)
        assert sum(isinstance(x, c.Commit) for x in sent) == 1
        # only input LUT entries moved: the output LUTs do not depend on the sun
        assert all(x.kind == c.LutKind.INPUT for x in sent if isinstance(x, c.LoadLut))
        assert_fresh(st, scene_for(coding), station_for)


def test_no_change_sends_nothing(scene_for, station_for):
    st = station_for(scene_for("linear3"))
    st.apply(SUN.with_(visibility_km=5.0))
    n0, b0 = len(st.link.commands), st.link.stats.bytes_sent
    rep = st.apply(SUN.with_(visibility_km=5.0))
    assert rep.change == "none"
    assert rep.wire.bytes == 0 and rep.wire.luts == 0 and rep.wire.passes == 0
    assert len(st.link.commands) == n0 and st.link.stats.bytes_sent == b0


def test_haze_only_change_runs_one_pass_in_multipass_mono(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    aspect = SUN.with_(visibility_km=8.0, method="multipass", monochrome=True)
    first = st.apply(aspect)
    assert first.wire.passes == 2  # shading -> work bank, haze -> display bank
    n0 = len(st.link.commands)
    rep = st.apply(aspect.with_(visibility_km=3.0))
    sent = st.link.commands[n0:]
    assert rep.change == "haze"
    assert rep.wire.passes == 1 and rep.wire.banks == 0
    passes = [x for x in sent if isinstance(x, c.TriggerPass)]
    assert len(passes) == 1 and sum(isinstance(x, c.Commit) for x in sent) == 1
    # the pass that ran is the haze pass: it is the one reading the depth bank
    assert rep.plan.passes[-1].startswith("haze")
    assert_fresh(st, scene_for("paper44"), station_for)


def test_sun_change_in_multipass_reruns_both_passes(scene_for, station_for):
    st = station_for(scene_for("paper44"))
    aspect = SUN.with_(visibility_km=8.0, method="multipass", monochrome=True)
    st.apply(aspect)
    rep = st.apply(aspect.with_(sun_azimuth=250.0))
    assert rep.wire.passes == 2
    assert_fresh(st, scene_for("paper44"), station_for)


def test_colour_haze_change_reruns_only_visibility_passes(scene_for, station_for):
    st = station_for(scene_for("palette"))
    aspect = SUN.with_(visibility_km=8.0, method="multipass")
    assert st.apply(aspect).wire.passes == 4  # shading once, haze per channel
    rep = st.apply(aspect.with_(visibility_km=4.0))
    assert rep.wire.passes == 3
    assert_fresh(st, scene_for("palette"), station_for)


def test_constant_albedo_loads_no_albedo_bank_and_no_haze_no_depth(scene_for, station_for):
    scene = scene_for("paper44", photo=True)  # the scene has albedo banks, unused here
    st = station_for(scene)
    rep = st.apply(SUN)
    assert set(rep.plan.scene_banks) == {"orient"}
    assert rep.wire.banks == 1 and rep.plan.passes == ()
    hazy = st.apply(SUN.with_(visibility_km=5.0, monochrome=True))
    assert "depth" in hazy.plan.scene_banks and "albedo_g" not in hazy.plan.scene_banks
    assert hazy.wire.banks == 1  # only the depth bank is new
    photo = st.apply(SUN.with_(albedo="photo", monochrome=True))
    assert "albedo_g" in photo.plan.scene_banks and "depth" not in photo.plan.scene_banks


def test_method_switch_and_back_is_correct(scene_for, station_for):
    """The mirrored state stays right through program changes (every switch checked)."""
    st = station_for(scene_for("linear3", photo=True, sky=True))
    sequence = [
        SUN,
        SUN.with_(visibility_km=3.0),
        SUN.with_(visibility_km=3.0, method="multipass"),
        SUN.with_(albedo="photo", monochrome=True),
        SUN.with_(albedo="photo", monochrome=True, visibility_km=2.0, method="multipass"),
        SUN.with_(albedo="photo", monochrome=True, visibility_km=2.0, method="cascade"),
        SUN.with_(sun_azimuth=100.0),
        SUN,
    ]
    for aspect in sequence:
        st.apply(aspect)
        assert_fresh(st, scene_for("linear3", photo=True, sky=True), station_for)
        err = error_stats(st.frame(), st.reference())
        assert err.max <= 3.0, (aspect, err)
    assert st.apply(SUN).wire.bytes == 0


def test_time_of_day_sequence_and_night(scene_for, station_for):
    from datetime import UTC, datetime

    st = station_for(scene_for("palette"))
    base = Aspect(
        time=datetime(2024, 6, 21, 12, tzinfo=UTC),
        lat=36.7,
        lon=-84.4,
        visibility_km=20.0,
        monochrome=True,
    )
    for hour in (10, 14, 18, 23, 3):
        aspect = base.with_(time=datetime(2024, 6, 21, hour, tzinfo=UTC))
        rep = st.apply(aspect)
        assert_fresh(st, scene_for("palette"), station_for)
        err = error_stats(st.frame(), st.reference())
        assert err.rmse <= 6.0, (hour, err)  # the palette coding's bound on this scene
        assert rep.change in ("time", "scene")
    assert not math.isnan(st.aspect.sun()[1])


def test_a_night_sun_move_in_a_multipass_plan_sends_nothing(scene_for, station_for):
    # linear3 colour with haze on gmr270 shares its work banks between channels, so the
    # passes' own signatures cannot show that the picture stays: the whole program does
    scene = scene_for("linear3", sky=True)
    st = station_for(scene)
    night = Aspect(sun_azimuth=100.0, sun_elevation=-12.0, visibility_km=8.0, method="multipass")
    assert st.apply(night).wire.passes > 0
    frame = st.link.read_frame()
    n0 = len(st.link.commands)
    rep = st.apply(night.with_(sun_azimuth=200.0))
    assert rep.change == "sun"
    assert rep.wire.bytes == 0 and rep.wire.passes == 0 and rep.wire.luts == 0
    assert not [x for x in st.link.commands[n0:] if not isinstance(x, c.Status)]
    np.testing.assert_array_equal(st.link.read_frame(), frame)
    assert_fresh(st, scene, station_for)
    # a change that matters still goes out
    assert st.apply(night.with_(visibility_km=3.0)).wire.passes > 0
    assert_fresh(st, scene, station_for)
