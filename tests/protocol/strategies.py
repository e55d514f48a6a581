"""Hypothesis strategies for every command and reply (shared by the protocol tests)."""

from __future__ import annotations

from hypothesis import strategies as st

from protocol import commands as c
from protocol.codec import PROFILE_INT_FIELDS, REPLY_TYPES
from protocol.profile import Profile

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
data = st.binary(max_size=600)
text = st.text(max_size=40)

profiles = st.builds(Profile, name=text, **{name: u32 for name in PROFILE_INT_FIELDS})

ACKED = sorted(op for op, t in REPLY_TYPES.items() if t is c.Ack)

commands: st.SearchStrategy[c.Command] = st.one_of(
    st.just(c.Identify()),
    st.builds(c.Reset, u16, u16),
    st.just(c.Status()),
    st.builds(c.LoadBank, u8, u32, data),
    st.builds(c.ReadBank, u8, u32, u32),
    st.builds(c.BankChecksum, u8),
    st.builds(c.LoadLut, st.just(c.LutKind.OUTPUT), u8, u8, u32, data),
    st.builds(
        c.LoadLut, st.just(c.LutKind.INPUT), u8, u8, u32, data.map(lambda b: b[: len(b) // 2 * 2])
    ),
    st.builds(c.SetSelector, u8, u8, st.sampled_from(c.Source), u8, u8),
    st.builds(c.SetAlu, u8, st.sampled_from(c.AluOp), st.integers(0, 15)),
    st.builds(c.SetRouting, u8, st.sampled_from(c.Route), u8, u8),
    st.builds(c.SetDisplay, st.sampled_from(c.DisplayMode), u8, st.tuples(u8, u8, u8)),
    st.just(c.Commit()),
    st.builds(c.TriggerPass, u8),
    st.builds(c.ReadFrame, u32, u32),
)

replies: st.SearchStrategy[c.Reply] = st.one_of(
    st.builds(c.IdentifyReply, text, text, text, profiles, st.integers(1, 0xFFFFFFFF), u32),
    st.builds(c.Ack, st.sampled_from([c.Opcode(op) for op in ACKED])),
    st.builds(c.StatusReply, u32, u32, st.booleans(), st.booleans(), u32, u32, u32),
    st.builds(c.BankData, u8, u32, data),
    st.builds(c.ChecksumReply, u32),
    st.builds(c.CommitReply, u32),
    st.builds(c.PassReply, u32),
    st.builds(c.FrameData, u32, u32, data),
    st.builds(c.ErrorReply, st.sampled_from(c.ErrorCode), text),
)

messages = st.one_of(commands, replies)
