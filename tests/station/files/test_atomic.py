"""The one way to write an output file: whole or not at all, never through a planted link."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from station.files.atomic import atomic_write, atomic_write_text, write_bytes, write_text
from station.files.images import load_image, save_image


def test_writes_whole_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "a.bin"  # the folder is created
    assert write_bytes(out, b"abc") == out
    assert out.read_bytes() == b"abc"
    write_text(out, "héllo\n")
    assert out.read_text(encoding="utf-8") == "héllo\n"
    with atomic_write_text(out) as f:
        f.write("line 1\r\nline 2\n")
    assert out.read_bytes() == b"line 1\r\nline 2\n"  # no newline translation
    assert [p.name for p in out.parent.iterdir()] == ["a.bin"]


def test_a_planted_tmp_link_is_never_written_through(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    for name in ("OUT.tmp", ".OUT.tmp", "OUT.part", "OUT~"):
        (tmp_path / name).symlink_to(victim)
    write_bytes(tmp_path / "OUT", b"new")
    assert victim.read_bytes() == b"precious"
    assert (tmp_path / "OUT").read_bytes() == b"new"
    assert all((tmp_path / n).is_symlink() for n in ("OUT.tmp", ".OUT.tmp", "OUT.part", "OUT~"))


def test_a_link_at_the_target_is_replaced_not_followed(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    out = tmp_path / "OUT"
    out.symlink_to(victim)
    write_bytes(out, b"new")
    assert victim.read_bytes() == b"precious"
    assert not out.is_symlink() and out.read_bytes() == b"new"


def test_an_error_keeps_the_old_file(tmp_path: Path) -> None:
    out = tmp_path / "OUT"
    out.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="half way"), atomic_write(out) as f:
        f.write(b"partial")
        raise RuntimeError("half way")
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["OUT"]


def test_permissions_follow_the_old_file_or_the_umask(tmp_path: Path) -> None:
    umask = os.umask(0o027)
    try:
        fresh = write_bytes(tmp_path / "fresh", b"x")
        assert fresh.stat().st_mode & 0o777 == 0o640
        kept = tmp_path / "kept"
        kept.write_bytes(b"x")
        kept.chmod(0o604)
        write_bytes(kept, b"y", fsync=True)
        assert kept.stat().st_mode & 0o777 == 0o604
    finally:
        os.umask(umask)


def test_images_go_through_it(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    image = np.arange(5 * 7 * 3, dtype=np.uint8).reshape(5, 7, 3)
    for name in ("f.png", "f.npy"):
        (tmp_path / f"{name}.tmp").symlink_to(victim)
        save_image(tmp_path / name, image)
        np.testing.assert_array_equal(load_image(tmp_path / name), image)
    assert victim.read_bytes() == b"precious"
