"""The worked examples of TRACKBALL.md are checked against the codec, both ways."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from protocol import trackball
from protocol.trackball import NEED_DATA, MouseDecoder, MouseEvent, MouseProtocol, encode

SPEC = Path(trackball.__file__).with_name("TRACKBALL.md")
_BLOCK = re.compile(r"^```mouse-example\n(.*?)^```", re.S | re.M)


def _examples() -> list[dict[str, str]]:
    examples = []
    for block in _BLOCK.findall(SPEC.read_text(encoding="utf-8")):
        fields: dict[str, str] = {}
        key = ""
        for line in block.splitlines():
            if line[:1].isspace() and key:
                fields[key] += " " + line.strip()
            else:
                key, _, value = line.partition("=")
                key = key.strip()
                fields[key] = value.strip()
        examples.append(fields)
    return examples


EXAMPLES = _examples()


def _events(text: str) -> list[MouseEvent]:
    value = eval(f"[{text}]", {"MouseEvent": MouseEvent})  # noqa: S307 - our own spec
    assert isinstance(value, list) and all(isinstance(e, MouseEvent) for e in value)
    return value


def test_spec_has_examples_of_every_protocol() -> None:
    assert {MouseProtocol(e["protocol"]) for e in EXAMPLES} == set(MouseProtocol)


@pytest.mark.parametrize("example", EXAMPLES, ids=[e["event"] for e in EXAMPLES])
def test_example_both_ways(example: dict[str, str]) -> None:
    protocol = MouseProtocol(example["protocol"])
    (event,) = _events(example["event"])
    data = bytes.fromhex(example["wire"])
    assert encode(protocol, event) == data
    decoder = MouseDecoder(protocol)
    decoder.receive_data(data)
    decoder.idle()
    got = []
    while (out := decoder.next_event()) is not NEED_DATA:
        got.append(out)
    assert got == _events(example.get("decoded", example["event"]))
