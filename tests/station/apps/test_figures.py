"""``station figures``: three sheets rendered through a real device, and their JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from station.apps.cli import main
from station.apps.figures import FIGURES, render_figures

pytestmark = pytest.mark.integration


def test_figures_are_written_with_their_errors(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["figures", "--out", str(tmp_path), "--panels", "2"]) == 0
    record = json.loads((tmp_path / "figures.json").read_text())
    for spec in FIGURES:
        sheet = record[spec.key]
        with Image.open(tmp_path / sheet["file"]) as img:
            pixels = np.asarray(img.convert("RGB"))
        assert pixels.shape[0] > 300 and pixels.shape[1] > 600
        assert pixels.std() > 10  # not a blank sheet
        assert len(sheet["frames"]) == 2
        for frame in sheet["frames"]:
            e = frame["error"]
            assert 0 <= e["rmse"] <= e["max"] < 40
            assert f"RMS {e['rmse']:.2f} DN" in frame["title"]
            assert set(frame["wire"]) == {"bytes", "luts", "banks", "passes"}
    assert "fig6" in capsys.readouterr().out


def test_only_one_figure(tmp_path: Path) -> None:
    result = render_figures(tmp_path, panels=1, only=("fig4",), echo=None)
    assert set(result) == {"fig4", "elapsed_s"}
    assert (tmp_path / "fig4.png").exists() and not (tmp_path / "fig5.png").exists()
