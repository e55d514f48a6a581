"""``station ident``: one JSON object with the identity and the whole profile."""

from __future__ import annotations

import dataclasses
import json

import pytest

from station.apps.cli import main

from ..fake_device import TINY, FakeDevice, SocketServer


def test_ident_prints_identity_and_profile(capsys: pytest.CaptureFixture[str]) -> None:
    server = SocketServer(FakeDevice())
    try:
        assert main(["ident", "--port", server.url, "--timeout", "5"]) == 0
    finally:
        server.stop()
    info = json.loads(capsys.readouterr().out)
    for key in (
        "width",
        "height",
        "banks",
        "processors",
        "frame_rate_hz",
        "device",
        "version",
        "timing",
    ):
        assert key in info
    assert (info["width"], info["height"], info["banks"]) == (64, 32, 4)
    assert info["frame_rate_hz"] == pytest.approx(30.0) and info["frame_rate_mhz"] == 30000
    assert info["profile"] == "tiny" and info["device"] == "fake"
    fields = dataclasses.asdict(TINY)
    fields.pop("name")
    assert {k: info[k] for k in fields} == fields


def test_ident_on_a_missing_port_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["ident", "--port", "/nonexistent/ttyS99"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot open serial port" in err


def test_ident_when_nothing_answers(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ident", "--port", "loop://", "--timeout", "0.02", "--retries", "1"]) == 2
    assert "no reply" in capsys.readouterr().err
