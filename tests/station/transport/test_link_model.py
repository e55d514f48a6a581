"""A stateful property test: random commands, line faults, reconnects, hang-ups and a
second host against a model of the device (its banks and whether its state is ours).

Whatever happens on the line, every read gives the model's bytes, the link's predicted
generation is the device's whenever it says nothing changed, and another host's work is
always noticed (``device_changed`` or ``SessionLostError``), never taken for ours.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from protocol import commands as c
from station.errors import DeviceGoneError, SessionLostError
from station.transport.link import Link

from ..fake_device import TINY, FakeDevice, FakePort

PROFILE = replace(TINY, width=64, height=32, max_payload=1024)
SIZE = PROFILE.width * PROFILE.height
BANKS = st.integers(0, PROFILE.banks - 1)


class LinkMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.device = FakeDevice(PROFILE)
        self.link = Link(
            FakePort(self.device),
            url="fake://",
            timeout=1.5,
            opener=lambda url: FakePort(self.device),
        )
        self.link.identify()
        self.banks = [bytes(SIZE) for _ in range(PROFILE.banks)]
        self.passes = 0

    def teardown(self) -> None:
        self.link.close()

    @rule(bank=BANKS, seed=st.integers(0, 2**16))
    def load(self, bank: int, seed: int) -> None:
        data = np.random.default_rng(seed).integers(0, 256, SIZE, dtype=np.uint8).tobytes()
        self.link.load_bank(bank, data)
        self.banks[bank] = data

    @rule(bank=BANKS, offset=st.integers(0, SIZE - 1), length=st.integers(1, 3000))
    def read(self, bank: int, offset: int, length: int) -> None:
        length = min(length, SIZE - offset)
        assert self.link.read_bank(bank, offset, length) == self.banks[bank][offset:][:length]

    @rule()
    def trigger_pass(self) -> None:
        self.link.trigger_pass(0)
        self.passes += 1
        assert self.device.executed[c.TriggerPass] == self.passes  # once, whatever the line

    @rule(
        kind=st.sampled_from(["drop_replies", "damage_replies", "drop_commands"]),
        count=st.integers(1, 3),
    )
    def line_fault(self, kind: str, count: int) -> None:
        setattr(self.device.faults, kind, count)

    @rule(longest=st.sampled_from([0, 200, 400, 700]))
    def narrow_line(self, longest: int) -> None:
        self.device.faults.longest_frame = longest  # longer frames are lost until reset

    @rule(bank=BANKS, value=st.integers(0, 255), check=st.booleans())
    def second_host(self, bank: int, value: int, check: bool) -> None:
        with Link(FakePort(self.device), url="fake://other", timeout=1.5) as other:
            other.identify()
            other.load_bank(bank, bytes([value]) * SIZE)
        self.banks[bank] = bytes([value]) * SIZE
        if check:  # the station's check before an update
            assert self.link.device_changed()
        else:  # or straight on: refused, not executed
            passes = self.device.executed[c.TriggerPass]
            try:
                self.link.trigger_pass(0)
            except SessionLostError:
                pass
            else:  # pragma: no cover - a stale command must never run
                raise AssertionError("a command of an ended session ran")
            assert self.device.executed[c.TriggerPass] == passes
            assert self.link.device_changed()

    @rule()
    def reconnect(self) -> None:
        self.link.reconnect()

    @rule()
    def hang_up(self) -> None:
        self.link._exchange.port.hang_up()  # type: ignore[attr-defined]
        try:
            self.link.status()
        except DeviceGoneError:
            pass
        self.link.reconnect()

    @precondition(lambda self: self.device.faults.longest_frame == 0)
    @rule()
    def in_step(self) -> None:
        assert not self.link.device_changed()
        assert self.link.generation == self.device.generation
        assert self.link.session == self.device.session

    @invariant()
    def no_thread_without_a_link(self) -> None:
        assert not self.link.closed


LinkMachine.TestCase.settings = settings(max_examples=10, stateful_step_count=12, deadline=None)
TestLinkModel = LinkMachine.TestCase
