"""The runner and the Session's low-level API against an in-process device."""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from protocol.commands import ErrorCode, LutKind, Source
from protocol.profile import get_profile
from station.errors import ScriptError
from station.files.images import frame_crc, load_image
from station.sessions import Session, run_text
from station.sessions.runner import load_script
from station.sessions.tables import bank_ramp, lut_function

from ..device_link import DeviceLink

IDENTITY = """\
reset 32x16
bank 0 ramp
lut input 0 0 fn=identity
lut output 0 0 fn=identity
lut output 0 1 fn=identity
lut output 0 2 fn=identity
commit
"""


@pytest.fixture
def fresh(tmp_path: Path) -> Iterator[Callable[[], Session]]:
    """Sessions on fresh in-process devices, closed after the test."""
    made: list[Session] = []

    def make() -> Session:
        made.append(Session(DeviceLink(), input_dir=tmp_path, output_dir=tmp_path))
        return made[-1]

    yield make
    for s in made:
        s.link.close()


@pytest.fixture
def session(fresh: Callable[[], Session]) -> Session:
    return fresh()


def run(session: Session, text: str):
    return run_text(text, session, out=None)


def test_identity_datapath_shows_the_bank(session: Session, tmp_path: Path) -> None:
    result = run(session, IDENTITY + "readframe file=f.png\nreadframe file=f.npy\n")
    ramp = bank_ramp(32, 16, "x")
    frame = session.link.device.frame()
    assert frame.shape == (16, 32, 3)
    np.testing.assert_array_equal(frame, np.repeat(ramp[:, :, None], 3, axis=2))
    np.testing.assert_array_equal(load_image(tmp_path / "f.png"), frame)
    np.testing.assert_array_equal(np.load(tmp_path / "f.npy"), frame)
    assert result.steps == 9 and result.stats.frames_read == 2


def test_expect_frame_passes_on_the_device_crc_and_stops_on_another(session: Session) -> None:
    run(session, IDENTITY)
    crc = frame_crc(session.link.device.frame())
    assert crc == zlib.crc32(session.link.device.frame().tobytes())
    run(session, f"expect frame crc={crc:08x}\n")
    with pytest.raises(ScriptError) as info:
        run(session, f"commit\n\n# wrong on purpose\nexpect frame crc={crc ^ 1:08x}\nstatus\n")
    assert info.value.line == 4
    assert f"crc={crc:08x}" in str(info.value)


def test_a_failed_expectation_stops_the_run(session: Session) -> None:
    with pytest.raises(ScriptError) as info:
        run(session, IDENTITY + "expect bank 0 crc=0\nbank 1 fill=9\n")
    assert info.value.line == 8
    assert session.link.device.bank(1).max() == 0  # the line after it never ran


def test_expect_bank(session: Session) -> None:
    run(session, "reset 8x8\nbank 2 fill=5\n")
    crc = zlib.crc32(bytes([5] * 64))
    run(session, f"expect bank 2 crc={crc:#x}\n")


def test_expect_error_passes_only_on_that_refusal(session: Session) -> None:
    run(session, "expect error OUT_OF_RANGE\nselector 0 0 bank 99\n")
    with pytest.raises(ScriptError, match="answered BAD_STATE") as info:
        run(session, "commit\nexpect error OUT_OF_RANGE\nselector 0 1 previous 0\n")
    assert info.value.line == 3
    with pytest.raises(ScriptError, match="accepted the command") as info:
        run(session, "expect error OUT_OF_RANGE\nselector 0 0 bank 1\n")
    assert info.value.line == 2


def test_an_unexpected_refusal_stops_with_its_line(session: Session) -> None:
    with pytest.raises(ScriptError, match="refused") as info:
        run(session, "commit\nalu 9 add\ncommit\n")
    assert info.value.line == 2


def test_malformed_script_sends_nothing(session: Session) -> None:
    with pytest.raises(ScriptError) as info:
        run(session, "bank 0 fill=1\nbank 1 fill=oops\n")
    assert info.value.line == 2
    assert session.link.stats.frames_sent == 1  # IDENTIFY, when the link was opened


def test_writeback_pass(session: Session) -> None:
    run(session, IDENTITY + "lut input 0 1 fn=const=100\nroute 0 writeback 1 3\ncommit\npass 0\n")
    expected = np.minimum(bank_ramp(32, 16, "x").astype(int) + 100, 255)
    np.testing.assert_array_equal(session.link.device.bank(3), expected)


def test_bank_and_lut_files(session: Session, tmp_path: Path) -> None:
    data = (np.arange(32 * 16) % 251).astype(np.uint8).reshape(16, 32)
    np.save(tmp_path / "bank.npy", data)
    (tmp_path / "lut.txt").write_text("# a table\n" + ", ".join(str(255 - i) for i in range(256)))
    run(
        session,
        "reset 32x16\nbank 4 file=bank.npy\nselector 0 0 bank 4\n"
        "lut input 0 0 file=lut.txt\n" + IDENTITY.split("commit")[0].split("\n", 3)[3] + "commit\n",
    )
    np.testing.assert_array_equal(session.link.device.bank(4), data)
    np.testing.assert_array_equal(session.link.device.frame()[:, :, 1], 255 - data)


def test_bank_file_of_the_wrong_size_is_refused(session: Session, tmp_path: Path) -> None:
    np.save(tmp_path / "small.npy", np.zeros((4, 4), np.uint8))
    with pytest.raises(ScriptError, match="shape") as info:
        run(session, "reset 32x16\nbank 0 file=small.npy\n")
    assert info.value.line == 2


def test_lut_values_out_of_range_are_refused(session: Session) -> None:
    with pytest.raises(ScriptError, match="outside 0..255") as info:
        run(session, "lut output 0 0 values=1,256\n")
    assert info.value.line == 1
    with pytest.raises(ScriptError, match="outside -32768..32767"):
        run(session, "lut input 0 0 values=40000\n")


def test_lut_slices_with_offset(session: Session) -> None:
    run(session, "reset 4x4\nlut output 0 0 offset=4096 values=10,20,30\ncommit\n")
    assert session.link.device.frame()[0, 0, 0] == 10  # bank 0 is zero: ALU result 0


def test_lut_generators() -> None:
    prof = get_profile("gmr270")
    assert lut_function("identity", LutKind.INPUT, 256, prof).tolist() == list(range(256))
    out = lut_function("identity", LutKind.OUTPUT, 8192, prof)
    assert out[4096] == 0 and out[4096 + 17] == 17 and out[0] == 0 and out[-1] == 255
    ramp = lut_function("ramp", LutKind.OUTPUT, 8192, prof)
    assert ramp[0] == 0 and ramp[-1] == 255 and np.all(np.diff(ramp) >= 0)
    assert lut_function("ramp", LutKind.INPUT, 256, prof)[-1] == prof.alu_max
    assert lut_function("const", LutKind.INPUT, 4, prof, const=-7).tolist() == [-7] * 4
    neg = lut_function("identity", LutKind.OUTPUT, 8192, prof, scale=-1, bias=255)
    assert neg[4096] == 255 and neg[4096 + 255] == 0
    assert lut_function("const", LutKind.INPUT, 2, prof, const=99999).tolist() == [32767] * 2


def test_bank_ramps_span_0_to_255() -> None:
    for axis in ("x", "y", "xy"):
        ramp = bank_ramp(64, 48, axis)
        assert ramp.dtype == np.uint8 and ramp.min() == 0 and ramp.max() >= 250


def test_record_then_replay_is_bit_identical(fresh: Callable[[], Session]) -> None:
    text, _ = load_script("example:lowlevel_ramp")
    results = [run_text(text, fresh(), record=True, out=None) for _ in range(2)]
    assert results[0].crcs == results[1].crcs and len(results[0].crcs) >= 4
    recorded = results[0].recorded
    assert recorded is not None
    run_text(recorded, fresh(), out=None)
    # the recorded script checks every frame: a changed table breaks the replay at its line
    broken = recorded.replace(
        "lut output 0 2 fn=identity scale=-1 bias=255",
        "lut output 0 2 fn=identity scale=-1 bias=254",
    )
    with pytest.raises(ScriptError) as info:
        run_text(broken, fresh(), out=None)
    line = broken.splitlines()[info.value.line - 1]
    assert line.startswith("expect frame")


def test_record_adds_expect_lines_after_commits(fresh: Callable[[], Session]) -> None:
    s = fresh()
    result = run_text(IDENTITY + "commit\nexpect frame crc=0\n", s, record=True, out=None)
    lines = result.recorded.splitlines()
    crc = frame_crc(s.link.device.frame())
    assert lines[7] == f"expect frame crc=0x{crc:08x}  # recorded"
    assert lines[-1] == f"expect frame crc=0x{crc:08x}"  # rewritten in place, not checked
    assert sum(line.startswith("expect frame") for line in lines) == 2


def test_status_and_echo_print(session: Session) -> None:
    printed: list[str] = []
    run_text("echo hello\nstatus\n", session, out=printed.append)
    assert printed[0] == "hello" and printed[1].startswith("status: frame ")


def test_high_level_commands_need_a_scene(session: Session) -> None:
    for text in ("apply\n", "snapshot a.png\n", "expect error-rms<=1\n"):
        with pytest.raises(ScriptError, match="scene first") as info:
            run(session, "commit\n" + text)
        assert info.value.line == 2


def test_summary_counts(session: Session) -> None:
    result = run(session, IDENTITY + "readframe\nstatus\n")
    assert result.steps == 9
    assert result.stats.bytes_sent > 32 * 16 and result.stats.frames_read == 1
    assert "9 commands" in result.summary()


def test_unknown_example_is_a_script_error() -> None:
    with pytest.raises(ScriptError, match="no example script"):
        load_script("example:nope")


def test_a_python_session_is_transcribed_into_a_replayable_script(
    fresh: Callable[[], Session],
) -> None:
    s = fresh()
    s.record_frames = True
    s.reset(16, 8)
    s.bank(0, ramp="x")
    s.lut(LutKind.INPUT, 0, 0, fn="identity")
    for channel in range(3):
        s.lut(LutKind.OUTPUT, 0, channel, fn="identity", scale=-1, bias=255)
    s.commit()
    with s.expect_refusal(ErrorCode.OUT_OF_RANGE):
        s.selector(0, 0, Source.BANK, 42)
    s.lut(LutKind.INPUT, 0, 1, values=[7] * 256)
    s.commit()
    text = s.transcript_text()
    lines = text.splitlines()
    assert lines[1:4] == ["reset 16x8", "bank 0 ramp", "lut input 0 0 fn=identity"]
    assert "lut output 0 2 fn=identity scale=-1 bias=255" in lines
    assert "expect error OUT_OF_RANGE" in lines and "selector 0 0 bank 42" in lines
    assert "lut input 0 1 values=256*7" in lines
    assert sum(line.startswith("expect frame crc=") for line in lines) == 2
    assert lines[-1] == f"expect frame crc=0x{frame_crc(s.link.device.frame()):08x}"
    replay = fresh()
    run_text(text, replay, out=None)  # every recorded frame CRC is checked
    np.testing.assert_array_equal(replay.link.device.frame(), s.link.device.frame())
    assert replay.transcript == lines[1:]
