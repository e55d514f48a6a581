"""An incremental update waits once: the session check, the changed LUT and the COMMIT
travel in one burst, and a device changed behind the station's back is still rebuilt to
the picture a fresh station shows, bit for bit."""

from __future__ import annotations

from protocol import commands as c
from protocol.connection import Connection
from station.aspect import Aspect
from station.controller import Station
from station.scene.bundle import SceneBundle

from .compiler.scenes import make_scene
from .device_link import DeviceLink, record_batches

A1 = Aspect(sun_azimuth=135.0, sun_elevation=30.0)
A2 = A1.with_(sun_azimuth=150.0)


def _fresh_frame(scene: SceneBundle, aspect: Aspect) -> bytes:
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(aspect)
        return station.frame().tobytes()


def test_a_sun_move_is_one_burst_and_shows_the_right_picture() -> None:
    scene = make_scene("paper44")
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(A1)
        before = len(link.commands)
        batches = record_batches(link)
        report = station.apply(A2)
        sent = [type(command) for command in link.commands[before:]]
        luts = report.wire.luts
        assert luts >= 1 and report.wire.commits == 1
        settled = [c.Status]  # without a video output, STATUS says when it is shown
        if luts == 1:  # one frame cannot tear the picture: the COMMIT travels with it
            assert batches == [[c.Status, c.LoadLut, c.Commit], settled]
        else:  # slices of a LUT: all acknowledged before the COMMIT shows them together
            assert batches == [[c.Status] + [c.LoadLut] * luts, [c.Commit], settled]
        assert sent == [c.Status] + [c.LoadLut] * luts + [c.Commit] + settled
        station.verify()  # the device's frame CRC is the shadow's
        assert station.frame().tobytes() == _fresh_frame(scene, A2)


def test_a_session_taken_between_updates_is_rebuilt() -> None:
    scene = make_scene("paper44")
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(A1)
        link.endpoint.receive(Connection("host").send(1, c.Identify()))  # another host
        report = station.apply(A2)
        assert report.wire.banks > 0  # rebuilt from a reset, not patched
        station.verify()
        assert station.frame().tobytes() == _fresh_frame(scene, A2)


def test_a_change_behind_the_stations_back_is_rebuilt() -> None:
    scene = make_scene("paper44")
    with DeviceLink("gmr270", size=(64, 64)) as link:
        station = Station(link, scene)
        station.apply(A1)
        other = Connection("host")
        other.session = link.session  # a host that borrowed our session token
        link.endpoint.receive(other.send(1, c.SetAlu(0, c.AluOp.SUB, 3)))
        link.endpoint.receive(other.send(2, c.Commit()))
        report = station.apply(A2)
        assert report.wire.banks > 0
        station.verify()
        assert station.frame().tobytes() == _fresh_frame(scene, A2)
