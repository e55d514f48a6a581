"""Atomic updates: a colour update of several steps shows the old picture, then the new one.

Where the bank budget allows, the display banks are double-buffered: every pass writes the
set not on the screen and one last commit switches the display. Each test records the
displayed frame after every write on the line (every COMMIT, TRIGGER_PASS, ...), so a frame
that mixes old and new channels would be seen.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from protocol import commands as c
from protocol.commands import DisplayMode
from protocol.profile import get_profile
from station.aspect import Aspect
from station.compiler import compile_aspect
from station.compiler.program import Alternative

SUN = Aspect(sun_azimuth=315.0, sun_elevation=45.0)
HAZE = SUN.with_(visibility_km=8.0, colour=(0.9, 0.8, 0.6))
PHOTO_HAZE = SUN.with_(visibility_km=6.0, albedo="photo")


class Recorder:
    """Records the displayed frame after every write to the device, and for every pass the
    bank it writes and the banks then on the screen."""

    def __init__(self, link: Any) -> None:
        self.frames: list[np.ndarray] = []
        self.passes: list[tuple[int, tuple[int, ...]]] = []
        dev, port = link.device, link.port
        write, trigger = port.write, dev.trigger_pass

        def recording_write(data: bytes) -> int:
            n = write(data)
            self.frames.append(np.array(dev.frame()))
            return n

        def recording_pass(processor: int) -> None:
            live = dev._state.live  # the device's live state (test-only peek)
            shown = tuple(live.display.banks) if live.display.mode == DisplayMode.BANKS else ()
            self.passes.append((live.routings[processor].bank, shown))
            trigger(processor)

        port.write = recording_write
        dev.trigger_pass = recording_pass

    def clear(self) -> None:
        self.frames.clear()
        self.passes.clear()


def _update(st: Any, rec: Recorder, aspect: Aspect) -> tuple[Any, list[str]]:
    """Apply ``aspect``; return the report and, per recorded frame, old / new / mixed."""
    old = np.array(st.link.device.frame())
    rec.clear()
    report = st.apply(aspect)
    new = np.array(st.link.device.frame())
    seen = [
        "old" if np.array_equal(f, old) else "new" if np.array_equal(f, new) else "mixed"
        for f in rec.frames
    ]
    return report, seen


def _assert_fresh(st: Any, scene: Any, station_for: Any) -> None:
    fresh = station_for(scene, st.profile.name, (st.profile.height, st.profile.width))
    fresh.apply(st.aspect)
    np.testing.assert_array_equal(st.link.read_frame(), fresh.link.read_frame())


@pytest.mark.parametrize(
    ("profile", "coding", "photo", "base"),
    [
        ("extended", "paper44", True, PHOTO_HAZE),  # colour photo + haze: 3 steps
        ("extended", "pair88", True, PHOTO_HAZE.with_(method="multipass")),
        ("extended", "linear3", False, HAZE),
        ("gmr270", "paper44", False, HAZE.with_(method="cascade")),  # 8 banks: just fits
    ],
)
def test_colour_updates_show_old_then_new_never_a_mix(
    profile, coding, photo, base, scene_for, station_for
):
    scene = scene_for(coding, photo=photo, sky=True)
    st = station_for(scene, profile)
    rec = Recorder(st.link)
    st.apply(base)
    assert st.program.plan.atomic is True and len(st.program.steps) > 1
    assert st.program.plan.display_sets is not None
    sets = [tuple(s) for s in st.program.plan.display_sets]
    shown = []
    for aspect in (
        base.with_(visibility_km=3.0),
        base.with_(sun_azimuth=200.0),
        base.with_(visibility_km=20.0, sun_elevation=20.0),
        base,
    ):
        report, seen = _update(st, rec, aspect)
        assert "mixed" not in seen, seen
        assert seen.count("new") >= 1 and seen[-1] == "new"
        # the picture changed once: old frames, then only new ones
        assert seen == sorted(seen, key=lambda s: s == "new"), seen
        # every channel goes into the set not shown (work passes only if their input moved)
        now = tuple(st.program.display.banks)
        assert sorted(b for b, _ in rec.passes if b in now) == sorted(now)
        assert report.wire.passes == len(rec.passes) >= 3
        # no pass (display or work) ever writes a bank on the screen
        assert all(bank not in on for bank, on in rec.passes), rec.passes
        shown.append(now)
        _assert_fresh(st, scene, station_for)
    assert set(shown) == set(sets) and shown[0] != shown[1]  # the sets take turns


def test_going_back_only_switches_and_nothing_changed_sends_nothing(scene_for, station_for):
    scene = scene_for("paper44", photo=True, sky=True)
    st = station_for(scene, "extended")
    rec = Recorder(st.link)
    a, b = PHOTO_HAZE, PHOTO_HAZE.with_(visibility_km=2.0)
    st.apply(a)
    st.apply(b)
    # the set not shown still holds a's picture: going back runs no pass, one commit
    report, seen = _update(st, rec, a)
    assert report.wire.passes == 0 and report.wire.commits == 1 and report.wire.luts == 0
    assert report.wire.bytes < 100 and "mixed" not in seen and seen[-1] == "new"
    _assert_fresh(st, scene, station_for)
    assert st.apply(a).wire.bytes == 0
    # case 2 ignores the sun: a sun move compiles to the same picture, nothing is sent
    flat = a.with_(shading=False)
    st.apply(flat)
    n0 = len(st.link.commands)
    rep = st.apply(flat.with_(sun_azimuth=10.0))
    assert rep.wire.bytes == 0 and rep.wire.passes == 0
    # nothing that changes the device (the link may ask STATUS whether anyone else did)
    assert all(isinstance(x, c.Status) for x in st.link.commands[n0:])


def test_one_channel_change_rewrites_all_three(scene_for, station_for):
    """The price of double buffering: the set not shown is two updates old, so a change of
    one channel's colour re-runs every display pass (the plan's note says so)."""
    scene = scene_for("paper44", sky=True)
    st = station_for(scene, "extended")
    rec = Recorder(st.link)
    st.apply(HAZE)
    report, seen = _update(st, rec, HAZE.with_(colour=(0.9, 0.5, 0.6)))  # green only
    assert report.wire.passes == 3 and "mixed" not in seen
    assert report.plan.display_sets is not None  # double-buffered: all three re-run
    _assert_fresh(st, scene, station_for)


def test_gmr270_without_room_is_not_atomic_and_says_why(scene_for, station_for):
    """paper44 colour photo + haze: 5 scene and 3 display banks fill gmr270's 8."""
    scene = scene_for("paper44", photo=True, sky=True)
    prog = compile_aspect(scene, get_profile("gmr270").with_size(64, 64), PHOTO_HAZE)
    why = prog.plan.not_atomic
    assert prog.plan.atomic is False and prog.plan.display_sets is None and why is not None
    assert not why.live and why.double_needs == 11 and why.banks == 8
    assert {Alternative.MONOCHROME, Alternative.EXTENDED_PROFILE} <= set(why.alternatives)
    # and the hints hold: monochrome and the extended profile are atomic
    assert (
        compile_aspect(
            scene, get_profile("gmr270").with_size(64, 64), PHOTO_HAZE.with_(monochrome=True)
        ).plan.atomic
        is True
    )
    assert (
        compile_aspect(scene, get_profile("extended").with_size(64, 64), PHOTO_HAZE).plan.atomic
        is True
    )
    # the recorder does see the mix there: channel by channel, as before
    st = station_for(scene)
    rec = Recorder(st.link)
    st.apply(PHOTO_HAZE)
    report, seen = _update(st, rec, PHOTO_HAZE.with_(visibility_km=2.0))
    assert "mixed" in seen and report.wire.passes == 3


def test_every_plan_says_whether_it_is_atomic(scene_for):
    scene = scene_for("linear3", photo=True, sky=True)
    gmr = get_profile("gmr270").with_size(64, 64)
    for aspect in (
        SUN,
        SUN.with_(monochrome=True, visibility_km=4.0, method="multipass"),
        SUN.with_(visibility_km=4.0),
        SUN.with_(albedo="photo", monochrome=True),
        SUN.with_(visibility_km=4.0, shading=False, albedo="photo"),
    ):
        plan = compile_aspect(scene, gmr, aspect).plan
        assert isinstance(plan.atomic, bool)
        assert (plan.not_atomic is None) == plan.atomic
    assert compile_aspect(scene, gmr, SUN).plan.atomic is True  # one commit, live


def test_multipass_equals_cascade_double_buffered(scene_for, station_for):
    scene = scene_for("paper44", photo=True, sky=True)
    frames = []
    for method in ("multipass", "cascade"):
        st = station_for(scene, "extended")
        st.apply(PHOTO_HAZE.with_(method=method))
        st.apply(PHOTO_HAZE.with_(method=method, visibility_km=2.5))  # on the second set
        assert st.program.plan.atomic is True
        frames.append(np.asarray(st.link.read_frame()))
        sent = [x for x in st.link.commands if isinstance(x, c.SetDisplay)]
        assert len({tuple(x.banks) for x in sent}) == 2  # both sets were shown
    np.testing.assert_array_equal(frames[0], frames[1])
