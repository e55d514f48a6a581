"""Any low-level session replays to bit-identical frames (random programs, in-process)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from station.sessions import Session, run_text

from ..device_link import DeviceLink

_P = st.integers(0, 1)
_BANK = st.integers(0, 7)

_LINES = st.one_of(
    st.builds("bank {} fill={}".format, _BANK, st.integers(0, 255)),
    st.builds("bank {} ramp axis={}".format, _BANK, st.sampled_from(["x", "y", "xy"])),
    st.builds(
        "lut input {} {} fn={} scale={} bias={}".format,
        _P,
        _P,
        st.sampled_from(["identity", "ramp", "zero"]),
        st.integers(-4, 4),
        st.integers(-300, 300),
    ),
    st.builds(
        "lut output {} {} fn={} scale={}".format,
        _P,
        st.integers(0, 2),
        st.sampled_from(["identity", "ramp"]),
        st.sampled_from([1, -1, 0.5, 2]),
    ),
    st.builds(
        "lut input {} {} offset={} values={}".format,
        _P,
        _P,
        st.integers(0, 250),
        st.integers(-5000, 5000),
    ),
    st.builds("selector {} {} bank {}".format, _P, _P, _BANK),
    st.builds("selector 1 {} previous {}".format, _P, st.integers(0, 2)),
    st.builds("alu {} {} shift={}".format, _P, st.sampled_from(["add", "sub"]), st.integers(0, 4)),
    st.builds("route {} writeback {} {}".format, _P, st.integers(0, 2), _BANK),
    st.builds("route {} display".format, _P),
    st.builds("display live {}".format, _P),
    st.builds("display banks {} {} {}".format, _BANK, _BANK, _BANK),
    st.just("commit"),
    st.builds("pass {}".format, _P),
)


@settings(max_examples=20, deadline=None)
@given(st.lists(_LINES, min_size=1, max_size=25))
def test_random_programs_replay_bit_identically(lines: list[str]) -> None:
    text = "reset 12x5\n" + "\n".join(lines) + "\ncommit\n"
    first = Session(DeviceLink())
    second = Session(DeviceLink())
    try:
        recorded = run_text(text, first, record=True, out=None)
        assert recorded.recorded is not None
        run_text(recorded.recorded, second, out=None)  # checks every recorded frame CRC
        assert first.link.device.frame().tobytes() == second.link.device.frame().tobytes()
        for bank in range(8):
            assert first.link.device.bank_checksum(bank) == second.link.device.bank_checksum(bank)
    finally:
        first.link.close()
        second.link.close()
