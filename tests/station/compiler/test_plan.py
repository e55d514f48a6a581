"""The planner: fewest banks and passes, and PlanErrors that say what would fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol.commands import DisplayMode
from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import PlanError, compile_aspect
from station.compiler.plan import BankInput, NodeInput, NodeKind, make_graph, schedule
from station.compiler.prepare import prepare_scene
from station.compiler.program import Alternative
from station.scene.codings import OrientationKind

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)
GMR = get_profile("gmr270").with_size(64, 64)
EXTENDED = get_profile("extended").with_size(64, 64)


def test_over_budget_request_says_what_would_fit(scene_for):
    scene = scene_for("linear3", photo=True)
    aspect = SUN.with_(albedo="photo", visibility_km=5.0)
    with pytest.raises(PlanError) as info:
        compile_aspect(scene, GMR, aspect)
    err = info.value
    assert (err.banks_needed, err.banks_available) == (11, 8)
    assert err.alternatives == (
        Alternative.CODING_SINGLE,
        Alternative.MONOCHROME,
        Alternative.EXTENDED_PROFILE,
    )
    assert "\n" not in str(err)  # the CLI prints it as one line
    # and each suggestion does fit
    compile_aspect(scene_for("paper44", photo=True), GMR, aspect)
    compile_aspect(scene, GMR, aspect.with_(monochrome=True))
    compile_aspect(scene, EXTENDED, aspect)


def test_over_budget_alternatives_follow_the_request(scene_for):
    small = dataclasses.replace(get_profile("gmr270"), banks=5).with_size(64, 64)
    haze = SUN.with_(visibility_km=5.0, method="multipass")
    with pytest.raises(PlanError) as info:  # a method given: auto may fit
        compile_aspect(scene_for("paper44"), small, haze)
    err = info.value
    assert (err.banks_needed, err.banks_available) == (6, 5)
    assert err.alternatives == (
        Alternative.MONOCHROME,
        Alternative.METHOD_AUTO,
        Alternative.EXTENDED_PROFILE,
    )
    compile_aspect(scene_for("paper44"), small, haze.with_(method="auto"))
    two = dataclasses.replace(get_profile("gmr270"), banks=2).with_size(64, 64)
    with pytest.raises(PlanError) as info:  # three orientation banks: fewer would fit
        compile_aspect(scene_for("linear3"), two, SUN)
    assert info.value.alternatives == (
        Alternative.CODING_SINGLE,
        Alternative.CODING_PAIR,
        Alternative.EXTENDED_PROFILE,
    )
    assert (info.value.banks_needed, info.value.banks_available) == (3, 2)


def test_scene_larger_than_the_frame(scene_for):
    small = dataclasses.replace(
        get_profile("gmr270"), width=32, height=32, max_width=32, max_height=32
    )
    with pytest.raises(PlanError, match=r"64x48 pixels does not fit .*at most 32x32") as info:
        compile_aspect(scene_for("paper44"), small, SUN)
    assert info.value.alternatives == (Alternative.SMALLER_SCENE, Alternative.LARGER_FRAME)
    assert info.value.banks_needed is None
    # a profile that may grow its frame takes the scene (extended: up to 4096 x 4096)
    grow = dataclasses.replace(get_profile("extended"), width=32, height=32)
    assert compile_aspect(scene_for("paper44"), grow, SUN).frame == (48, 64)


def test_pair88_needs_bank_pairs(scene_for):
    with pytest.raises(PlanError) as info:
        compile_aspect(scene_for("pair88"), GMR, SUN)
    assert info.value.alternatives == (
        Alternative.BANK_PAIRS,
        Alternative.CODING_SINGLE,
        Alternative.CODING_LINEAR3,
    )
    compile_aspect(scene_for("pair88"), EXTENDED, SUN)
    compile_aspect(scene_for("palette"), GMR, SUN)


def test_photo_aspect_on_a_constant_scene(scene_for):
    with pytest.raises(PlanError, match="no albedo banks") as info:
        compile_aspect(scene_for("paper44"), GMR, SUN.with_(albedo="photo"))
    assert info.value.alternatives == (Alternative.CONSTANT_ALBEDO, Alternative.PHOTO_SCENE)


@pytest.mark.parametrize(
    ("coding", "kind"),
    [
        ("paper44", OrientationKind.SINGLE),
        ("palette", OrientationKind.SINGLE),
        ("pair88", OrientationKind.PAIR),
        ("linear3", OrientationKind.LINEAR3),
    ],
)
def test_the_banks_give_the_orientation_kind(scene_for, coding, kind):
    scene = scene_for(coding)
    assert scene.orientation_kind is kind
    assert prepare_scene(scene, (64, 64)).kind is kind


@pytest.mark.parametrize("kind", list(OrientationKind))
def test_fewest_banks_and_passes(kind):
    # constant albedo, no haze: the orientation banks only, no pass, live display
    s = schedule(make_graph(kind, False, False, False), "cascade", 2, 8)
    assert s.scene_banks == list(kind.banks)
    assert all(not st.passes for st in s.steps) and s.live is not None
    # haze, monochrome, cascade: shading cascaded into the haze, still no pass and no work bank
    s = schedule(make_graph(kind, False, True, True), "cascade", 2, 8)
    assert "depth" in s.scene_banks
    if kind != OrientationKind.LINEAR3:
        assert not s.work_banks and all(not st.passes for st in s.steps)
    else:  # the cascade holds partial -> final; the haze reads final's work bank
        assert s.work_banks == ["final"]
    # the same by write-back: one work bank and two passes (one for linear3's extra stage)
    m = schedule(make_graph(kind, False, True, True), "multipass", 2, 8)
    n = sum(len(st.passes) for st in m.steps)
    assert n == (3 if kind == OrientationKind.LINEAR3 else 2) and m.display_banks is not None


def test_colour_plan_uses_banks_display(scene_for):
    prog = compile_aspect(scene_for("paper44", photo=True), GMR, SUN.with_(albedo="photo"))
    assert prog.plan.display.mode == DisplayMode.BANKS and prog.plan.per_channel
    assert len(prog.plan.passes) == 3
    assert {"albedo_r", "albedo_g", "albedo_b"} <= set(prog.plan.scene_banks)
    # the JSON form keeps every field for the reports
    js = prog.plan.to_json()
    assert js["display"] == str(prog.plan.display) and js["passes"] == list(prog.plan.passes)


def test_graph_nodes_are_typed():
    nodes = make_graph(OrientationKind.LINEAR3, photo=False, hazy=True, mono=True)
    assert [n.kind for n in nodes] == [NodeKind.PARTIAL, NodeKind.FINAL, NodeKind.HAZE]
    assert nodes[1].a == NodeInput("partial") and nodes[1].b == BankInput("nz")
    assert nodes[2].node_input() == "final" and nodes[2].banks_read() == ["depth"]


def test_sun_sweep_compiles_each_aspect(scene_for):
    """Every sun of a sweep compiles (what the removed timing test also exercised)."""
    scene = scene_for("palette")
    for az in np.linspace(0, 350, 10):
        prog = compile_aspect(scene, GMR, SUN.with_(sun_azimuth=float(az)))
        assert prog.plan.scene_banks == {"orient": 0} and not prog.passes
