"""The worked examples of SPEC.md are checked against the codec, both ways, and the SPEC's
tables against the code they describe."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from cobs import cobs

from protocol import codec
from protocol import commands as c
from protocol.profile import Profile, get_profile

SPEC = Path(codec.__file__).with_name("SPEC.md")
_BLOCK = re.compile(r"^```frame-example\n(.*?)^```", re.S | re.M)
_NAMESPACE = {name: getattr(c, name) for name in c.__all__} | {
    "Profile": Profile,
    "get_profile": get_profile,
}


def _examples() -> list[dict[str, str]]:
    examples = []
    for block in _BLOCK.findall(SPEC.read_text(encoding="utf-8")):
        fields: dict[str, str] = {}
        key = None
        for line in block.splitlines():
            if line[:1].isspace() and key is not None:
                fields[key] += " " + line.strip()
            else:
                key, _, value = line.partition("=")
                key = key.strip()
                fields[key] = value.strip()
        examples.append(fields)
    return examples


EXAMPLES = _examples()


def _message(example: dict[str, str]) -> c.Command | c.Reply:
    message = eval(example["message"], dict(_NAMESPACE))  # noqa: S307 - our own spec
    assert isinstance(message, c.Command | c.Reply)
    return message


def _ack_command(example: dict[str, str]) -> c.Opcode | None:
    message = _message(example)
    assert isinstance(message, c.Ack)
    return message.command


def test_spec_has_examples_of_every_message_type() -> None:
    kinds = {type(_message(e)) for e in EXAMPLES}
    expected = set(codec.COMMAND_TYPES.values()) | set(codec.REPLY_TYPES.values())
    assert expected | {c.ErrorReply} <= kinds
    acked = {_ack_command(e) for e in EXAMPLES if isinstance(_message(e), c.Ack)}
    assert acked == {op for op, t in codec.REPLY_TYPES.items() if t is c.Ack}


def _session(example: dict[str, str]) -> int | None:
    return int(example["session"], 0) if "session" in example else None


def test_every_command_example_states_its_session() -> None:
    for example in EXAMPLES:
        is_command = isinstance(_message(example), c.Command)
        assert ("session" in example) == is_command, example["message"]


@pytest.mark.parametrize("example", EXAMPLES, ids=[e["message"][:40] for e in EXAMPLES])
def test_example_encodes_to_its_bytes(example: dict[str, str]) -> None:
    wire = bytes.fromhex(example["wire"])
    raw = bytes.fromhex(example["raw"])
    message = _message(example)
    assert codec.encode(int(example["seq"]), message, session=_session(example) or 0) == wire
    assert cobs.decode(wire[1:-1]) == raw
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]


@pytest.mark.parametrize("example", EXAMPLES, ids=[e["message"][:40] for e in EXAMPLES])
def test_example_decodes_to_its_message(example: dict[str, str]) -> None:
    seq, session, message = codec.decode_envelope(bytes.fromhex(example["wire"]))
    assert seq == int(example["seq"])
    assert session == _session(example)
    assert message == _message(example)
    if isinstance(message, c.Ack):
        assert message.command == _ack_command(example)


def test_an_example_ends_in_a_full_cobs_block() -> None:
    """SPEC 2.1: a frame ending in 254 non-zero bytes ends in 0xFF and them, no 0x01."""
    for example in EXAMPLES:
        raw = bytes.fromhex(example["raw"])
        wire = bytes.fromhex(example["wire"])
        if len(raw) > 254 and 0 not in raw[-254:] and raw[-255] == 0:
            assert wire[-256] == 0xFF and wire[-255:-1] == raw[-254:]
            return
    raise AssertionError("no example ends in a full 254-byte COBS block")


def test_profile_table_gives_every_profile_value() -> None:
    text = SPEC.read_text(encoding="utf-8")
    header = re.search(r"^\| field \| (`\w+`(?: \| `\w+`)*) \|$", text, re.M)
    assert header is not None
    names = re.findall(r"`(\w+)`", header.group(1))
    assert {"gmr270", "extended"} <= set(names)
    rows = dict(re.findall(r"^\| `(\w+)` \| ((?:\d+ \| )*\d+) \|$", text, re.M))
    for i, name in enumerate(names):
        profile = get_profile(name)
        for field_name in codec.PROFILE_INT_FIELDS:
            assert int(rows[field_name].split(" | ")[i]) == getattr(profile, field_name), (
                name,
                field_name,
            )


def test_crc_check_value_quoted_in_spec() -> None:
    from protocol.crc import crc32

    assert "`0xCBF43926`" in SPEC.read_text(encoding="utf-8")
    assert crc32(b"123456789") == 0xCBF43926


def test_profile_fields_listed_in_spec_cover_the_profile() -> None:
    import dataclasses

    ints = [f.name for f in dataclasses.fields(Profile) if f.name != "name"]
    assert sorted(ints) == sorted(codec.PROFILE_INT_FIELDS)
    listed = re.search(r"in this order: (.*?) \|", SPEC.read_text(encoding="utf-8"))
    assert listed is not None
    assert re.findall(r"`(\w+)`", listed.group(1)) == list(codec.PROFILE_INT_FIELDS)


def test_facts_table_in_spec_matches_the_code() -> None:
    """Section 1's table of commands says what ``protocol.commands.FACTS`` says."""
    text = SPEC.read_text(encoding="utf-8")
    rows = [
        [cell.strip() for cell in line.split("|")[1:6]]
        for line in text.splitlines()
        if re.match(r"^\| [A-Z_, ]+ \| (yes|no) \|", line)
    ]
    seen: set[c.Opcode] = set()
    for names, changing, staged, picture, reports in rows:
        for name in names.split(", "):
            facts = c.facts(c.Opcode[name])
            seen.add(c.Opcode[name])
            assert facts.changes_state == (changing == "yes"), name
            assert facts.staged == (staged == "yes"), name
            assert facts.writes_picture == picture.startswith("yes"), name
            assert facts.reads_picture == (reports == "yes"), name
    assert seen == set(c.FACTS)
