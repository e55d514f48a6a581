"""The device's end of the line: a raw, owner-only, non-blocking pseudo-terminal."""

from __future__ import annotations

import os
import stat
import time

import pytest

from devicesim.pty_link import PtyLink

pytestmark = pytest.mark.integration


def _open_host(port: str) -> int:
    return os.open(port, os.O_RDWR | os.O_NOCTTY)


def test_slave_is_owner_only_and_disappears_on_close() -> None:
    link = PtyLink()
    port = link.port
    try:
        assert stat.S_IMODE(os.stat(port).st_mode) == 0o600
    finally:
        link.close()
    link.close()  # idempotent
    assert not os.path.exists(port)
    assert link.closed


def test_every_byte_value_passes_unchanged_both_ways() -> None:
    data = bytes(range(256)) * 8  # CR, LF, ^C, ^S, 0x00, 0xFF ... untouched; fits the buffer
    with PtyLink() as link:
        host = _open_host(link.port)
        try:
            os.write(host, data)
            got = b""
            deadline = time.monotonic() + 5
            while len(got) < len(data) and time.monotonic() < deadline:
                if link.wait(0.5):
                    got += link.read()
            assert got == data
            link.write(data)
            back = b""
            while len(back) < len(data):
                back += os.read(host, 1 << 16)
            assert back == data
        finally:
            os.close(host)


def test_reads_never_block_and_gather_many_pty_buffers() -> None:
    with PtyLink() as link:
        assert link.read() == b""  # nothing there, and no host attached: no EIO either
        assert not link.wait(0.01)
        host = _open_host(link.port)
        try:
            block = bytes(8000)  # two 4 KiB line-discipline buffers; one write takes ~11K
            os.write(host, block)
            time.sleep(0.05)
            got = link.read()
            assert 4096 < len(got) <= len(block)
        finally:
            os.close(host)


def test_reads_take_at_most_the_limit_and_leave_the_rest_in_the_line() -> None:
    with PtyLink() as link:
        host = _open_host(link.port)
        try:
            os.write(host, bytes(range(200)) * 20)
            time.sleep(0.05)
            assert link.read(1000) == (bytes(range(200)) * 5)
            assert link.read() == bytes(range(200)) * 15  # nothing lost, nothing skipped
        finally:
            os.close(host)


def test_writes_never_block_and_a_full_line_pushes_back() -> None:
    """With no host reading, ``write_some`` takes bytes until the pty's buffer is full,
    then 0 (no exception, no wait); nothing written is lost, and once the host has read,
    ``poll`` finds the line writable again."""
    with PtyLink() as link:
        host = _open_host(link.port)
        try:
            block = bytes(range(256)) * 256  # 64 KiB
            written = 0
            while (n := link.write_some(block)) > 0:
                written += n
                assert written < 64 * len(block), "the pty never filled"
            assert written > 0
            got = bytearray()
            while len(got) < written:
                got += os.read(host, 1 << 16)
            assert len(got) == written
            assert link.poll(1.0, read=False, write=True) == (False, True)
        finally:
            os.close(host)
