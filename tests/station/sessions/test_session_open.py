"""``Session.open``: a session on a given port or on a device of its own, closed with it."""

from __future__ import annotations

import pytest

from station.errors import LinkError, ScriptError
from station.sessions.api import Session
from station.transport.link import Link

from ..fake_device import FakeDevice, FakePort, SocketServer


def test_a_session_on_a_given_port() -> None:
    server = SocketServer(FakeDevice())
    try:
        with Session.open(server.url) as session:
            assert session.video is None and session.profile.name == "tiny"
            assert (session.width, session.height) == (64, 32)
            session.bank(0, fill=9)
            assert session.stats.bytes_sent > 0 and session.stats.commands == 1
            with pytest.raises(ScriptError, match="scene first"):
                session.station  # noqa: B018 - the property raises
        assert session.link.closed
    finally:
        server.stop()


def test_a_session_needs_an_identified_link() -> None:
    link = Link(FakePort(FakeDevice()))  # opened, never identified
    try:
        with pytest.raises(LinkError, match="not identified"):
            Session(link)
    finally:
        link.close()


@pytest.mark.integration
def test_a_session_of_its_own_stops_its_device() -> None:
    with Session.open(profile="extended") as session:
        assert session.video is not None and session.profile.name == "extended"
        session.scene("sample:jacksboro")
        report = session.apply()
        assert report.change == "scene" and report.wire.banks >= 1
    assert session.link.closed
