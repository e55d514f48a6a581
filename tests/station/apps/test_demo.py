"""``station demo``: its day plan, and a short run through a real device."""

from __future__ import annotations

import json
from datetime import date, timedelta
from pathlib import Path

import pytest

from station.apps.cli import main
from station.apps.demo import DemoPlan, day_times, format_table
from station.physics.sun import sun_position


def test_the_day_runs_from_sunrise_to_sunset_in_steps_of_local_time() -> None:
    plan = DemoPlan()
    times = day_times(plan)
    lat, lon = plan.lat, plan.lon
    for t in (times[0], times[-1]):  # sunrise and sunset: the sun's centre at -0.83 degree
        assert sun_position(t, lat, lon).true_elevation == pytest.approx(-0.833, abs=0.02)
    assert times[0].hour == 6 and times[-1].hour == 20  # June at 84.4 W, in EDT
    assert all(t.minute in (0, 30) and t.second == 0 for t in times[1:-1])
    assert all(b - a <= timedelta(minutes=30) for a, b in zip(times, times[1:], strict=False))
    assert all(sun_position(t, lat, lon).elevation > 0 for t in times[1:-1])
    assert times[0].utcoffset() == timedelta(hours=-4)


def test_winter_days_are_shorter_and_the_frames_can_be_capped() -> None:
    summer = day_times(DemoPlan())
    winter = day_times(DemoPlan(day=date(2026, 12, 21), utc_offset_h=-5.0))
    assert len(winter) < len(summer)
    capped = day_times(DemoPlan(max_frames=3))
    assert len(capped) == 3 and capped[0] == summer[0] and capped[-1] == summer[-1]


def test_polar_night_has_no_day() -> None:
    with pytest.raises(ValueError, match="no sunrise"):
        day_times(DemoPlan(lat=80.0, day=date(2026, 12, 21)))


@pytest.mark.integration
def test_demo_writes_frames_and_a_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # --frames (hidden) caps the day at 3 frames and the hazes at 10 km and clear
    assert main(["demo", "--out", str(tmp_path), "--frames", "3"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    updates, frames = summary["updates"], summary["frames"]
    assert len(updates) == len(frames) == 3 + 1 + 2
    for u in updates:
        assert set(u) == {"change", "wire", "update_ms"}
        assert set(u["wire"]) == {"bytes", "luts", "banks", "passes"}
        assert u["update_ms"] > 0 and u["wire"]["bytes"] >= 0
    first, later = updates[0], updates[1:]
    assert first["change"] == "scene" and first["wire"]["banks"] >= 1
    assert all(u["wire"]["banks"] == 0 for u in later[:2])  # sun moves load no bank
    assert all(
        u["wire"]["bytes"] < first["wire"]["bytes"] for u in later if u["wire"]["banks"] == 0
    )  # without a bank, an update is only tables
    assert updates[1]["change"] == "time" and updates[-2]["change"] == "haze"
    assert updates[-2]["wire"]["passes"] >= 1 and updates[-1]["wire"]["passes"] == 0
    for f in frames:
        png = tmp_path / f["file"]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        e = f["error"]
        assert 0 <= e["rmse"] <= e["max"] and e["p99"] <= e["max"] + 1e-9
        assert e["rmse"] < 8 and e["max"] < 40
    per_frame = summary["error"]["per_frame"]
    agg = summary["error"]["aggregate"]
    assert per_frame == [f["error"] for f in frames]
    assert min(e["rmse"] for e in per_frame) <= agg["rmse"] <= max(e["rmse"] for e in per_frame)
    assert agg["max"] == pytest.approx(max(e["max"] for e in per_frame), abs=1e-3)
    assert max(e["p99"] for e in per_frame) >= agg["p99"] - 0.01
    assert (tmp_path / summary["sheet"]).read_bytes()[:4] == b"\x89PNG"
    assert [f["sweep"] for f in frames] == ["day"] * 3 + ["haze"] * 3
    out = capsys.readouterr().out
    assert format_table(summary) in out and "error over all" in out
