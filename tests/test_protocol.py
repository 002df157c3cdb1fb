"""Command framing against the reference's worked example, and reply validation."""

from __future__ import annotations

import pytest

from kinect_driver.errors import ProtocolError
from kinect_driver.protocol import Opcode, Register, build_command, parse_reply, words

from .golden import WRITE_REGISTER_COMMAND, WRITE_REGISTER_REPLY


def test_worked_example_command_and_reply():
    assert build_command(Opcode.SET_PARAM, 7, words(Register.DEPTH_STREAM, 2)) == WRITE_REGISTER_COMMAND
    assert parse_reply(WRITE_REGISTER_REPLY, Opcode.SET_PARAM, 7) == b"\x00\x00"


@pytest.mark.parametrize(
    ("reply", "message"),
    [
        (WRITE_REGISTER_REPLY[:7], "shorter than"),
        (b"XX" + WRITE_REGISTER_REPLY[2:], "magic"),
        (WRITE_REGISTER_REPLY[:6] + b"\x08\x00" + WRITE_REGISTER_REPLY[8:], "tag"),
        (WRITE_REGISTER_REPLY[:4] + b"\x02\x00" + WRITE_REGISTER_REPLY[6:], "opcode"),
        (WRITE_REGISTER_REPLY[:2] + b"\x02\x00" + WRITE_REGISTER_REPLY[4:], "length field"),
        (WRITE_REGISTER_REPLY[:8] + b"\x05\x00", "NACK 5 \\(bad parameters\\)"),
    ],
)
def test_bad_replies_raise_protocol_error(reply, message):
    with pytest.raises(ProtocolError, match=message):
        parse_reply(reply, Opcode.SET_PARAM, 7)


def test_odd_or_oversized_payloads_are_refused():
    with pytest.raises(ValueError, match="16-bit words"):
        build_command(Opcode.SET_PARAM, 0, b"\x01")
    with pytest.raises(ValueError, match="buffer"):
        build_command(Opcode.SET_PARAM, 0, bytes(0x400))


def test_tags_wrap_at_16_bits():
    assert build_command(Opcode.GET_PARAM, 0x1_0005, words(1))[6:8] == b"\x05\x00"


from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@given(st.binary(max_size=600), st.integers(0, 0xFFFF), st.sampled_from(list(Opcode)))
def test_any_bytes_either_parse_as_this_commands_reply_or_raise_protocol_error(data, tag, opcode):
    try:
        payload = parse_reply(data, opcode, tag)
    except ProtocolError:
        return
    assert data[:2] == b"RB"
    assert int.from_bytes(data[4:6], "little") == opcode and int.from_bytes(data[6:8], "little") == tag
    assert payload == data[8:] and len(payload) == 2 * int.from_bytes(data[2:4], "little")
    assert payload[:2] in (b"", b"\x00", b"\x00\x00")
