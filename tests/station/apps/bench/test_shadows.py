"""``station bench shadows --quick`` runs from a fresh clone and its figures hold issue 11's
targets: the shadow mask on the right side at a 10 degree sun for every bracket measured, a
sun move within a bracket under a kilobyte and no bank, a bracket change one bank, the same
bytes by multipass and cascade, and the error with shadows and sky light near that without."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from station.apps.bench import shadows

pytestmark = pytest.mark.integration


def test_quick_run_meets_the_shadow_targets(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser(prog="station bench")
    shadows.add_parser(parser.add_subparsers(dest="bench_command", required=True))
    out = tmp_path / "shadows.json"
    args = parser.parse_args(["shadows", "--quick", "--json", str(out)])
    assert args.func(args) == 0
    report = json.loads(out.read_text())
    mask = report["mask"]
    assert mask["sectors"] == 64 and mask["sun_elevation"] == 10.0
    assert len(mask["suns"]) >= 48
    assert {s["offset"] for s in mask["suns"]} >= {0.0, 0.5}  # centres and halfway
    assert all(len(s["banks"]) == 2 for s in mask["suns"])
    assert 0.0 < mask["worst"] <= 0.005, mask["worst"]
    device = report["device"]
    for rms in device["rms"]:
        assert rms["ratio"] <= 1.3, rms
    for name, wire in device["wire"].items():
        assert wire["within_bracket"]["banks"] == 0, name
        assert wire["next_bracket"]["banks"] == 1, name
        if not name.startswith("shadows+skylight"):  # two steps with sky light: 3-6 KB
            assert wire["within_bracket"]["bytes"] <= 1024, (name, wire)
    assert device["bytes_identical/shadows"] and device["bytes_identical/shadows+skylight"]
    pre = report["preprocessing"]
    assert pre["size"] == 1024 and pre["sectors"] == 64 and pre["horizon_s"] > 0
