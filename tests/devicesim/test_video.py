"""The video output: the writer's layout, the station's reader, no tearing, no leaks."""

from __future__ import annotations

import ast
import os
import struct
import subprocess
import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from devicesim import video as dv
from devicesim.video import VideoWriter, segment_name
from protocol import video_layout as layout
from station.transport import video as sv
from station.transport.video import VideoError, VideoReader


@pytest.fixture
def writer() -> Iterator[VideoWriter]:
    with VideoWriter(segment_name(os.getpid()), 64, 32) as w:
        yield w


def test_layout_is_the_spec_table_and_needs_only_struct() -> None:
    """Offsets and sizes of SPEC.md 4.1, in the one module both ends use, which imports
    nothing but ``struct`` (the station and the device share only the protocol)."""
    assert (layout.PREAMBLE.size, layout.SEQUENCE_OFFSET, layout.SEQUENCE.size) == (8, 8, 8)
    assert (layout.BODY_OFFSET, layout.BODY.size, layout.HEADER_SIZE) == (16, 40, 64)
    assert len(layout.HEADER_FIELDS) == len(layout.BODY.unpack(bytes(layout.BODY.size)))
    assert layout.segment_size(100) == 264 and layout.slot_offset(1, 100) == 164
    tree = ast.parse(Path(layout.__file__).read_text())
    imported = {
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    }
    imported |= {
        str(node.module)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module != "__future__"
    }
    assert imported == {"struct"}
    assert vars(dv)["layout"] is layout and vars(sv)["layout"] is layout


def test_a_header_the_writer_never_wrote_describes_no_frame() -> None:
    header = (7, 64, 32, 4, 1, 64 * 32 * 4, 3)
    segment = layout.segment_size(64 * 32 * 4)
    assert layout.frame_span(header, segment) == (64 + 64 * 32 * 4, 64 * 32 * 4)
    assert layout.frame_span(header, segment - 1) is None  # capacity beyond the segment
    assert layout.frame_span((7, 65, 32, 4, 1, 64 * 32 * 4, 3), segment) is None  # too big
    assert layout.frame_span((7, 64, 32, 3, 1, 64 * 32 * 4, 3), segment) is None  # channels
    assert layout.frame_span((7, 64, 32, 4, 2, 64 * 32 * 4, 3), segment) is None  # slot


def test_header_bytes_match_the_documented_layout(writer: VideoWriter) -> None:
    frame = np.full((2, 3, 3), 7, np.uint8)
    writer.publish(42, frame)
    assert writer._shm is not None and writer._shm.buf is not None
    raw = bytes(writer._shm.buf[:64])
    assert raw[0:4] == b"GMRV"
    version, seq, number, width, height, channels, slot, capacity, publishes = struct.unpack(
        "<IQQIIIIQQ", raw[4:56]
    )
    assert (version, seq, number, width, height, channels, slot) == (2, 2, 42, 3, 2, 4, 0)
    assert (capacity, publishes) == (64 * 32 * 4, 1)
    assert raw[56:64] == bytes(8)
    assert bytes(writer._shm.buf[64 : 64 + 24]) == bytes([7, 7, 7, 0] * 6)  # RGBX, X = 0


def test_rgbx_frames_are_published_as_they_are(writer: VideoWriter) -> None:
    rgbx = np.random.default_rng(2).integers(0, 256, (4, 5, 4), dtype=np.uint8)
    rgbx[..., 3] = 0
    writer.publish(9, rgbx)
    assert writer._shm is not None and writer._shm.buf is not None
    assert bytes(writer._shm.buf[64 : 64 + rgbx.size]) == rgbx.tobytes()
    with VideoReader(writer.name) as reader:
        number, rgb = reader.read()  # type: ignore[misc]
    assert number == 9 and rgb.shape == (4, 5, 3)
    assert rgb.tobytes() == rgbx[..., :3].tobytes()


def test_read_returns_new_frames_once(writer: VideoWriter) -> None:
    with VideoReader(writer.name) as reader:
        assert reader.read() is None  # nothing published yet
        frame = np.random.default_rng(1).integers(0, 256, (32, 64, 3), dtype=np.uint8)
        writer.publish(5, frame)
        number, got = reader.read()  # type: ignore[misc]
        assert number == 5 and np.array_equal(got, frame)
        assert reader.read() is None
        assert reader.latest() is not None
        writer.publish(6, frame[:4, :8])  # a smaller frame after a RESET
        number, got = reader.read()  # type: ignore[misc]
        assert number == 6 and got.shape == (4, 8, 3)
        assert np.array_equal(got, frame[:4, :8])


def test_frame_number_reads_the_header_alone(writer: VideoWriter) -> None:
    """What a waiting host polls: the newest frame's number, without taking the frame (so
    ``read`` still hands the frame over as new)."""
    with VideoReader(writer.name) as reader:
        assert reader.frame_number() is None  # nothing published yet
        writer.publish(7, np.zeros((32, 64, 3), np.uint8))
        assert reader.frame_number() == 7
        writer.publish(8, np.ones((4, 8, 3), np.uint8))
        assert reader.frame_number() == 8
        got = reader.read()
        assert got is not None and got[0] == 8 and got[1].shape == (4, 8, 3)


def test_frames_larger_than_the_capacity_are_refused(writer: VideoWriter) -> None:
    with pytest.raises(ValueError, match="capacity"):
        writer.publish(1, np.zeros((33, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        writer.publish(1, np.zeros((2, 2, 2), np.uint8))


def test_reader_refuses_missing_or_foreign_segments() -> None:
    from multiprocessing import shared_memory

    with pytest.raises(VideoError, match="no video output"):
        VideoReader("gmrv_does_not_exist")
    shm = shared_memory.SharedMemory(create=True, size=128)
    try:
        with pytest.raises(VideoError, match="not a version"):
            VideoReader(shm.name.lstrip("/"))
    finally:
        shm.close()
        shm.unlink()


def test_closed_reader_says_so(writer: VideoWriter) -> None:
    reader = VideoReader(writer.name)
    reader.close()
    reader.close()  # idempotent
    with pytest.raises(VideoError, match="closed"):
        reader.read()


_WRITER = """
import time
import numpy as np
from devicesim.pty_link import process_id
from devicesim.video import VideoWriter, segment_name
with VideoWriter(segment_name(process_id()), 256, 256) as w:
    frame = np.zeros((256, 256, 3), np.uint8)
    w.publish(0, frame)
    print(w.name, flush=True)
    n, stop = 0, time.monotonic() + 1.0
    while time.monotonic() < stop:
        n += 1
        frame.fill(n % 256)
        w.publish(n, frame)
"""


def test_reader_never_sees_a_torn_frame() -> None:
    """Another process publishes uniform frames as fast as it can, really concurrently on
    a second core; every frame read is whole: uniform, and of the number it claims."""
    writer = subprocess.Popen([sys.executable, "-c", _WRITER], stdout=subprocess.PIPE, text=True)
    assert writer.stdout is not None
    seen: set[int] = set()
    try:
        name = writer.stdout.readline().strip()
        with VideoReader(name) as reader:
            deadline = time.monotonic() + 0.6
            while time.monotonic() < deadline:
                got = reader.read()
                if got is None:
                    continue
                number, rgb = got
                assert (rgb == number % 256).all(), f"torn frame {number}"
                seen.add(number)
    finally:
        writer.stdout.close()
        writer.wait(10)
    assert len(seen) > 10
    assert writer.returncode == 0


def test_a_publish_during_the_copy_is_detected(
    writer: VideoWriter, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The worst interleaving, made to happen: while the reader copies slot 0, the writer
    publishes twice (slot 1, then slot 0 again).  The reader must notice and read again."""

    def full(n: int) -> np.ndarray:
        return np.full((32, 64, 3), n, np.uint8)

    writer.publish(1, full(1))
    real = np.frombuffer
    raced: list[int] = []

    def racing(*args: object, **kwargs: object) -> np.ndarray:
        view = real(*args, **kwargs)  # type: ignore[call-overload]
        if not raced:
            raced.append(1)
            writer.publish(2, full(2))
            writer.publish(3, full(3))  # overwrites the slot being copied
        return view  # type: ignore[no-any-return]

    with VideoReader(writer.name) as reader:
        monkeypatch.setattr(sv, "np", types.SimpleNamespace(frombuffer=racing, uint8=np.uint8))
        number, rgb = reader.read()  # type: ignore[misc]
    assert raced
    assert number == 3 and (rgb == 3).all()


def test_reader_process_leaves_the_segment_alone(writer: VideoWriter) -> None:
    """Attaching from another process neither unlinks the segment at exit nor warns
    (the resource tracker must not believe the reader owns it)."""
    writer.publish(3, np.ones((2, 2, 3), np.uint8))
    code = (
        "import sys; from station.transport.video import VideoReader\n"
        f"r = VideoReader({writer.name!r}); n, f = r.read(); r.close()\n"
        "assert n == 3 and f.sum() == 12\n"
    )
    done = subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    with VideoReader(writer.name) as reader:  # still there
        assert reader.latest() is not None
