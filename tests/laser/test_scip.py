"""SCIP 2.0 encodings, check characters and replies against the reference's worked examples, on both
sides: the driver's decoder (laser_driver.scip, .scan) and the emulator's encoder (emulator.encoding)."""

from __future__ import annotations

import numpy as np
import pytest
from laser_driver import ChecksumError, ProtocolError
from laser_driver.emulator import encoding as emu_enc
from laser_driver.scan import ScanLayout, decode_scan, layout_for
from laser_driver.scip import (
    build_command,
    check_char,
    decode,
    decode_values,
    encode,
    parse_lines,
    parse_params,
    parse_status,
    parse_version,
    scan_command,
    split_reply,
    status_text,
)

# reference §1.5: value -> characters
VECTORS_3 = [(5432, b"1Dh"), (1234, b"0CB"), (20, b"00D"), (4095, b"0oo"), (5600, b"1GP"), (60000, b">YP"),
             (262143, b"ooo"), (0, b"000")]
VECTORS_2 = [(1234, b"CB"), (4095, b"oo"), (0, b"00")]
VECTORS_4 = [(16_000_000, b"m2@0"), (123456, b"0N90")]
# reference §1.4: content -> check character
CHECKS = [(b"00", "P"), (b"99", "b"), (b"02", "R"), (b"10", "Q"), (b"0E", "e"), (b"PROT:SCIP 2.0", "N"),
          (b"1Dh", "M")]
# reference §1.3: real PP/VV lines (the check character covers KEY:value, without the ';')
REAL_LINES = [b"MODL:URG-04LX-UG01(Simple-URG)(Hokuyo Automatic Co.,Ltd.);N", b"DMIN:20;4", b"DMAX:5600;_",
              b"ARES:1024;\\", b"AMIN:44;7", b"AMAX:725;o", b"AFRT:384;6", b"SCAN:600;e",
              b"VEND:Hokuyo Automatic Co.,Ltd.;[", b"PROD:SOKUIKI Sensor URG-04LX-UG01(Simple-URG);[",
              b"FIRM:3.4.03(17/Dec./2012);T", b"PROT:SCIP 2.0;N", b"SERI:H1510998;V"]
UTM_LINES = [b"MODL:UTM-30LX-EW;I", b"DMIN:23;7", b"DMAX:60000;J", b"ARES:1440;^", b"AMIN:0;?", b"AMAX:1080;Z",
             b"AFRT:540;0", b"SCAN:2400;U"]
# reference §1.3: II lines from the Hokuyo wiki's example
II_LINES = [b"LASR:OFF;7", b"MESM:IDLE;:", b"STAT:Sensor works well.;8"]


@pytest.mark.parametrize(("value", "chars"), VECTORS_3 + VECTORS_2 + VECTORS_4)
def test_encodings_both_sides(value, chars):
    assert encode(value, len(chars)) == chars
    assert decode(chars) == value
    assert emu_enc.chars(value, len(chars)) == chars


@pytest.mark.parametrize(("content", "check"), CHECKS)
def test_check_characters_both_sides(content, check):
    assert chr(check_char(content)) == check
    assert chr(emu_enc.check(content)) == check


def test_the_data_line_example_straddles_a_value():
    payload = emu_enc.value_chars(np.array([1000] * 21 + [1001]), 3)
    assert payload[:63] == b"0?X" * 21 and len(payload) == 66
    lines = emu_enc.data_lines(payload)
    assert lines[0] == payload[:64] + b"3\n"       # the block's sum is 0x1083 -> '3'
    assert chr(check_char(payload[:64])) == "3"
    assert len(lines) == 2 and lines[1] == payload[64:] + bytes([check_char(payload[64:])]) + b"\n"


def test_real_parameter_lines_check_and_parse():
    params = parse_params(tuple(REAL_LINES[:8]))
    assert (params.dmin_mm, params.dmax_mm, params.ares, params.amin, params.amax, params.afrt, params.scan_rpm) == \
        (20, 5600, 1024, 44, 725, 384, 600)
    assert params.model.startswith("URG-04LX-UG01") and params.scan_period_s == pytest.approx(0.1)
    # UG01: steps 44..725, -119.5 .. +119.9 degrees, 0.3516 degrees a step
    assert np.degrees(params.angle_rad(44)) == pytest.approx(-119.53, abs=0.01)
    assert np.degrees(params.angle_rad(725)) == pytest.approx(119.88, abs=0.01)
    version = parse_version(tuple(REAL_LINES[8:]))
    assert version.serial == "H1510998" and version.protocol == "SCIP 2.0" and version.vendor.startswith("Hokuyo")
    utm = parse_params(tuple(UTM_LINES))
    assert (utm.amin, utm.amax, utm.afrt, utm.ares, utm.scan_rpm) == (0, 1080, 540, 1440, 2400)


def test_parameter_checks_are_lenient_about_the_semicolon_but_not_about_damage():
    assert parse_lines((b"DMIN:20;" + bytes([check_char(b"DMIN:20;")]),), strict=True) == {"DMIN": "20"}
    with pytest.raises(ChecksumError):
        parse_params((b"DMIN:20;5", *REAL_LINES[1:8]))
    # VV is lenient (a classic URG-04LX sends a SERI line with a wrong sum and an extra line)
    version = parse_version((*REAL_LINES[8:12], b"SERI:H1510998;W", b"garbage"))
    assert version.serial == "H1510998"
    with pytest.raises(ProtocolError):
        parse_params(tuple(REAL_LINES[:7]))         # SCAN missing


def test_the_reference_ii_example_parses():
    status = parse_status(tuple(II_LINES))
    assert status.laser_on is False and status.measuring_mode == "IDLE" and status.status == "Sensor works well."
    assert status.time_ms is None                   # no TIME line in the example
    for line in II_LINES:                           # each check character is right (strict parsing)
        parse_lines((line,), strict=True)


def test_the_emulator_answers_vv_pp_ii_with_the_reference_lines():
    """The other side of the golden vectors: the emulator's replies carry the real units' lines."""
    from laser_driver.emulator.models import MODELS
    from laser_driver.emulator.sensor import Faults, SensorCore
    from laser_driver.emulator.world import load_laser_scene

    scene = load_laser_scene("laser_room", 1)
    core = SensorCore(MODELS["URG-04LX-UG01"], scene, 1, "H1510998", 0, Faults())
    pp = split_reply(core.handle("PP", 0, scene.robot)[0])
    vv = split_reply(core.handle("VV", 0, scene.robot)[0])
    ii = split_reply(core.handle("II", 0, scene.robot)[0])
    assert (pp.status, vv.status, ii.status) == ("00", "00", "00")
    assert list(pp.lines) == REAL_LINES[:8] and list(vv.lines) == REAL_LINES[8:]
    assert all(line in ii.lines for line in II_LINES)
    assert parse_status(ii.lines).time_ms == 0      # the timer started at 0 for this core
    utm = SensorCore(MODELS["UTM-30LX"], scene, 1, "H0000001", 0, Faults())
    utm_pp = split_reply(utm.handle("PP", 0, scene.robot)[0]).lines
    assert list(utm_pp[1:]) == UTM_LINES[1:]       # MODL differs: "UTM-30LX", not the -EW model


def test_the_timer_unwrapper_counts_through_the_24_bit_wrap():
    from laser_driver.laser import TimerUnwrapper
    from laser_driver.scip import TIMER_MASK

    clock = TimerUnwrapper()
    raw = [TIMER_MASK - 150, TIMER_MASK - 50, 49, 149]           # 100 ms apart, wrapping after the second
    assert [clock(r) for r in raw] == [TIMER_MASK - 150, TIMER_MASK - 50, TIMER_MASK + 50, TIMER_MASK + 150]
    assert clock(100) == TIMER_MASK + 101                         # a small step back is a step back
    clock.rebase()                                                # RS: the sensor's timer restarts at 0
    assert clock(30) == TIMER_MASK + 131


def test_status_lines_of_the_ii_reply():
    lines = tuple(c + b";" + bytes([check_char(c)]) for c in (b"LASR:OFF", b"MESM:IDLE", b"TIME:00A1B2",
                                                               b"STAT:Sensor works well."))
    status = parse_status(lines)
    assert status.laser_on is False and status.measuring_mode == "IDLE" and status.time_ms == 0xA1B2
    assert status.status == "Sensor works well."


def test_split_reply_verifies_the_status_line():
    reply = split_reply(b"VV\n00P\nPROT:SCIP 2.0;N\n\n")
    assert (reply.echo, reply.status, reply.lines) == ("VV", "00", (b"PROT:SCIP 2.0;N",))
    with pytest.raises(ChecksumError):
        split_reply(b"VV\n00Q\n\n")
    with pytest.raises(ProtocolError):
        split_reply(b"VV\n00P\n")
    assert split_reply(b"QT\nE\n\n").status == "E"     # SCIP 1.1 answers with one character


def test_commands_and_their_parameters():
    assert scan_command(44, 725, 1) == "MD0044072501000"
    assert scan_command(0, 1080, 1) == "MD0000108001000"
    assert scan_command(44, 725, 3, chars=2, interval=2, count=5) == "MS0044072503205"
    assert scan_command(44, 725, 1, stream=False) == "GD0044072501"
    assert build_command("VV", "ab.1") == b"VV;ab.1\n"
    for bad in [lambda: build_command("VV", "x" * 17), lambda: build_command("VV", "a;b"),
                lambda: scan_command(10, 5), lambda: scan_command(0, 10, 100), lambda: scan_command(0, 10, interval=10)]:
        with pytest.raises(ValueError):
            bad()
    assert "end step" in status_text("MD0044072501000", "04")
    assert status_text("BM", "01") == "laser malfunction" and "hardware" in status_text("MD", "55")


def test_vectorized_decode_equals_the_scalar_one():
    rng = np.random.default_rng(7)
    for width in (2, 3):
        values = rng.integers(0, 1 << (6 * width), 1000)
        payload = emu_enc.value_chars(values, width)
        decoded = decode_values(np.frombuffer(payload, np.uint8), width)
        assert decoded.tolist() == values.tolist()
        assert [decode(payload[i : i + width]) for i in range(0, 60, width)] == values[: 60 // width].tolist()
    with pytest.raises(ProtocolError):
        decode_values(np.frombuffer(b"0?p", np.uint8), 3)       # 'p' (0x70) is out of range
    with pytest.raises(ProtocolError):
        decode_values(np.frombuffer(b"/00", np.uint8), 3)       # '/' (0x2F) too
    with pytest.raises(ProtocolError):
        decode_values(np.frombuffer(b"0000", np.uint8), 3)


def _message(values, width=3, ts=123456):
    lines = [emu_enc.line(b"99"), emu_enc.line(emu_enc.chars(ts, 4)),
             *emu_enc.data_lines(emu_enc.value_chars(np.asarray(values), width))]
    return lines


def test_scan_layouts_have_the_reference_sizes():
    ug01 = layout_for(682, 3)
    assert 16 + 4 + ug01.length == 2137          # echo + status + body: a full UG01 scan
    utm = layout_for(1081, 3)
    assert 16 + 4 + utm.length == 3372
    with pytest.raises(ValueError):
        ScanLayout(0, 3)


def test_decode_scan_checks_every_line_before_decoding():
    values = np.arange(682) * 7 % 5600
    lines = _message(values)
    body = b"".join(lines[1:]) + b"\n"
    ts, decoded = decode_scan(body, layout_for(682, 3))
    assert ts == 123456 and decoded.tolist() == values.tolist()
    # one damaged character in a data line: a checksum error naming one bad line
    bad = bytearray(body)
    bad[100] = bad[100] + 1 if bad[100] < 0x6F else 0x30
    with pytest.raises(ChecksumError) as info:
        decode_scan(bytes(bad), layout_for(682, 3))
    assert info.value.bad_lines == 1
    # a lost line: a protocol error (wrong length); the damaged lines are still counted
    damaged = [lines[1], lines[2][:5] + b"0" + lines[2][6:], *lines[4:]]
    with pytest.raises(ProtocolError) as info:
        decode_scan(b"".join(damaged) + b"\n", layout_for(682, 3))
    assert not isinstance(info.value, ChecksumError) and info.value.bad_lines == 1
