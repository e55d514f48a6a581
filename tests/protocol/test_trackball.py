"""Codec vectors of the serial mouse protocols: whole, byte by byte, garbage around, lost and
inserted bytes, 8-bit ports, identification and detection (pymodbus's framer tests' way)."""

from __future__ import annotations

import pytest

from protocol.errors import EncodeError
from protocol.trackball import (
    NEED_DATA,
    PACKET_SIZE,
    MouseDecoder,
    MouseEvent,
    MouseProtocol,
    encode,
    identification,
    max_delta,
    packets,
)

MS, LOGI, MSC = MouseProtocol.MICROSOFT, MouseProtocol.LOGITECH, MouseProtocol.MOUSESYSTEMS
ALL = (MS, LOGI, MSC)

#: A stroke with every button combination the protocol has and both signs on both axes.
STROKE = [
    MouseEvent(1, 2),
    MouseEvent(-5, -3, right=True),
    MouseEvent(0, 0, left=True),
    MouseEvent(17, -40, left=True, middle=True),
    MouseEvent(-100, 99, middle=True, right=True),
    MouseEvent(0, 0),
    MouseEvent(127, -127),
    MouseEvent(3, 1, left=True, middle=True, right=True),
]


def stroke(protocol: MouseProtocol) -> list[MouseEvent]:
    if protocol is MS:
        return [MouseEvent(e.dx, e.dy, e.left, False, e.right) for e in STROKE]
    return list(STROKE)


def drain(decoder: MouseDecoder, idle: bool = True) -> list[MouseEvent]:
    if idle:
        decoder.idle()
    out = []
    while (event := decoder.next_event()) is not NEED_DATA:
        assert isinstance(event, MouseEvent)
        out.append(event)
    return out


def decode(
    data: bytes, protocol: MouseProtocol | None, *, byte_by_byte: bool = False
) -> list[MouseEvent]:
    decoder = MouseDecoder(protocol)
    if byte_by_byte:
        out = []
        for i in range(len(data)):
            decoder.receive_data(data[i : i + 1])
            out += drain(decoder, idle=False)
        return out + drain(decoder)
    decoder.receive_data(data)
    return drain(decoder)


def wire(protocol: MouseProtocol, events: list[MouseEvent]) -> bytes:
    return b"".join(encode(protocol, e) for e in events)


# ---------------------------------------------------------------------- vectors


@pytest.mark.parametrize(
    ("protocol", "event", "hexbytes"),
    [
        (MS, MouseEvent(0, 0), "40 00 00"),
        (MS, MouseEvent(1, 2, left=True), "6c 01 3e"),  # +2 up is -2 (0xfe) on the wire
        (MS, MouseEvent(-1, -1, left=True, right=True), "73 3f 01"),
        (MS, MouseEvent(127, 127), "49 3f 01"),
        (MS, MouseEvent(-127, -127), "46 01 3f"),
        (LOGI, MouseEvent(0, 0, middle=True), "40 00 00 20"),
        (LOGI, MouseEvent(-1, 1, right=True), "5f 3f 3f 00"),
        (MSC, MouseEvent(0, 0), "87 00 00 00 00"),
        (MSC, MouseEvent(0, 0, left=True, middle=True, right=True), "80 00 00 00 00"),
        (MSC, MouseEvent(1, 2, left=True, middle=True), "81 00 01 01 01"),
        (MSC, MouseEvent(240, -240), "87 78 88 78 88"),
        (MSC, MouseEvent(-3, 3, right=True), "86 ff 01 fe 02"),
    ],
)
def test_vector_both_ways(protocol: MouseProtocol, event: MouseEvent, hexbytes: str) -> None:
    data = bytes.fromhex(hexbytes)
    assert encode(protocol, event) == data
    assert decode(data, protocol) == [event]
    assert decode(data, protocol, byte_by_byte=True) == [event]


@pytest.mark.parametrize("protocol", ALL)
def test_stroke_whole_and_byte_by_byte(protocol: MouseProtocol) -> None:
    events = stroke(protocol)
    data = wire(protocol, events)
    assert decode(data, protocol) == events
    assert decode(data, protocol, byte_by_byte=True) == events


def test_microsoft_wire_y_is_down_mouse_systems_up() -> None:
    up = MouseEvent(0, 5)
    ms, msc = encode(MS, up), encode(MSC, up)
    assert ms[0] & 0x0C == 0x0C and ms[2] == 0x3B  # Y = -5 = 0xfb: Y7..6 in byte 0
    assert msc[2] + msc[4] == 5  # two halves, positive up


def test_microsoft_has_no_middle_button() -> None:
    with pytest.raises(EncodeError, match="middle"):
        encode(MS, MouseEvent(middle=True))


# ---------------------------------------------------------------------- large moves


@pytest.mark.parametrize("protocol", ALL)
@pytest.mark.parametrize(("dx", "dy"), [(1000, -3), (-129, 128), (0, -600), (481, 481)])
def test_large_move_is_split_into_even_packets(protocol: MouseProtocol, dx: int, dy: int) -> None:
    event = MouseEvent(dx, dy, left=True)
    parts = packets(protocol, event)
    limit = max_delta(protocol)
    assert len(parts) == -(-max(abs(dx), abs(dy)) // limit)
    got = decode(b"".join(parts), protocol)
    assert len(got) == len(parts)
    assert sum(e.dx for e in got) == dx and sum(e.dy for e in got) == dy
    assert all(abs(e.dx) <= limit and abs(e.dy) <= limit and e.left for e in got)
    assert max(e.dx for e in got) - min(e.dx for e in got) <= 1  # shared evenly


def test_mouse_systems_delta_bytes_never_look_like_a_header() -> None:
    for d in range(-240, 241, 7):
        data = encode(MSC, MouseEvent(d, -d))
        assert all(not 0x80 <= b <= 0x87 for b in data[1:])


# ---------------------------------------------------------------------- damage


@pytest.mark.parametrize("protocol", ALL)
def test_garbage_before_and_after(protocol: MouseProtocol) -> None:
    events = stroke(protocol)
    # no sync bit / header, no possible 4th byte: cannot start or end a packet
    before, after = bytes([0x01, 0x3F, 0x11, 0x1F]), bytes([0x05, 0x13])
    decoder = MouseDecoder(protocol)
    decoder.receive_data(before + wire(protocol, events) + after)
    assert drain(decoder) == events
    assert decoder.garbage == len(before) + len(after)


@pytest.mark.parametrize("protocol", ALL)
def test_packet_cut_short_at_the_end_waits(protocol: MouseProtocol) -> None:
    data = encode(protocol, MouseEvent(4, 4, right=True))
    decoder = MouseDecoder(protocol)
    decoder.receive_data(data[:2])
    assert drain(decoder) == []
    decoder.receive_data(data[2:])
    assert drain(decoder) == [MouseEvent(4, 4, right=True)]


@pytest.mark.parametrize("protocol", ALL)
def test_sync_like_garbage_costs_nothing(protocol: MouseProtocol) -> None:
    # a lone header or sync byte starts a packet that the next real packet cuts short
    junk = bytes([0x7F]) if protocol is not MSC else bytes([0x83, 0x12])
    events = stroke(protocol)
    assert decode(junk + wire(protocol, events) + junk, protocol) == events


def _positions(start: int) -> list[tuple[MouseProtocol, int]]:
    return [(p, i) for p in ALL for i in range(start, PACKET_SIZE[p])]


@pytest.mark.parametrize(("protocol", "position"), _positions(0))
def test_dropped_byte_costs_only_its_packet(protocol: MouseProtocol, position: int) -> None:
    events = stroke(protocol)
    first = encode(protocol, events[0])
    rest = wire(protocol, events[1:])
    got = decode(first[:position] + first[position + 1 :] + rest, protocol)
    if protocol is LOGI and position == 3:  # the 4th byte lost: the packet is still whole
        assert got == events
    elif protocol is LOGI and position:  # the 4th byte (0x00) completes the cut packet
        assert len(got) == len(events) and got[1:] == events[1:]
    else:
        assert got == events[1:]


@pytest.mark.parametrize(("protocol", "position"), _positions(1))
@pytest.mark.parametrize("inserted", [0x00, 0x15, 0x3F, 0x7A])
def test_inserted_byte_costs_at_most_one_packet(
    protocol: MouseProtocol, position: int, inserted: int
) -> None:
    events = stroke(protocol)
    first = encode(protocol, events[0])
    data = first[:position] + bytes([inserted]) + first[position:] + wire(protocol, events[1:])
    got = decode(data, protocol)
    assert got[-(len(events) - 1) :] == events[1:]  # everything after decodes exactly
    assert len(got) <= len(events)


@pytest.mark.parametrize("protocol", [MS, LOGI])
@pytest.mark.parametrize("high", [0x80, 0x00])
def test_seven_bit_protocols_on_an_eight_bit_port(protocol: MouseProtocol, high: int) -> None:
    events = stroke(protocol)
    data = bytes(b | high for b in identification(protocol) + wire(protocol, events))
    assert decode(data, protocol) == events
    assert decode(data, None) == events


# ---------------------------------------------------------------------- identification


@pytest.mark.parametrize(("ident", "expected"), [(b"M", MS), (b"M3", LOGI)])
@pytest.mark.parametrize("given", [None, MS])
def test_identification_is_recognised(
    ident: bytes, expected: MouseProtocol, given: MouseProtocol | None
) -> None:
    events = [MouseEvent(2, -2), MouseEvent(0, 0, left=True)]
    decoder = MouseDecoder(given)
    decoder.receive_data(ident + wire(MS, events))
    assert drain(decoder) == events
    assert decoder.identification == ident
    assert decoder.protocol is expected
    assert decoder.garbage == 0


def test_identification_bytes() -> None:
    assert identification(MS) == b"M"
    assert identification(LOGI) == b"M3"
    assert identification(MSC) == b""


def test_microsoft_decoder_turns_logitech_at_a_fourth_byte() -> None:
    decoder = MouseDecoder(MS)
    decoder.receive_data(encode(MS, MouseEvent(1, 1, left=True)) + b"\x20")
    assert drain(decoder) == [MouseEvent(1, 1, left=True), MouseEvent(0, 0, True, True, False)]
    assert decoder.protocol is LOGI
    decoder.receive_data(encode(LOGI, MouseEvent(2, 0, left=True)))
    assert drain(decoder) == [MouseEvent(2, 0, left=True)]


def test_logitech_packet_without_fourth_byte() -> None:
    """A real Logitech mouse sends the 4th byte only while the middle button is down."""
    decoder = MouseDecoder(LOGI)
    decoder.receive_data(encode(LOGI, MouseEvent(0, 0, middle=True)))
    decoder.receive_data(encode(MS, MouseEvent(5, 0)))
    assert drain(decoder, idle=False) == [MouseEvent(0, 0, middle=True)]  # 2nd held back
    assert drain(decoder) == [MouseEvent(5, 0, middle=True)]  # quiet line: it is whole
    decoder.receive_data(encode(MS, MouseEvent(1, 0)) + encode(MS, MouseEvent(2, 0)))
    assert drain(decoder) == [MouseEvent(1, 0, middle=True), MouseEvent(2, 0, middle=True)]


# ---------------------------------------------------------------------- detection


@pytest.mark.parametrize("protocol", ALL)
@pytest.mark.parametrize("with_ident", [True, False])
def test_detection_from_the_stream(protocol: MouseProtocol, with_ident: bool) -> None:
    events = stroke(protocol)
    data = (identification(protocol) if with_ident else b"") + wire(protocol, events)
    decoder = MouseDecoder()
    assert decoder.protocol is None
    decoder.receive_data(data)
    assert drain(decoder) == events  # nothing lost while detecting
    assert decoder.protocol is protocol  # without "M3", Logitech's 4th bytes tell


def test_detection_waits_while_undecided() -> None:
    decoder = MouseDecoder()
    decoder.receive_data(encode(MSC, MouseEvent(3, 3)))
    assert drain(decoder) == [] and decoder.protocol is None


def test_bad_arguments_are_type_errors() -> None:
    with pytest.raises(TypeError):
        MouseDecoder("ms")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        MouseEvent(1.5, 0)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        MouseEvent(0, 0, left=1)  # type: ignore[arg-type]
