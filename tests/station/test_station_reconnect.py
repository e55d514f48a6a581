"""The station after the device went away: reconnect and restore the current aspect, bit
for bit the picture a fresh station shows; and another host's reset is noticed before an
incremental update."""

from __future__ import annotations

import pytest

from protocol import commands as c
from station.aspect import Aspect
from station.controller import Station
from station.errors import DeviceGoneError
from station.scene.bundle import SceneBundle
from station.transport.link import Link

from .compiler.scenes import make_scene
from .device_link import DeviceLink
from .fake_device import PipePort

A1 = Aspect(sun_azimuth=135.0, sun_elevation=30.0)


def _fresh_frame(scene: SceneBundle, aspect: Aspect) -> bytes:
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(aspect)
        return station.frame().tobytes()


def test_reconnect_restores_the_picture_bit_for_bit() -> None:
    scene = make_scene("paper44")
    link = DeviceLink("gmr270", size=(64, 64))
    with link:
        station = Station(link, scene)
        station.apply(A1)
        before = station.frame().tobytes()
        port = link.port
        assert isinstance(port, PipePort)
        link.reset()  # the device lost its state (a restart) ...
        port.hang_up()  # ... and the line went dead
        with pytest.raises(DeviceGoneError):
            station.apply(A1.with_(sun_azimuth=200.0))
        report = station.reconnect()
        assert report is not None and report.wire.banks >= 1  # everything loaded again
        assert station.aspect == A1
        assert station.frame().tobytes() == before == _fresh_frame(scene, A1)


def test_station_reconnect_takes_a_new_link() -> None:
    scene = make_scene("paper44")
    with (
        DeviceLink("gmr270", size=(64, 64)) as first,
        DeviceLink("gmr270", size=(64, 64)) as second,
    ):
        station = Station(first, scene)
        station.apply(A1)
        station.reconnect(second)
        assert station.link is second
        assert station.frame().tobytes() == _fresh_frame(scene, A1)


def test_another_hosts_reset_is_seen_before_an_update() -> None:
    scene = make_scene("paper44")
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(A1)
        other = Link(PipePort(link.port._far), url="other://")  # type: ignore[attr-defined]
        try:
            other.identify()
            other.send(c.Reset())
        finally:
            other.close()
        a2 = A1.with_(sun_azimuth=200.0)
        report = station.apply(a2)
        assert report.wire.banks >= 1  # the mirror was dropped: banks loaded again
        assert station.frame().tobytes() == _fresh_frame(scene, a2)
