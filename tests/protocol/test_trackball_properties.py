"""Hypothesis: every event in range survives encode then decode; any move survives as
packets that sum to it; random bytes never raise and never stop the decoder resyncing."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from protocol.trackball import (
    NEED_DATA,
    MouseDecoder,
    MouseEvent,
    MouseProtocol,
    encode,
    max_delta,
)


def _events(protocol: MouseProtocol, limit: int | None = None) -> st.SearchStrategy[MouseEvent]:
    bound = max_delta(protocol) if limit is None else limit
    delta = st.integers(-bound, bound)
    middle = st.just(False) if protocol is MouseProtocol.MICROSOFT else st.booleans()
    return st.builds(MouseEvent, delta, delta, st.booleans(), middle, st.booleans())


def _decode(decoder: MouseDecoder, data: bytes) -> list[MouseEvent]:
    decoder.receive_data(data)
    decoder.idle()
    out = []
    while (event := decoder.next_event()) is not NEED_DATA:
        assert isinstance(event, MouseEvent)
        out.append(event)
    return out


@given(st.data())
def test_round_trip_in_range(data: st.DataObject) -> None:
    protocol = data.draw(st.sampled_from(list(MouseProtocol)))
    events = data.draw(st.lists(_events(protocol), min_size=1, max_size=20))
    wire = b"".join(encode(protocol, e) for e in events)
    assert _decode(MouseDecoder(protocol), wire) == events


@given(st.data())
def test_large_moves_sum_to_the_move(data: st.DataObject) -> None:
    protocol = data.draw(st.sampled_from(list(MouseProtocol)))
    event = data.draw(_events(protocol, limit=5000))
    got = _decode(MouseDecoder(protocol), encode(protocol, event))
    assert sum(e.dx for e in got) == event.dx and sum(e.dy for e in got) == event.dy
    assert all(e.buttons == event.buttons for e in got)


@given(st.data())
def test_resynchronises_after_random_garbage(data: st.DataObject) -> None:
    protocol = data.draw(st.sampled_from(list(MouseProtocol)))
    junk = data.draw(st.binary(max_size=64))
    events = data.draw(st.lists(_events(protocol), min_size=2, max_size=8))
    wire = b"".join(encode(protocol, e) for e in events)
    got = _decode(MouseDecoder(protocol), junk + wire)
    # the junk may end in a partial packet that eats into the first real one, or in one or
    # more whole (wrong) packets; from the second real packet on, all decode exactly (on a
    # Microsoft line, junk that looks like a Logitech 4th byte may leave "middle" held: a
    # Microsoft mouse never sends the 4th byte that would release it)
    tail = got[len(got) - len(events) + 1 :]
    if protocol is MouseProtocol.MICROSOFT:
        tail = [MouseEvent(e.dx, e.dy, e.left, False, e.right) for e in tail]
    assert tail == events[1:]


@given(st.binary(max_size=400), st.sampled_from([None, *MouseProtocol]))
def test_random_bytes_never_raise(data: bytes, protocol: MouseProtocol | None) -> None:
    decoder = MouseDecoder(protocol)
    for i in range(0, len(data), 7):
        decoder.receive_data(data[i : i + 7])
        _decode(decoder, b"")


@given(st.data())
def test_detection_finds_the_family_and_loses_nothing(data: st.DataObject) -> None:
    protocol = data.draw(st.sampled_from(list(MouseProtocol)))
    events = data.draw(st.lists(_events(protocol), min_size=8, max_size=20))
    seven_bit = protocol is not MouseProtocol.MOUSESYSTEMS
    high = data.draw(st.sampled_from([0x00, 0x80])) if seven_bit else 0x00  # 8-bit port
    wire = bytes(b | high for b in b"".join(encode(protocol, e) for e in events))
    decoder = MouseDecoder()
    got = _decode(decoder, wire)
    if seven_bit:
        assert decoder.protocol in (MouseProtocol.MICROSOFT, MouseProtocol.LOGITECH)
    else:
        assert decoder.protocol is MouseProtocol.MOUSESYSTEMS
    assert got == events
