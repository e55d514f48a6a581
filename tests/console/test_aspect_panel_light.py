"""The aspect panel's light toggles: cast shadows and sky light forward one edit each and
mirror the model's aspect without echoing it back."""

from __future__ import annotations

from typing import Any

from pytestqt.qtbot import QtBot

from station.aspect import Aspect
from station.console.aspect_panel import AspectPanel


def test_the_shadow_and_sky_light_toggles_edit_the_aspect(qtbot: QtBot) -> None:
    edits: list[dict[str, Any]] = []
    panel = AspectPanel(lambda **fields: edits.append(fields))
    qtbot.addWidget(panel)
    panel.shadows.setChecked(True)
    panel.skylight.setChecked(True)
    assert edits == [{"shadows": True}, {"skylight": True}]
    panel.show_aspect(Aspect(sun_azimuth=300.0, sun_elevation=10.0))  # model -> widgets
    assert not panel.shadows.isChecked() and not panel.skylight.isChecked()
    panel.show_aspect(Aspect(sun_azimuth=300.0, sun_elevation=10.0, skylight=True))
    assert not panel.shadows.isChecked() and panel.skylight.isChecked()
    assert len(edits) == 2  # mirroring sent nothing back
