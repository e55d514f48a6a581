"""The link client against a fake device: identification, every command, chunked and
verified bulk transfers, resends with the same sequence number, stale replies, device
errors, timeouts and open failures."""

from __future__ import annotations

import threading
import zlib
from collections.abc import Iterator

import numpy as np
import pytest

from protocol import codec
from protocol import commands as c
from station.errors import DeviceGoneError, DeviceRejectedError, LinkError, LinkTimeoutError
from station.transport.link import Link, LinkStats

from ..fake_device import TINY, FakeDevice, FakePort, SocketServer


@pytest.fixture
def device() -> FakeDevice:
    return FakeDevice()


@pytest.fixture
def link(device: FakeDevice) -> Iterator[Link]:
    lk = Link(FakePort(device), url="fake://", timeout=0.4, window=4)
    lk.identify()
    yield lk
    lk.close()


def _seqs(device: FakeDevice, kind: type) -> list[int]:
    return [seq for seq, cmd in device.seen if isinstance(cmd, kind)]


def test_identify_sets_profile_session_and_generation(link: Link, device: FakeDevice) -> None:
    assert link.profile == TINY
    assert link.identity is not None and link.identity.device == "fake"
    assert link._exchange.max_payload == TINY.max_payload
    assert link.session == device.session != 0
    assert link.generation == device.generation == 0


def test_every_simple_command(link: Link, device: FakeDevice) -> None:
    link.set_selector(1, 0, c.Source.PREVIOUS, 2)
    link.set_alu(0, c.AluOp.SUB, 3)
    link.set_routing(1, c.Route.WRITEBACK, 1, 2)
    link.set_display(c.DisplayMode.BANKS, 0, (2, 1, 0))
    assert link.commit() == 101
    assert link.trigger_pass(1) == 102
    status = link.status()
    assert isinstance(status, c.StatusReply) and status.frame == 102
    assert device.display == (2, 1, 0)
    assert isinstance(link.send(c.Status()), c.StatusReply)
    for kind in (c.SetSelector, c.SetAlu, c.SetRouting, c.SetDisplay, c.Commit, c.TriggerPass):
        assert device.executed[kind] == 1
    assert link.generation == device.generation == 6  # reads and STATUS change nothing
    assert not link.device_changed()


def test_reset_changes_the_frame_size(link: Link, device: FakeDevice) -> None:
    link.reset(32, 16)
    assert link.profile is not None and (link.profile.width, link.profile.height) == (32, 16)
    link.load_bank(0, bytes(range(256)) * 2)
    link.reset()  # 0 x 0 keeps the current size
    assert (link.profile.width, link.profile.height) == (32, 16)
    link.reset(64, 32)
    assert (link.profile.width, link.profile.height) == (64, 32)
    assert device.executed[c.Reset] == 3


def test_chunked_bank_load_is_verified_and_pipelined(link: Link, device: FakeDevice) -> None:
    data = np.random.default_rng(1).integers(0, 256, (32, 64), dtype=np.uint8)
    device.faults.batch = 4  # no reply until four chunks are in: only a pipeline gets them
    link.load_bank(2, data)
    loads = [cmd for _, cmd in device.seen if isinstance(cmd, c.LoadBank)]
    step = TINY.max_payload - 5
    assert [ld.offset for ld in loads] == list(range(0, 2048, step))
    assert all(len(ld.data) == step for ld in loads[:-1])
    assert bytes(device.banks[2]) == data.tobytes()
    assert device.executed[c.BankChecksum] == 1
    assert link.stats.retries == 0
    assert link.read_bank(2) == data.tobytes()
    assert link.read_bank(2, offset=1000, length=300) == data.tobytes()[1000:1300]
    assert link.bank_checksum(2) == zlib.crc32(data.tobytes())


def test_bank_load_arguments(link: Link) -> None:
    with pytest.raises(ValueError, match="whole bank"):
        link.load_bank(0, bytes(10))
    with pytest.raises(ValueError, match="uint8"):
        link.load_bank(0, np.zeros((32, 64), dtype=np.int16))
    link.load_bank(0, b"\x07" * 10, offset=5, verify=False)
    assert link.read_bank(0, 0, 16) == bytes(5) + b"\x07" * 10 + bytes(1)


def test_checksum_mismatch_reloads_once(link: Link, device: FakeDevice) -> None:
    device.faults.corrupt_bank_loads = 1
    data = bytes(range(256)) * 8
    link.load_bank(1, data)
    assert bytes(device.banks[1]) == data
    assert device.executed[c.BankChecksum] == 2
    device.faults.corrupt_bank_loads = 2
    with pytest.raises(LinkError, match="checksum"):
        link.load_bank(1, data)


def test_read_frame_assembles_rgb(link: Link, device: FakeDevice) -> None:
    rng = np.random.default_rng(2)
    banks = [rng.integers(0, 256, (32, 64), dtype=np.uint8) for _ in range(3)]
    for i, bank in enumerate(banks):
        link.load_bank(i, bank)
    frame = link.read_frame()
    assert frame.shape == (32, 64, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, np.stack(banks, axis=-1))
    assert link.last_frame_number is not None
    # the fake's frame counter moves between chunks: the STATUS CRC vouched for the picture
    assert device.executed[c.Status] >= 1


def test_load_lut_chunks_and_checks_values(link: Link, device: FakeDevice) -> None:
    values = np.arange(-200, 200, dtype=np.int64)
    link.load_lut(c.LutKind.INPUT, 1, 0, values, offset=10)
    lut = device.luts[(c.LutKind.INPUT, 1, 0)]
    np.testing.assert_array_equal(np.frombuffer(bytes(lut[20:]), "<i2"), values)
    assert device.executed[c.LoadLut] > 1  # 800 bytes do not fit one 256-byte payload
    link.load_lut(c.LutKind.OUTPUT, 0, 2, [0, 128, 255])
    assert device.luts[(c.LutKind.OUTPUT, 0, 2)] == bytearray([0, 128, 255])
    with pytest.raises(ValueError):
        link.load_lut(c.LutKind.OUTPUT, 0, 2, [256])
    with pytest.raises(ValueError):
        link.load_lut(c.LutKind.INPUT, 0, 0, [40000])
    with pytest.raises(ValueError):
        link.load_lut(c.LutKind.INPUT, 0, 0, [0.5])


def test_dropped_reply_is_resent_with_the_same_seq_and_runs_once(
    link: Link, device: FakeDevice
) -> None:
    device.faults.drop_replies = 1
    assert link.trigger_pass(0) == 101
    assert link.stats.retries == 1
    seqs = _seqs(device, c.TriggerPass)
    assert len(seqs) == 2 and seqs[0] == seqs[1]
    assert device.executed[c.TriggerPass] == 1  # answered from the record the second time
    assert device.conn.duplicates == 1
    assert link.commit() == 102
    assert link.generation == device.generation == 2
    assert not link.device_changed()


def test_dropped_command_is_resent(link: Link, device: FakeDevice) -> None:
    device.faults.drop_commands = 1
    assert link.commit() == 101
    assert link.stats.retries == 1
    assert device.executed[c.Commit] == 1


def test_damaged_reply_is_rejected_then_resent(link: Link, device: FakeDevice) -> None:
    device.faults.damage_replies = 1
    assert link.commit() == 101
    assert link.stats.rejected == 1 and link.stats.retries == 1
    assert device.executed[c.Commit] == 1


def test_late_reply_of_an_earlier_attempt_is_discarded(link: Link, device: FakeDevice) -> None:
    device.faults.hold_reply = 1
    device.faults.release_after = 2  # the reply to the first attempt arrives with the next
    assert link.trigger_pass(1) == 101  # answered by the resend
    assert link.commit() == 102  # the held PASS_REPLY arrives first and is stale
    assert link.stats.stale == 1
    assert device.executed[c.TriggerPass] == 1


def test_a_later_reply_resends_the_lost_one_at_once(link: Link, device: FakeDevice) -> None:
    device.faults.drop_replies = 1  # the first chunk's ACK: the second ACK overtakes it
    link.load_bank(3, bytes(range(256)) * 8)
    assert link.stats.overtaken >= 1 and link.stats.timeouts == 0
    assert bytes(device.banks[3]) == bytes(range(256)) * 8


def test_bulk_load_survives_faults(link: Link, device: FakeDevice) -> None:
    device.faults.drop_replies = 2
    device.faults.damage_replies = 1
    data = bytes(range(256)) * 8
    link.load_bank(3, data)
    assert bytes(device.banks[3]) == data
    assert link.stats.retries + link.stats.resplits >= 3
    assert not link.device_changed()


def test_garbage_before_replies_is_counted_not_fatal(link: Link, device: FakeDevice) -> None:
    device.faults.garbage_before_reply = b"\x13\x37\x00\xff\xfe"
    for _ in range(3):
        assert isinstance(link.status(), c.StatusReply)
    assert link.stats.rejected >= 3 and link.stats.retries == 0


def test_error_reply_raises_device_rejected(link: Link, device: FakeDevice) -> None:
    with pytest.raises(DeviceRejectedError) as info:
        link.bank_checksum(9)
    assert info.value.code == c.ErrorCode.OUT_OF_RANGE
    assert "bank 9" in str(info.value)
    assert link.stats.device_errors == 1
    with pytest.raises(DeviceRejectedError):
        link.load_bank(9, bytes(2048))
    assert link.commit() == 101  # the link is still in step
    assert link.generation == device.generation == 1  # refused commands change nothing


def test_no_answer_is_a_timeout_reported_once(link: Link, device: FakeDevice) -> None:
    device.faults.drop_replies = 1000
    with pytest.raises(LinkTimeoutError, match="no reply to Commit") as info:
        link.commit()
    assert isinstance(info.value, DeviceGoneError)
    seqs = _seqs(device, c.Commit)
    assert len(seqs) >= 3 and len(set(seqs)) == 1  # resent, always the same frame
    assert link.stats.timeouts == 1 and link.stats.errors >= 1
    sent = len(device.seen)
    with pytest.raises(DeviceGoneError, match="reconnect"):
        link.status()  # at once: nothing more goes out
    assert len(device.seen) == sent


def test_retries_may_also_be_bounded_by_count(device: FakeDevice) -> None:
    with Link(FakePort(device), url="fake://", timeout=1.0, retries=2) as link:
        link.identify()
        device.faults.drop_replies = 100
        with pytest.raises(LinkTimeoutError, match="3 attempts"):
            link.commit()
        assert len(_seqs(device, c.Commit)) == 3


def test_statistics(link: Link) -> None:
    for _ in range(20):
        link.status()
    stats = link.stats.as_dict()
    assert stats["frames_sent"] == stats["frames_received"] == 21
    assert stats["bytes_sent"] > 0 and stats["bytes_received"] > stats["bytes_sent"]
    assert stats["rtt_samples"] == 21
    assert 0 < stats["rtt_median_ms"] <= stats["rtt_p99_ms"]
    assert stats["chunk_min"] >= stats["chunk"] > 0


def test_closed_link_refuses_and_holds_no_thread(link: Link) -> None:
    link.status()
    link.close()
    link.close()
    assert link.closed
    assert not [t for t in threading.enumerate() if t.name.startswith("link reader fake")]
    with pytest.raises(LinkError, match="closed"):
        link.status()


@pytest.mark.parametrize("url", ["/nonexistent/ttyS99", "nosuchscheme://x", ""])
def test_open_failure_is_one_link_error(url: str) -> None:
    with pytest.raises(LinkError, match="cannot open serial port") as info:
        Link.open(url, timeout=0.05)
    assert not isinstance(info.value, LinkTimeoutError)
    assert "\n" not in str(info.value)


def test_an_echoing_port_is_not_a_device() -> None:
    with pytest.raises(LinkTimeoutError, match="Identify"):
        Link.open("loop://", timeout=0.2)


def test_link_over_pyserial_socket_url(device: FakeDevice) -> None:
    server = SocketServer(device)
    try:
        with Link.open(server.url, timeout=5.0) as link:
            assert link.profile == TINY
            assert link.line_rate is None  # a socket: the rate is measured, not assumed
            data = bytes(range(256)) * 8
            link.load_bank(0, data)
            assert link.read_bank(0) == data
            errors: list[BaseException] = []

            def worker() -> None:
                try:
                    for _ in range(25):
                        assert isinstance(link.status(), c.StatusReply)
                        assert link.bank_checksum(0) == zlib.crc32(data)
                except BaseException as exc:  # pragma: no cover - reported below
                    errors.append(exc)

            threads = [threading.Thread(target=worker) for _ in range(3)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert errors == []
            assert link.stats.stale == 0
    finally:
        server.stop()


def test_ack_of_the_wrong_command_is_a_protocol_violation(link: Link, device: FakeDevice) -> None:
    # A reply whose kind does not fit the command it answers means the peer is broken.
    def wrong(data: bytes) -> bytes:
        device.receive(data)
        return codec.encode(device.seen[-1][0], c.Ack(command=c.Opcode.LOAD_BANK))

    link._exchange.port._far = wrong  # type: ignore[attr-defined]
    with pytest.raises(LinkError, match="protocol violated"):
        link.commit()


def test_send_many_keeps_order_and_cuts_bulk_commands(link: Link, device: FakeDevice) -> None:
    commands = [c.BankChecksum(b % 4) for b in range(10)] + [c.Status()]
    replies = link.send_many(commands)
    assert [type(r) for r in replies] == [c.ChecksumReply] * 10 + [c.StatusReply]
    data = bytes(range(256)) * 4
    (ack,) = link.send_many([c.LoadBank(1, 0, data)])  # longer than one payload: cut
    assert isinstance(ack, c.Ack) and bytes(device.banks[1][:1024]) == data
    (got,) = link.send_many([c.ReadBank(1, 0, 1024)])
    assert isinstance(got, c.BankData) and got.data == data


def test_link_arguments_are_checked(device: FakeDevice) -> None:
    for kwargs in (
        {"timeout": 0},
        {"retries": -1},
        {"window": 0},
        {"window": 65},
        {"line_rate": 0},
    ):
        with pytest.raises(ValueError):
            Link(FakePort(device), **kwargs)  # type: ignore[arg-type]


def test_rtt_quantiles() -> None:
    stats = LinkStats()
    assert stats.rtt_median is None and stats.rtt_p99 is None
    stats.rtt.extend(i / 1000 for i in range(1, 101))
    assert stats.rtt_median == pytest.approx(0.0505)
    assert stats.rtt_p99 == pytest.approx(0.100)
    stats.rtt.extend([1.0] * 10000)
    assert len(stats.rtt) == 4096  # bounded
