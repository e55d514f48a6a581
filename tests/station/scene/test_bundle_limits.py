"""Bundles that declare more than they may: refused from their headers, with little memory;
bundles written atomically, never through a planted link; the build's own stage timings."""

from __future__ import annotations

import json
import os
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from station.errors import SceneError
from station.scene.bundle import BUILD_STAGES, SceneBundle, build_scene
from station.scene.grid import MAX_CELLS
from tests.station.scene.hostile import (
    SMALL_PEAK,
    Member,
    deflated,
    npy_member,
    peak_of,
    zeros_member,
    zip_archive,
)

GIB = 1 << 30


def _members_of(path: Path) -> dict[str, Member]:
    """The members of a real bundle, re-made as hand-writable ones."""
    with zipfile.ZipFile(path) as zf:
        return {i.filename: deflated(i.filename, zf.read(i)) for i in zf.infolist()}


def _manifest_member(manifest: dict[str, object]) -> Member:
    data = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
    return npy_member("manifest.npy", data)


@pytest.fixture(scope="module")
def small_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bundle") / "small.scene"
    build_scene("synthetic:50x40:3", coding="paper44").save(path)
    return path


@pytest.fixture(scope="module")
def gib_bank() -> Member:
    """An honest 1 GiB bank (32768^2 uint8 zeros): about 4.7 MB compressed."""
    return zeros_member("bank_orient.npy", (32768, 32768))


def test_a_5mb_scene_declaring_a_1gib_bank_is_refused_at_once(
    tmp_path: Path, small_bundle: Path, gib_bank: Member
) -> None:
    members = _members_of(small_bundle)
    with np.load(small_bundle) as data:  # a file made by the test: np.load is fine here
        manifest = json.loads(data["manifest"].tobytes())
    manifest["size"] = [32768, 32768]
    members["manifest.npy"] = _manifest_member(manifest)
    members["bank_orient.npy"] = gib_bank
    path = zip_archive(tmp_path / "huge.scene", list(members.values()))
    assert 4 << 20 < path.stat().st_size < 6 << 20  # "a 5 MB .scene"
    exc, peak = peak_of(lambda: SceneBundle.load(path))
    assert isinstance(exc, SceneError)
    assert f"32768x32768 = {32768 * 32768} pixels exceeds the limit of {MAX_CELLS}" in str(exc)
    assert peak < SMALL_PEAK


def test_a_bank_larger_than_the_manifest_says_is_refused_before_it_is_read(
    tmp_path: Path, small_bundle: Path, gib_bank: Member
) -> None:
    members = _members_of(small_bundle)
    members["bank_orient.npy"] = gib_bank  # the manifest still says 50x40
    path = zip_archive(tmp_path / "liar.scene", list(members.values()))
    exc, peak = peak_of(lambda: SceneBundle.load(path))
    assert isinstance(exc, SceneError)
    assert "bank 'orient' is uint8 (32768, 32768), expected uint8 (40, 50)" in str(exc)
    assert peak < SMALL_PEAK


def test_members_that_cannot_hold_what_they_declare(tmp_path: Path, small_bundle: Path) -> None:
    members = _members_of(small_bundle)
    real = members["attr_normals.npy"]
    # The directory claims 1 GiB for a member of a few kB: more than deflate can inflate to.
    members["attr_normals.npy"] = Member(real.name, real.raw, real.crc, GIB)
    path = zip_archive(tmp_path / "inflated.scene", list(members.values()))
    exc, peak = peak_of(lambda: SceneBundle.load(path))
    assert isinstance(exc, SceneError) and "compressed bytes can hold" in str(exc)
    assert peak < SMALL_PEAK
    # A .npy header announcing more data than its member holds: truncated, not allocated.
    members = _members_of(small_bundle)
    with zipfile.ZipFile(small_bundle) as zf:
        data = zf.read("attr_depth.npy")
    members["attr_depth.npy"] = deflated("attr_depth.npy", data[: len(data) // 3])
    path = zip_archive(tmp_path / "short.scene", list(members.values()))
    with pytest.raises(SceneError, match="truncated"):
        SceneBundle.load(path)


def test_a_huge_manifest_is_refused(tmp_path: Path, small_bundle: Path) -> None:
    members = _members_of(small_bundle)
    members["manifest.npy"] = zeros_member("manifest.npy", (1 << 28,))
    path = zip_archive(tmp_path / "manifest.scene", list(members.values()))
    exc, peak = peak_of(lambda: SceneBundle.load(path))
    assert isinstance(exc, SceneError) and "manifest of 268435456 bytes exceeds" in str(exc)
    assert peak < SMALL_PEAK


def test_the_limit_is_a_parameter(small_bundle: Path) -> None:
    assert SceneBundle.load(small_bundle, max_cells=2000).shape == (40, 50)
    with pytest.raises(SceneError, match="50x40 = 2000 pixels exceeds the limit of 1999"):
        SceneBundle.load(small_bundle, max_cells=1999)


# ------------------------------------------------------------------ writing


def test_save_never_writes_through_a_planted_tmp_link(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "OUT.scene"
    (tmp_path / "OUT.scene.tmp").symlink_to(victim)
    bundle = build_scene("synthetic:20x16:1", coding="paper44", out=out)
    assert victim.read_text() == "precious"
    assert (tmp_path / "OUT.scene.tmp").is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "OUT.scene",
        "OUT.scene.tmp",
        "victim.txt",
    ]  # no temporary file left behind
    again = SceneBundle.load(out)
    np.testing.assert_array_equal(again.banks["orient"], bundle.banks["orient"])


def test_save_replaces_a_link_at_the_target_instead_of_following_it(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "link.scene"
    out.symlink_to(victim)
    build_scene("synthetic:20x16:1", coding="paper44").save(out)
    assert victim.read_text() == "precious"
    assert not out.is_symlink() and SceneBundle.load(out).shape == (16, 20)


def test_a_failed_save_leaves_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "s.scene"
    build_scene("synthetic:20x16:1", coding="paper44").save(out)
    before = out.read_bytes()
    bundle = build_scene("synthetic:24x20:2", coding="paper44")

    def broken(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", broken)
    with pytest.raises(OSError, match="disk full"):
        bundle.save(out)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.scene"]


def test_saved_file_has_the_usual_permissions(tmp_path: Path) -> None:
    out = build_scene("synthetic:20x16:1", coding="paper44").save(tmp_path / "s.scene")
    umask = os.umask(0o022)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask


# ------------------------------------------------------------------ stage timings


def check_timings(bundle: SceneBundle, wall: float, stages: list[str]) -> None:
    """The build's timings name ``stages`` in order and add up to its total."""
    t = bundle.timings
    assert t is not None
    assert list(t.stages) == stages
    assert all(v >= 0.0 for v in t.stages.values())
    assert sum(t.stages.values()) == pytest.approx(t.total, rel=1e-9, abs=1e-9)
    assert 0.0 < t.total <= wall


@pytest.mark.parametrize(("view", "coding"), [("plan", "palette"), ("perspective", "linear3")])
def test_build_reports_its_stages(tmp_path: Path, view: str, coding: str) -> None:
    start = time.perf_counter()
    bundle = build_scene(
        "synthetic:96x80:5", coding=coding, view=view, size=(64, 48), out=tmp_path / "s.scene"
    )
    wall = time.perf_counter() - start
    check_timings(
        bundle,
        wall,
        [
            "read_dem",
            "orientation",
            "constant_albedo",
            "view",
            "coding_fit",
            "coding_encode",
            "depth_coding",
            "manifest",
            "write",
        ],
    )
    # The stages cover the whole call: nothing but returning is left out of ``total``.
    assert bundle.timings is not None and bundle.timings.total >= 0.5 * wall
    assert SceneBundle.load(tmp_path / "s.scene").timings is None  # not stored in the file


def test_build_without_out_has_no_write_stage_and_names_come_from_the_table() -> None:
    start = time.perf_counter()
    bundle = build_scene("synthetic:40x30:2")
    wall = time.perf_counter() - start
    names = [
        "read_dem",
        "orientation",
        "constant_albedo",
        "view",
        "coding_fit",
        "coding_encode",
        "depth_coding",
        "manifest",
    ]
    check_timings(bundle, wall, names)
    assert [s for s in BUILD_STAGES if s in names] == names  # in the documented order
