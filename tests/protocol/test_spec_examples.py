"""The worked examples of SPEC.md section 3 are checked against the codec, both ways."""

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
    "Profile": Profile, "get_profile": get_profile,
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
    return eval(example["message"], dict(_NAMESPACE))  # noqa: S307 - our own spec


def test_spec_has_examples_of_every_message_type() -> None:
    kinds = {type(_message(e)) for e in EXAMPLES}
    expected = set(codec.COMMAND_TYPES.values()) | set(codec.REPLY_TYPES.values())
    assert expected | {c.ErrorReply} <= kinds
    acked = {_message(e).command for e in EXAMPLES if isinstance(_message(e), c.Ack)}
    assert acked == {op for op, t in codec.REPLY_TYPES.items() if t is c.Ack}


@pytest.mark.parametrize("example", EXAMPLES, ids=[e["message"][:40] for e in EXAMPLES])
def test_example_encodes_to_its_bytes(example: dict[str, str]) -> None:
    wire = bytes.fromhex(example["wire"])
    raw = bytes.fromhex(example["raw"])
    message = _message(example)
    assert codec.encode(int(example["seq"]), message) == wire
    assert cobs.decode(wire[1:-1]) == raw
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]


@pytest.mark.parametrize("example", EXAMPLES, ids=[e["message"][:40] for e in EXAMPLES])
def test_example_decodes_to_its_message(example: dict[str, str]) -> None:
    seq, message = codec.decode(bytes.fromhex(example["wire"]))
    assert seq == int(example["seq"])
    assert message == _message(example)
    if isinstance(message, c.Ack):
        assert message.command == _message(example).command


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
