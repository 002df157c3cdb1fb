"""CAN Simple frames and kinematics (pure); the emulator's own id table agrees with the reference."""

from __future__ import annotations

import math
import struct

import pytest
from base_driver import DiffDrive, ProtocolError
from base_driver import cansimple as cs
from base_driver.emulator import emulator as emu_module
from base_driver.kinematics import OdometryIntegrator, integrate_arc


def test_ids_and_frames_as_the_reference_gives_them():
    assert cs.arbitration_id(1, 0x0C) == 0x2C
    assert cs.split_id(0x2C) == (1, 0x0C)
    msg = cs.set_input_vel(1, 2.5, 0.25)
    assert msg.arbitration_id == 0x2D and not msg.is_extended_id and bytes(msg.data) == struct.pack("<ff", 2.5, 0.25)
    msg = cs.set_axis_state(0, cs.AxisState.CLOSED_LOOP_CONTROL)
    assert msg.arbitration_id == 0x07 and bytes(msg.data) == bytes([8, 0, 0, 0, 0, 0, 0, 0])
    msg = cs.set_controller_mode(3, cs.ControlMode.VELOCITY_CONTROL, cs.InputMode.VEL_RAMP)
    assert msg.arbitration_id == 3 << 5 | 0x0B and bytes(msg.data) == struct.pack("<II", 2, 2)
    assert cs.estop(2).arbitration_id == 0x42 and len(cs.estop(2).data) == 0
    assert cs.clear_errors(0).arbitration_id == 0x18
    for bad in (lambda: cs.arbitration_id(64, 1), lambda: cs.arbitration_id(0, 32), lambda: cs.set_input_vel(0, math.nan)):
        with pytest.raises(ValueError):
            bad()


def test_the_emulator_uses_the_same_ids_from_its_own_table():
    assert (emu_module.HEARTBEAT, emu_module.ESTOP, emu_module.SET_AXIS_STATE, emu_module.ENCODER_ESTIMATES,
            emu_module.SET_CONTROLLER_MODE, emu_module.SET_INPUT_VEL, emu_module.CLEAR_ERRORS) == \
        (0x01, 0x02, 0x07, 0x09, 0x0B, 0x0D, 0x18)
    assert (emu_module.ERR_WATCHDOG, emu_module.ERR_ESTOP) == (0x800, 0x4000)


def test_heartbeat_and_encoder_payloads():
    hb = cs.parse_heartbeat(struct.pack("<IBBBB", 0x4000, 1, 0, 1, 0x81))
    assert (hb.axis_error, hb.axis_state, hb.motor_error, hb.encoder_error, hb.controller_error,
            hb.trajectory_done) == (0x4000, 1, False, True, True, True)
    assert cs.parse_heartbeat(struct.pack("<IB", 0, 8)).axis_state == 8        # 5-byte heartbeats
    enc = cs.parse_encoder_estimates(struct.pack("<ff", 12.5, -1.25))
    assert (enc.pos_turns, enc.vel_turns_s) == (12.5, -1.25)
    for bad in (b"", b"\0" * 4, b"\0" * 9):
        with pytest.raises(ProtocolError):
            cs.parse_heartbeat(bad)
    for bad in (b"\0" * 7, struct.pack("<ff", math.inf, 0)):
        with pytest.raises(ProtocolError):
            cs.parse_encoder_estimates(bad)
    assert cs.error_names(0x4801) == ("INVALID_STATE", "WATCHDOG_TIMER_EXPIRED", "ESTOP_REQUESTED")
    assert cs.error_names(0x10000) == ("0x10000",)


def test_kinematics_round_trip():
    d = DiffDrive(0.05, 0.30)
    left, right = d.wheel_speeds(0.5, 1.0)
    assert (left, right) == pytest.approx((0.35, 0.65))
    assert d.body_velocity(left, right) == pytest.approx((0.5, 1.0))
    turns = d.motor_turns_s(left, right)
    assert turns[0] > 0 > turns[1]                       # the right motor is mirrored
    assert d.wheel_mps(*turns) == pytest.approx((left, right))
    assert turns[0] == pytest.approx(0.35 / (2 * math.pi * 0.05))
    with pytest.raises(ValueError):
        DiffDrive(0.0, 0.3)
    with pytest.raises(ValueError):
        DiffDrive(0.05, 0.3, directions=(1, 2))


def test_arcs_are_exact():
    x, y, yaw = 0.0, 0.0, 0.0
    for _ in range(4):        # a quarter circle of radius 1 in four pieces
        x, y, yaw = integrate_arc(x, y, yaw, math.pi / 8, math.pi / 8)
    assert (x, y, yaw) == pytest.approx((1.0, 1.0, math.pi / 2))


def test_odometry_pairs_the_two_axes_and_survives_lost_frames():
    d = DiffDrive(0.05, 0.30)
    odo = OdometryIntegrator(d)
    per_turn = 2 * math.pi * 0.05
    odo.update(0, 0.0)
    odo.update(1, 0.0)
    for k in range(1, 101):                 # straight 1 m in 100 steps; every 7th right frame lost
        odo.update(0, k / 100 / per_turn)
        if k % 7:
            odo.update(1, -k / 100 / per_turn)
    odo.update(1, -1.0 / per_turn)
    assert (odo.x, odo.y, odo.yaw) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert odo.distance == pytest.approx(1.0)
