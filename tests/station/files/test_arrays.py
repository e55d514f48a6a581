"""NumPy files read without trusting their headers: every size is checked before allocating."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from station.files.arrays import ArrayFileError, NpzArchive, read_npy, read_npy_header


def test_round_trips_like_np_load(tmp_path: Path) -> None:
    arrays = {
        "c": np.arange(12.0).reshape(3, 4),
        "f": np.asfortranarray(np.eye(3, 5)),
        "b": np.array([True, False]),
        "e": np.zeros((0, 4), np.int16),
        "s": np.array(2.5),
        "big_endian": np.arange(6, dtype=">i4"),
    }
    np.savez_compressed(
        tmp_path / "a.npz",
        c=arrays["c"],
        f=arrays["f"],
        b=arrays["b"],
        e=arrays["e"],
        s=arrays["s"],
        big_endian=arrays["big_endian"],
    )
    with NpzArchive(tmp_path / "a.npz") as npz:
        assert npz.names == list(arrays)
        for name, a in arrays.items():
            got = npz.read(name, max_bytes=a.nbytes)
            np.testing.assert_array_equal(got, a)
            assert got.dtype == a.dtype and got.shape == a.shape
    np.save(tmp_path / "a.npy", arrays["f"])
    np.testing.assert_array_equal(read_npy(tmp_path / "a.npy", max_bytes=120), arrays["f"])


def test_limits_are_checked_before_reading(tmp_path: Path) -> None:
    np.save(tmp_path / "a.npy", np.zeros(100))
    with pytest.raises(ArrayFileError, match="800 bytes.*limit of 799"):
        read_npy(tmp_path / "a.npy", max_bytes=799)
    np.savez(tmp_path / "a.npz", x=np.zeros(100))
    with NpzArchive(tmp_path / "a.npz") as npz, pytest.raises(ArrayFileError, match="limit"):
        npz.read("x", max_bytes=10)


def test_object_arrays_and_odd_headers_are_refused() -> None:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "|O", "fortran_order": False, "shape": (3,)}
    )
    with pytest.raises(ArrayFileError, match="not accepted"):
        read_npy_header(io.BytesIO(buf.getvalue()))
    with pytest.raises(ArrayFileError, match="bad magic"):
        read_npy_header(io.BytesIO(b"PK\x03\x04 not numpy"))
    with pytest.raises(ArrayFileError, match="version"):
        read_npy_header(io.BytesIO(b"\x93NUMPY\x09\x00\x10\x00"))
    with pytest.raises(ArrayFileError, match="truncated"):
        read_npy_header(io.BytesIO(b"\x93NUMPY\x01\x00\x40\x00{'descr'"))
    with pytest.raises(ArrayFileError, match="valid"):
        read_npy_header(io.BytesIO(b"\x93NUMPY\x01\x00\x08\x00not dict"))


def test_not_an_archive(tmp_path: Path) -> None:
    (tmp_path / "x.npz").write_bytes(b"hello")
    with pytest.raises(ArrayFileError, match="not a readable .npz"):
        NpzArchive(tmp_path / "x.npz")
