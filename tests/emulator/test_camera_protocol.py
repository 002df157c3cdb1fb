"""The camera's GM/RB command protocol (reference §2), registers, calibration replies, NACKs, faults."""

from __future__ import annotations

import struct
import time

import pytest
from conftest import cmd, command, open_camera, poll, send

NACK_UNKNOWN_ERROR, NACK_INVALID_COMMAND, NACK_BAD_PACKET_SIZE, NACK_BAD_PARAMS, NACK_BAD_COMMAND_SIZE = 1, 2, 4, 5, 12


@pytest.fixture
def cam(emu):
    return open_camera(emu)


def test_worked_example(cam, emu):
    raw = bytes.fromhex("47 4D 02 00 03 00 07 00 06 00 02 00")
    assert send(cam, raw) == bytes.fromhex("52 42 01 00 03 00 07 00 00 00")
    assert emu.registers[0x06] == 2
    assert emu.command_log[-1] == (0x03, 0x0007, bytes.fromhex("06 00 02 00"))


def test_reply_is_not_ready_for_one_or_two_polls(cam):
    for tag in range(20):
        cam.ctrl_transfer(0x40, 0, 0, 0, command(0x02, struct.pack("<H", 0x12), tag))
        empties = 0
        while True:
            reply = bytes(cam.ctrl_transfer(0xC0, 0, 0, 0, 512))
            if reply:
                break
            empties += 1
            assert empties <= 2
        assert 1 <= empties <= 2 and len(reply) == 12


def test_read_register(cam):
    cmd(cam, 0x03, [0x12, 2], 1)
    assert cmd(cam, 0x02, [0x12], 2) == struct.pack("<HH", 0, 2)
    assert cmd(cam, 0x02, [0x06], 3) == struct.pack("<HH", 0, 0)


@pytest.mark.parametrize("model,size", [("1414", 322), ("1473", 334), ("k4w", 334)])
def test_opcode_reply_sizes(make_emu, model, size):
    emu = make_emu(model=model, seed=5)
    cam = open_camera(emu)
    cal = emu.calibration
    fixed = cmd(cam, 0x04, [0, 0, 0, 0, 0], 1)
    assert len(fixed) == size and fixed[:2] == b"\0\0"
    floats = struct.unpack_from("<4f", fixed, 94)
    zp = cal["zero_plane"]
    assert floats == (zp["dcmos_emitter_dist"], zp["dcmos_rcmos_dist"], zp["reference_distance"],
                      zp["reference_pixel_size"])
    assert 7.4 < floats[0] < 7.6 and 119 < floats[2] < 121 and 0.104 < floats[3] < 0.106
    # Garbage resolution/fps words in the first padding request are accepted (libfreenect sends them).
    pad = cmd(cam, 0x16, [0x41, 0, 0xBEEF, 0x1234, 0], 2)
    assert len(pad) == 8
    assert struct.unpack_from("<3H", pad, 2) == tuple(cal["pad_info"][k] for k in
                                                     ("start_lines", "end_lines", "cropping_lines"))
    reg = cmd(cam, 0x16, [0x40, 0, 1, 30, 0], 3)
    assert len(reg) == 118
    words = struct.unpack_from("<29i", reg, 2)
    assert words[1] == cal["registration"]["ax"] and words[28] == cal["registration"]["dydydy_start"]
    shift = cmd(cam, 0x16, [0x00, 0, 1, 30, 0], 4)
    assert len(shift) == 4 and struct.unpack_from("<H", shift, 2)[0] == cal["const_shift"]
    assert cal["fixed_params_size"] == size


def test_cmos_registers(cam):
    reply = cmd(cam, 0x95, [1, 0x0106 | 0x8000, 0x1234], 1)
    assert len(reply) == 6 and reply[:2] == b"\0\0"
    reply = cmd(cam, 0x95, [1, 0x0106, 0], 2)
    assert len(reply) == 6 and struct.unpack_from("<H", reply, 4)[0] == 0x1234


def status_of(reply: bytes) -> int:
    return struct.unpack_from("<H", reply, 8)[0]


@pytest.mark.parametrize("raw,status", [
    (command(0x42, b"", 1), NACK_INVALID_COMMAND),                       # unknown opcode
    (b"XY" + command(0x03, struct.pack("<HH", 6, 2), 1)[2:], NACK_UNKNOWN_ERROR),   # bad magic
    (command(0x03, struct.pack("<HH", 6, 2), 1)[:-2], NACK_BAD_PACKET_SIZE),      # len field too big
    (command(0x03, struct.pack("<H", 6), 1), NACK_BAD_COMMAND_SIZE),               # SET_PARAM needs 2 words
    (command(0x04, b"\0" * 4, 1), NACK_BAD_COMMAND_SIZE),
    (command(0x03, struct.pack("<HH", 0x06, 7), 1), NACK_BAD_PARAMS),              # bad value
    (command(0x03, struct.pack("<HH", 0x7777, 0), 1), NACK_BAD_PARAMS),            # unknown register
    (command(0x02, struct.pack("<H", 0x7777), 1), NACK_BAD_PARAMS),
    (command(0x16, struct.pack("<5H", 0x33, 0, 1, 30, 0), 1), NACK_BAD_PARAMS),    # unknown param id
    (command(0x95, struct.pack("<3H", 2, 0x0106, 0), 1), NACK_BAD_PARAMS),
])
def test_nacks(cam, emu, raw, status):
    reply = send(cam, raw)
    assert reply[:2] == b"RB" and len(reply) == 10
    assert struct.unpack_from("<H", reply, 2)[0] == 1
    assert struct.unpack_from("<HH", reply, 4) == struct.unpack_from("<HH", raw.ljust(8, b"\0"), 4)
    assert status_of(reply) == status
    assert emu.registers[0x06] == 0  # nothing was executed


def test_runt_command(cam):
    reply = send(cam, b"GM\x00")
    assert reply[:2] == b"RB" and status_of(reply) == NACK_BAD_PACKET_SIZE


def test_stream_registers_need_format(cam, emu):
    cmd(cam, 0x03, [0x06, 2], 1)  # depth on without a format: nothing starts
    time.sleep(0.05)
    assert emu.stats("depth")["frames_sent"] == 0
    assert emu.registers[0x06] == 2


# -- injected faults on the next command's reply -----------------------------------------------------

def raw_reply(cam, raw: bytes, timeout: float = 2.0) -> bytes:
    cam.ctrl_transfer(0x40, 0, 0, 0, raw)
    return poll(cam, timeout)


def test_fault_drop_then_next_command_fine(cam, emu):
    emu.inject_command_fault("drop")
    cam.ctrl_transfer(0x40, 0, 0, 0, command(0x03, struct.pack("<HH", 0x12, 3), 1))
    with pytest.raises(TimeoutError):
        poll(cam, 0.2)
    assert emu.registers[0x12] == 3  # executed; only the reply was lost
    assert cmd(cam, 0x02, [0x12], 2) == struct.pack("<HH", 0, 3)


def test_fault_late_stays_queued_ahead(cam, emu):
    emu.inject_command_fault("late")
    t0 = time.monotonic()
    cam.ctrl_transfer(0x40, 0, 0, 0, command(0x02, struct.pack("<H", 0x06), 10))
    with pytest.raises(TimeoutError):
        poll(cam, 0.5)
    cam.ctrl_transfer(0x40, 0, 0, 0, command(0x02, struct.pack("<H", 0x06), 11))
    first = poll(cam, 3.0)
    assert time.monotonic() - t0 >= 1.4
    assert struct.unpack_from("<H", first, 6)[0] == 10  # the late reply comes first
    second = poll(cam, 1.0)
    assert struct.unpack_from("<H", second, 6)[0] == 11


@pytest.mark.parametrize("kind", ["bad_magic", "wrong_tag", "wrong_cmd", "bad_length", "short", "nack"])
def test_reply_faults(cam, emu, kind):
    emu.inject_command_fault(kind)
    reply = raw_reply(cam, command(0x02, struct.pack("<H", 0x12), 0x55))
    magic, length, op, tag = struct.unpack_from("<2sHHH", reply)
    good = (b"RB", 2, 0x02, 0x55)
    if kind == "bad_magic":
        assert magic != b"RB" and (length, op, tag) == good[1:]
    elif kind == "wrong_tag":
        assert tag != 0x55 and (magic, length, op) == good[:3]
    elif kind == "wrong_cmd":
        assert op != 0x02 and (magic, length, tag) == (b"RB", 2, 0x55)
    elif kind == "bad_length":
        assert length * 2 != len(reply) - 8 and (magic, op, tag) == (b"RB", 0x02, 0x55)
    elif kind == "short":
        assert len(reply) - 8 < 4 and length * 2 == len(reply) - 8
    elif kind == "nack":
        assert status_of(reply) != 0 and len(reply) == 10
    # The fault applies to one command only.
    assert cmd(cam, 0x02, [0x12], 0x56)[:2] == b"\0\0"


def test_fault_nack_does_not_execute(cam, emu):
    emu.inject_command_fault("nack")
    reply = raw_reply(cam, command(0x03, struct.pack("<HH", 0x12, 3), 1))
    assert status_of(reply) != 0
    assert emu.registers[0x12] == 0


def test_fault_len512(cam, emu):
    emu.inject_command_fault("len512")
    cam.ctrl_transfer(0x40, 0, 0, 0, command(0x02, struct.pack("<H", 0x12), 3))
    first = bytes(cam.ctrl_transfer(0xC0, 0, 0, 0, 512))
    assert len(first) == 512
    second = bytes(cam.ctrl_transfer(0xC0, 0, 0, 0, 512))
    assert second[:2] == b"RB" and len(second) == 12


def test_fault_count_and_validation(cam, emu):
    emu.inject_command_fault("wrong_tag", count=2)
    for tag in (1, 2):
        assert struct.unpack_from("<H", raw_reply(cam, command(0x02, struct.pack("<H", 6), tag)), 6)[0] != tag
    assert struct.unpack_from("<H", raw_reply(cam, command(0x02, struct.pack("<H", 6), 3)), 6)[0] == 3
    with pytest.raises(ValueError, match="unknown command fault"):
        emu.inject_command_fault("gremlins")
    with pytest.raises(ValueError):
        emu.inject_command_fault("drop", count=0)


def test_never_exactly_512(cam):
    for tag, op_words in enumerate([(0x04, [0] * 5), (0x16, [0x40, 0, 1, 30, 0]), (0x02, [6])]):
        op, words = op_words
        reply = send(cam, command(op, struct.pack(f"<{len(words)}H", *words), tag))
        assert 8 <= len(reply) < 512


def test_unknown_vendor_request_stalls(cam):
    import usb.core

    with pytest.raises(usb.core.USBError) as err:
        cam.ctrl_transfer(0x40, 0x05, 0, 0, b"")
    assert err.value.backend_error_code == -9
