"""The progress bar: shown on a terminal, silent when stderr is piped or in CI."""

from __future__ import annotations

import io

import pytest

from station.apps.progress import enabled, progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_quiet_when_not_a_terminal() -> None:
    stream = io.StringIO()
    with progress("work", 3, stream=stream) as bar:
        for _ in range(3):
            bar.advance(note="step")
    assert stream.getvalue() == ""


def test_a_terminal_sees_the_bar_unless_in_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("STATION_NO_PROGRESS", raising=False)
    assert enabled(_Terminal())
    monkeypatch.setenv("CI", "true")
    assert not enabled(_Terminal())
