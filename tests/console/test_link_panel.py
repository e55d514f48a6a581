"""The link panel's protocol log: the link's frames as lines, new ones appended, filtered."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pytestqt.qtbot import QtBot

from station.aspect import Aspect
from station.console.link_panel import LinkPanel, protocol_line, skipped_text
from station.controller import Station, UpdateReport
from station.operator.events import UpdateApplied
from station.scene.bundle import build_scene
from station.transport.stats import LogEntry
from tests.station.device_link import DeviceLink

T0 = 1_700_000_000.25


def _entries(n: int) -> list[LogEntry]:
    out: list[LogEntry] = []
    for i in range(n):
        out.append(LogEntry(T0 + i, "sent", "STATUS", i, 0))
        out.append(LogEntry(T0 + i + 0.001, "received", "STATUS", i, 21))
    return out


def test_line_says_direction_opcode_seq_size_and_code() -> None:
    line = protocol_line(LogEntry(T0, "received", "ERROR", 7, 30, "OUT_OF_RANGE"))
    assert line.endswith(".250 < ERROR seq 7 30 B OUT_OF_RANGE")
    assert protocol_line(LogEntry(T0, "sent", "LOAD_BANK", None, 4101)).endswith(
        "> LOAD_BANK seq - 4101 B"
    )


@pytest.fixture
def panel(qtbot: QtBot) -> LinkPanel:
    p = LinkPanel()
    qtbot.addWidget(p)
    return p


def test_snapshots_append_only_new_frames(panel: LinkPanel) -> None:
    log = _entries(2)
    panel.show_protocol(log)
    panel.show_protocol(log)  # nothing new
    assert panel.protocol.toPlainText().count("STATUS") == 4
    panel.show_protocol(log + [LogEntry(T0 + 9, "sent", "COMMIT", 9, 0)])
    lines = panel.protocol.toPlainText().splitlines()
    assert len(lines) == 5 and "COMMIT seq 9" in lines[-1]


def test_the_filter_keeps_matching_protocol_lines(panel: LinkPanel) -> None:
    log = _entries(3) + [LogEntry(T0 + 5, "received", "ERROR", 5, 9, "BUSY")]
    panel.show_protocol(log)
    panel.filter.setText("ERROR")
    assert panel.protocol.toPlainText().splitlines() == [
        protocol_line(LogEntry(T0 + 5, "received", "ERROR", 5, 9, "BUSY"))
    ]
    panel.show_protocol(log + [LogEntry(T0 + 6, "sent", "RESET", 6, 4)])
    assert "RESET" not in panel.protocol.toPlainText()  # filtered out as it arrives
    panel.filter.setText("")
    assert len(panel.protocol.toPlainText().splitlines()) == 8


@pytest.fixture(scope="module")
def station_reports() -> Iterator[tuple[UpdateReport, UpdateReport, UpdateReport]]:
    link = DeviceLink()
    try:
        station = Station(link, build_scene("synthetic:64x48:1"))
        first = station.apply(Aspect(sun_azimuth=315.0, sun_elevation=45.0))
        haze = station.apply(Aspect(sun_azimuth=315.0, sun_elevation=45.0, visibility_km=8.0))
        same = station.apply(Aspect(sun_azimuth=315.0, sun_elevation=45.0, visibility_km=8.0))
        yield first, haze, same
    finally:
        link.close()


def test_last_update_says_what_the_planner_skipped(
    panel: LinkPanel, station_reports: tuple[UpdateReport, UpdateReport, UpdateReport]
) -> None:
    first, haze, same = station_reports
    assert first.wire.banks == len(first.plan.scene_banks)
    assert "scene banks" not in skipped_text(first)  # a fresh device: every bank sent
    text = skipped_text(haze)
    kept, total = len(haze.plan.scene_banks) - haze.wire.banks, len(haze.plan.scene_banks)
    assert kept > 0 and f"{kept} of {total} scene banks (already loaded)" in text
    if haze.plan.cascade:
        assert "no pass for " + ", ".join(haze.plan.cascade) in text
    if haze.wire.passes < len(haze.plan.passes):
        assert "passes (inputs unchanged)" in text
    for note in haze.plan.notes():
        assert note in text
    assert skipped_text(same).startswith("skipped: everything")
    panel.show_update(UpdateApplied(haze, haze.frame, None))
    assert panel.skipped.text() == text
