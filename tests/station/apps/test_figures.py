"""``station figures``: the paper's three sheets, rendered through a real device, meet their
error targets, and the sheets show the frames they name.

The error bounds: Figure 4 is the paper's 4+4-bit coding under constant albedo, whose
target is about 4-5 DN RMS, max about 12 (DESIGN section 6; this scene gives 4.06 RMS,
max 13.6 over the six suns). Figures 5 (albedo x shading) and 6 (haze) have no target of
their own; they are held to about 1.5 times what they give now (1.6 and 1.7 DN RMS) so a
regression in the compiler, the LUTs or the device shows here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from station.apps.cli import main
from station.apps.figures import FIGURES, _layout, render_figures
from station.apps.recording import SheetLayout, contact_sheet

pytestmark = pytest.mark.integration

# figure -> (aggregate RMS range, aggregate max, largest RMS of one frame), DN
TARGETS = {
    "fig4": ((3.5, 5.0), 14.0, 5.5),
    "fig5": ((0.8, 2.5), 8.0, 2.5),
    "fig6": ((0.8, 2.5), 14.0, 4.0),
}


@pytest.fixture(scope="module")
def figures(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("figures")
    assert main(["figures", "--out", str(out)]) == 0
    return out, json.loads((out / "figures.json").read_text())


def test_every_figure_meets_its_error_target(figures: tuple[Path, dict[str, Any]]) -> None:
    _, record = figures
    for spec in FIGURES:
        sheet = record[spec.key]
        (low, high), peak, frame_rms = TARGETS[spec.key]
        agg = sheet["aggregate"]
        assert low <= agg["rmse"] <= high, (spec.key, agg)
        assert agg["max"] <= peak, (spec.key, agg)
        assert len(sheet["frames"]) == len(spec.panels)
        for frame in sheet["frames"]:
            e = frame["error"]
            assert 0.1 < e["rmse"] <= frame_rms, (spec.key, frame["title"])
            assert e["rmse"] <= e["p99"] <= e["max"] <= agg["max"]


def test_the_pooled_error_is_that_of_the_frames(figures: tuple[Path, dict[str, Any]]) -> None:
    _, record = figures
    for spec in FIGURES:
        sheet = record[spec.key]
        errors = [f["error"] for f in sheet["frames"]]
        agg = sheet["aggregate"]
        # Every frame of a sheet has the same pixels, so the pooled RMS is the RMS of the RMS.
        pooled = math.sqrt(sum(e["rmse"] ** 2 for e in errors) / len(errors))
        assert agg["rmse"] == pytest.approx(pooled, abs=2e-4)
        assert agg["max"] == max(e["max"] for e in errors)
        assert min(e["p99"] for e in errors) - 1 / 256 <= agg["p99"] <= agg["max"]


def test_haze_hides_the_quantisation_error(figures: tuple[Path, dict[str, Any]]) -> None:
    # Figure 6: thicker haze pulls every pixel towards the horizon radiance, so the orientation
    # coding's error shrinks with the visibility (clear, 400, 200, 100, 50, 20 km).
    _, record = figures
    frames = record["fig6"]["frames"]
    assert [f["visibility_km"] for f in frames] == [None, 400, 200, 100, 50, 20]
    rms = [f["error"]["rmse"] for f in frames]
    assert rms == sorted(rms, reverse=True) and rms[-1] < rms[0] / 5
    # At 20 km the picture is almost the horizon radiance: what is left is the output LUT's
    # rounding, under the 0.29 DN of rounding a full-range picture (a biased LUT is not).
    assert rms[-1] < 0.29


def test_updates_send_only_what_changed(figures: tuple[Path, dict[str, Any]]) -> None:
    _, record = figures
    for spec in FIGURES:
        first, *later = record[spec.key]["frames"]
        assert first["change"] == "scene" and first["wire"]["banks"] >= 1
        assert all(f["change"] == ("haze" if spec.haze else "sun") for f in later)
    sun_moves = record["fig4"]["frames"][1:]  # constant albedo, clear: one output LUT a move
    assert all(
        f["wire"] == {"bytes": f["wire"]["bytes"], "luts": 1, "banks": 0, "passes": 0}
        and f["wire"]["bytes"] < 1000
        for f in sun_moves
    )
    assert record["fig6"]["frames"][1]["wire"]["banks"] == 1  # the first haze: the depth bank
    assert all(f["wire"]["banks"] == 0 for f in record["fig6"]["frames"][2:])


def test_each_sheet_is_the_grid_of_its_frames(figures: tuple[Path, dict[str, Any]]) -> None:
    out, record = figures
    for spec in FIGURES:
        sheet = record[spec.key]
        with Image.open(out / sheet["file"]) as img:
            width, height = img.size
        h, w = 344, 403  # the Jacksboro frame (the plan view; the perspective camera's frame)
        if spec.view == "perspective":
            h, w = 384, 512
        layout = _layout(len(spec.panels), (h, w))
        rows = math.ceil(len(spec.panels) / layout.columns)
        assert (width, height) == (
            round(layout.columns * layout.panel_width * layout.dpi),
            round((rows * layout.panel_height + layout.title_height) * layout.dpi),
        )
        assert [f["title"].split(" - RMS ")[1] for f in sheet["frames"]] == [
            f"{f['error']['rmse']:.2f} DN, max {f['error']['max']:.3g}" for f in sheet["frames"]
        ]


def test_a_contact_sheet_draws_each_image_in_its_cell(tmp_path: Path) -> None:
    red = np.zeros((40, 60, 3), np.uint8)
    red[..., 0] = 255
    blue = np.zeros((40, 60, 3), np.uint8)
    blue[..., 2] = 255
    layout = SheetLayout(columns=2, panel_width=3.0, panel_height=2.5, title_height=0.5, dpi=50)
    path = contact_sheet(
        tmp_path / "sub" / "sheet.png", [red, blue], ["red", "blue"], "two colours", layout
    )
    with Image.open(path) as img:
        pixels = np.asarray(img.convert("RGB")).astype(int)
    assert pixels.shape == (150, 300, 3)
    left, right = pixels[:, :150], pixels[:, 150:]

    def share(part: np.ndarray, colour: tuple[int, int, int]) -> float:
        return float(np.all(part == colour, axis=-1).mean())

    assert share(left, (255, 0, 0)) > 0.3 and share(left, (0, 0, 255)) == 0.0
    assert share(right, (0, 0, 255)) > 0.3 and share(right, (255, 0, 0)) == 0.0
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary file left
    with pytest.raises(ValueError):
        contact_sheet(tmp_path / "x.png", [red], [], "no titles", layout)


def test_only_one_figure(tmp_path: Path) -> None:
    result = render_figures(tmp_path, panels=1, only=("fig4",), echo=None)
    assert set(result) == {"fig4", "elapsed_s"}
    assert (tmp_path / "fig4.png").exists() and not (tmp_path / "fig5.png").exists()
    (frame,) = result["fig4"]["frames"]
    assert frame["sun"] == [315, 45] and 3.0 < frame["error"]["rmse"] < 5.0
