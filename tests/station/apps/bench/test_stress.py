"""``station bench stress --quick``: every case of the sample matrix holds (run once)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dpmodel.reference import ReferenceEngine
from protocol.profile import get_profile
from station.apps.bench import stress
from station.apps.cli import main
from station.aspect import Aspect
from station.compiler.build import compile_aspect


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("stress")
    code = main(["bench", "stress", "--quick", "--json", str(out / "s.json")])
    data: dict[str, object] = json.loads((out / "s.json").read_text())
    data["exit"] = code
    return data


def test_quick_matrix_is_all_ok(report):
    cases = report["cases"]
    assert report["exit"] == 0 and report["ok"] is True
    bad = [c["name"] for c in cases if not c["ok"]]
    assert not bad, bad
    keys = {"name", "ok", "nan_or_inf", "unplanned_saturation", "error", "monotone"}
    assert all(keys <= set(c) for c in cases)
    assert not any(c["nan_or_inf"] or c["unplanned_saturation"] for c in cases)
    assert set(report["worst"]) == set(stress.AXES)
    # every axis ran a sample over the pty, and the device's frame was the in-process one
    assert {c["axis"] for c in cases if c["pty"]} == set(stress.AXES)
    assert not any(c["pty"] is False for c in cases)
    # the monotonicity checks ran on every kind of group
    names = [c["name"] for c in cases if c["monotone"] is not None]
    for part in ("flat sun", "visibility", "az=-30", "el=-10"):
        assert any(part in n for n in names), part


def test_cliff_and_spike_stay_within_the_coding_bounds(report):
    for c in report["cases"]:
        if c["dem"] in ("cliff", "spike"):
            assert c["error"]["rmse"] <= c["bound_rmse"], c


def test_saturation_counts_forced_and_unforced_clips():
    """The staged engine's diagnostic: a sky code (lut_max) clips on purpose, data does not."""
    from dpmodel import Device
    from protocol import commands as c

    prof = get_profile("gmr270").with_size(4, 1)
    dev = Device(prof, engine="staged")
    dev.load_bank(0, 0, bytes([0, 1, 2, 3]))
    lut = np.zeros(256, "<i2")
    lut[1], lut[2], lut[3] = prof.lut_max, 30000, prof.lut_min
    dev.execute(c.LoadLut(c.LutKind.INPUT, 0, 0, 0, lut.tobytes()))
    dev.execute(c.Commit())
    counts = ReferenceEngine().saturation(dev._state, 0)[0]
    assert (counts.high, counts.high_forced, counts.low, counts.low_forced) == (2, 1, 1, 1)
    assert counts.high_unforced == 1 and counts.low_unforced == 0


def test_run_program_matches_the_reference_frame_size(tmp_path: Path):
    """The in-process runner shows the region of the program (a small smoke test)."""
    scenes = stress._Scenes(tmp_path)
    scene = scenes.get("hill", "paper44")
    assert not isinstance(scene, Exception)
    prof = stress._small_frame(scene, get_profile("gmr270"))
    frame, clips = stress.run_program(
        compile_aspect(scene, prof, Aspect(sun_azimuth=10.0, sun_elevation=40.0)), prof
    )
    assert frame.shape == (*scene.shape, 3) and frame.max() > 0
    assert clips and all(c.unplanned == 0 for c in clips)


def test_the_lut_probe_sees_a_nan_the_builders_would_hide():
    from station.compiler import luts as L

    with stress._lut_probe() as seen:
        assert L.to_uint8(np.array([np.nan, 3.0])).tolist() == [0, 3]
    assert seen == ["output LUT"]
    assert L.to_uint8 is not None and "checked" not in L.to_uint8.__name__
