"""High-level session commands (scene, sun, time, haze, apply, snapshot) on an in-process device."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from station.errors import ScriptError
from station.files.images import frame_crc, load_image
from station.physics.sun import sun_position
from station.sessions import Session, run_text

from ..device_link import DeviceLink


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    s = Session(DeviceLink(), input_dir=tmp_path, output_dir=tmp_path)
    yield s
    s.link.close()


def run(session: Session, text: str):
    return run_text(text, session, out=None)


def test_a_sun_move_is_one_cheap_update(session: Session, tmp_path: Path) -> None:
    result = run(
        session,
        "scene sample:jacksboro\nsun 315 45\napply\nsnapshot a.png\n"
        "expect error-rms<=6 error-max<=18\n"
        "sun 135 30\napply\nsnapshot b.png\n",
    )
    first, second = result.updates
    assert first.change == "scene" and second.change == "sun"
    assert second.wire.banks == 0 and second.wire.bytes < first.wire.bytes / 10
    a, b = load_image(tmp_path / "a.png"), load_image(tmp_path / "b.png")
    assert a.shape == b.shape == (*session.station.scene.attributes.mask.shape, 3)
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(b, session.station.frame())


def test_pending_edits_are_applied_by_snapshot_and_expect(session: Session) -> None:
    result = run(
        session,
        "scene sample:jacksboro\nsun 200 30\nexpect error-rms<=6\nhaze 20\nsnapshot x.png\n",
    )
    assert [u.change for u in result.updates] == ["scene", "haze"]
    assert session.station.aspect.visibility_km == 20.0


def test_an_error_bound_that_fails_stops_with_its_line(session: Session) -> None:
    with pytest.raises(ScriptError, match="error-rms is .* expected <= 0.01") as info:
        run(session, "scene sample:jacksboro\napply\nexpect error-rms<=0.01\nstatus\n")
    assert info.value.line == 3


def test_time_needs_a_place(session: Session) -> None:
    with pytest.raises(ScriptError, match="time \\+ lat \\+ lon") as info:
        run(session, "scene sample:jacksboro\ntime 2026-06-21T12:00-04:00\napply\n")
    assert info.value.line == 3
    run(session, "place 36.7 -84.4\napply\n")
    pos = sun_position(datetime(2026, 6, 21, 16, 0, tzinfo=UTC), 36.7, -84.4)
    assert session.station.aspect.sun() == pytest.approx((pos.azimuth, pos.elevation))
    assert pos.elevation > 60


def test_sun_after_time_wins_and_time_after_sun(session: Session) -> None:
    run(
        session,
        "scene sample:jacksboro\nplace 36.7 -84.4\ntime 2026-06-21T08:00-04:00\nsun 10 20\napply\n",
    )
    assert session.station.aspect.sun() == (10.0, 20.0)
    run(session, "time 2026-06-21T08:00-04:00\napply\n")
    assert session.station.aspect.sun()[0] == pytest.approx(73.6, abs=0.5)


def test_low_level_commands_after_a_scene_make_the_next_apply_reload(session: Session) -> None:
    run(session, "scene sample:jacksboro\napply\n")
    good = frame_crc(session.link.device.frame())
    run(session, "bank 0 fill=0\nlut output 0 0 fn=zero\ncommit\n")
    assert frame_crc(session.link.device.frame()) != good
    result = run(session, "apply\n")
    assert result.updates[-1].wire.banks >= 1  # a fresh station reloads its banks
    assert frame_crc(session.link.device.frame()) == good


def test_same_script_same_frames(tmp_path: Path) -> None:
    text = "scene sample:jacksboro\nsun 100 25\napply\nhaze 10\napply\n"
    crcs = []
    for _ in range(2):
        s = Session(DeviceLink(), output_dir=tmp_path)
        try:
            crcs.append(run_text(text, s, record=True, out=None).crcs)
        finally:
            s.link.close()
    assert crcs[0] == crcs[1] and len(crcs[0]) == 2 and crcs[0][0][1] != crcs[0][1][1]
