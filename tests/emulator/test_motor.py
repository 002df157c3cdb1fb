"""The 1414 motor device (reference §6.1-6.2): tilt servo, limits, status, LED, accelerometer."""

from __future__ import annotations

import math
import struct
import time

import pytest
import usb.core
from conftest import PID_MOTOR


@pytest.fixture
def motor(emu):
    return usb.core.find(idVendor=0x045E, idProduct=PID_MOTOR, backend=emu.backend)


def state(motor):
    raw = bytes(motor.ctrl_transfer(0xC0, 0x32, 0, 0, 10))
    assert len(raw) == 10
    _, x, y, z, half, status = struct.unpack(">HhhhbB", raw)
    return x, y, z, half / 2.0, status


def tilt(motor, degrees):
    motor.ctrl_transfer(0x40, 0x31, round(degrees * 2) & 0xFFFF, 0, b"")


def wait_status(motor, status, timeout=4.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = state(motor)
        if s[4] == status:
            return s
        time.sleep(0.02)
    raise AssertionError(f"status {status} not reached: {state(motor)}")


def test_level_at_power_on(motor, emu):
    x, y, z, angle, status = state(motor)
    assert (angle, status) == (0.0, 0)
    assert abs(x) < 10 and abs(y - 819) < 10 and abs(z) < 10
    assert emu.tilt_state().led == "blink_green"


def test_servo_moves_at_finite_speed(motor, emu):
    t0 = time.monotonic()
    tilt(motor, 15)
    mid = state(motor)
    assert mid[4] == 4 and 0 <= mid[3] < 15  # moving, not there yet
    end = wait_status(motor, 0)
    elapsed = time.monotonic() - t0
    assert 0.4 < elapsed < 2.0  # 15° at 25 °/s = 0.6 s
    x, y, z, angle, _ = end
    assert angle == 15.0
    assert abs(y - 819 * math.cos(math.radians(15))) < 10 and abs(z - 819 * math.sin(math.radians(15))) < 10
    truth = emu.tilt_state()
    assert (truth.angle_deg, truth.target_deg, truth.status) == (15.0, 15.0, "stopped")


def test_limits(motor, emu):
    tilt(motor, -31)
    assert emu.tilt_state().target_deg == -27
    _, _, z, angle, _ = wait_status(motor, 1)  # at limit
    assert angle == -27.0 and z < 0
    tilt(motor, 0.5)
    assert wait_status(motor, 0)[3] == 0.5  # half-degree resolution of the state byte


def test_accelerometer_noise_is_small_and_seeded(make_emu):
    readings = []
    for _ in range(2):
        emu = make_emu(seed=4)
        m = usb.core.find(idProduct=PID_MOTOR, backend=emu.backend)
        readings.append([state(m)[:3] for _ in range(20)])
    assert readings[0] == readings[1]
    ys = [r[1] for r in readings[0]]
    assert len(set(ys)) > 1 and max(ys) - min(ys) < 15


def test_led_codes(motor, emu):
    for code, name in [(0, "off"), (1, "green"), (2, "red"), (3, "yellow"), (4, "blink_green"),
                       (6, "blink_red_yellow")]:
        motor.ctrl_transfer(0x40, 0x06, code, 0, b"")
        assert emu.tilt_state().led == name
    with pytest.raises(usb.core.USBError) as err:
        motor.ctrl_transfer(0x40, 0x06, 9, 0, b"")
    assert err.value.backend_error_code == -9


def test_other_requests(motor):
    assert bytes(motor.ctrl_transfer(0xC0, 0x10, 0, 0, 1)) == b"\x22"
    with pytest.raises(usb.core.USBError):
        motor.ctrl_transfer(0xC0, 0x77, 0, 0, 4)
