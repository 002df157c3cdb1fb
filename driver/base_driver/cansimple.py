"""ODrive "CAN Simple" (firmware 0.5.x; the subset used here keeps its ids and layout in 0.6): frame ids,
command and state tables, and the payloads. Pure code: no bus, no threads.

Facts from ``reference/laser-and-base.md`` §3.1 (ODrive's ``can-protocol.rst``, ``can_simple.cpp``):

* standard 11-bit ids: ``id = node_id << 5 | cmd_id`` (node 0..63, command 0..31), each axis its own node;
* every multi-byte field little-endian; floats are IEEE-754 single precision in turns and turns/s (at
  the motor);
* heartbeat (0x001, every 100 ms by default): u32 axis error, u8 axis state, then (0.5.x) motor-error,
  encoder-error and controller-error flags; encoder estimates (0x009, every 10 ms): f32 position
  [turns], f32 velocity [turns/s];
* every command to an axis feeds its watchdog.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

import can

from .errors import ProtocolError

__all__ = [
    "AxisErrorCode",
    "AxisState",
    "Cmd",
    "ControlMode",
    "EncoderEstimates",
    "Heartbeat",
    "InputMode",
    "arbitration_id",
    "clear_errors",
    "error_names",
    "estop",
    "parse_encoder_estimates",
    "parse_heartbeat",
    "set_axis_state",
    "set_controller_mode",
    "set_input_vel",
    "split_id",
]

MAX_NODE = 63


class Cmd(IntEnum):
    """CAN Simple command ids (the low 5 bits of the arbitration id)."""

    HEARTBEAT = 0x001
    ESTOP = 0x002
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_VEL = 0x00D
    SET_LIMITS = 0x00F
    REBOOT = 0x016
    GET_BUS_VOLTAGE_CURRENT = 0x017
    CLEAR_ERRORS = 0x018


class AxisState(IntEnum):
    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11


class ControlMode(IntEnum):
    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6


class AxisErrorCode(IntFlag):
    """Axis error bits of firmware 0.5.x (0.6 renumbers them)."""

    INVALID_STATE = 0x1
    MOTOR_FAILED = 0x40
    ENCODER_FAILED = 0x100
    CONTROLLER_FAILED = 0x200
    WATCHDOG_TIMER_EXPIRED = 0x800
    ESTOP_REQUESTED = 0x4000


def error_names(code: int) -> tuple[str, ...]:
    """The names of the bits set in an axis error word (unknown bits as hex)."""
    names = [flag.name or "" for flag in AxisErrorCode if code & flag]
    rest = code & ~sum(AxisErrorCode)
    if rest:
        names.append(f"0x{rest:X}")
    return tuple(names)


def arbitration_id(node_id: int, cmd: int) -> int:
    """``node_id << 5 | cmd`` (11-bit standard id)."""
    if not 0 <= node_id <= MAX_NODE:
        raise ValueError(f"CAN Simple node ids are 0..{MAX_NODE}, got {node_id}")
    if not 0 <= cmd <= 0x1F:
        raise ValueError(f"CAN Simple command ids are 0..31, got {cmd}")
    return node_id << 5 | cmd


def split_id(arbitration: int) -> tuple[int, int]:
    """(node_id, cmd) of a standard id."""
    return arbitration >> 5 & MAX_NODE, arbitration & 0x1F


def _msg(node_id: int, cmd: int, data: bytes = b"") -> can.Message:
    # is_extended_id must be given: python-can's default is an extended (29-bit) id.
    return can.Message(arbitration_id=arbitration_id(node_id, cmd), data=data, is_extended_id=False)


def set_input_vel(node_id: int, vel_turns_s: float, torque_ff_nm: float = 0.0) -> can.Message:
    """Set_Input_Vel: f32 velocity [turns/s], f32 torque feed-forward [Nm]."""
    if not (math.isfinite(vel_turns_s) and math.isfinite(torque_ff_nm)):
        raise ValueError(f"velocity and torque must be finite, got {vel_turns_s!r}, {torque_ff_nm!r}")
    return _msg(node_id, Cmd.SET_INPUT_VEL, struct.pack("<ff", vel_turns_s, torque_ff_nm))


def set_axis_state(node_id: int, state: int) -> can.Message:
    """Set_Axis_State: u32 requested state (1 IDLE, 8 CLOSED_LOOP_CONTROL), padded to 8 bytes."""
    return _msg(node_id, Cmd.SET_AXIS_STATE, struct.pack("<I4x", state))


def set_controller_mode(node_id: int, control_mode: int, input_mode: int) -> can.Message:
    """Set_Controller_Mode: u32 control mode, u32 input mode."""
    return _msg(node_id, Cmd.SET_CONTROLLER_MODE, struct.pack("<II", control_mode, input_mode))


def estop(node_id: int) -> can.Message:
    """Estop: no payload; the axis sets ESTOP_REQUESTED and goes idle."""
    return _msg(node_id, Cmd.ESTOP)


def clear_errors(node_id: int) -> can.Message:
    """Clear_Errors: no payload."""
    return _msg(node_id, Cmd.CLEAR_ERRORS)


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A heartbeat: the axis error word and state, and (0.5.x) the sub-component error flags."""

    axis_error: int
    axis_state: int
    motor_error: bool = False
    encoder_error: bool = False
    controller_error: bool = False
    trajectory_done: bool = False


@dataclass(frozen=True, slots=True)
class EncoderEstimates:
    """Position [turns] and velocity [turns/s] estimates of an axis's encoder (at the motor)."""

    pos_turns: float
    vel_turns_s: float


def parse_heartbeat(data: bytes | bytearray) -> Heartbeat:
    """A heartbeat payload: 8 bytes (0.5.x); 5 (error and state only) is accepted too.

    Raises:
        ProtocolError: fewer than 5 or more than 8 bytes.
    """
    n = len(data)
    if not 5 <= n <= 8:
        raise ProtocolError(f"a heartbeat has 5..8 bytes, got {n}")
    error, state = struct.unpack_from("<IB", data)
    flags = bytes(data[5:8]).ljust(3, b"\0")
    return Heartbeat(error, state, bool(flags[0]), bool(flags[1]), bool(flags[2] & 0x01), bool(flags[2] & 0x80))


def parse_encoder_estimates(data: bytes | bytearray) -> EncoderEstimates:
    """An encoder-estimates payload (exactly 8 bytes: two f32).

    Raises:
        ProtocolError: not 8 bytes, or a value that is not finite.
    """
    if len(data) != 8:
        raise ProtocolError(f"encoder estimates have 8 bytes, got {len(data)}")
    pos, vel = struct.unpack("<ff", bytes(data))
    if not (math.isfinite(pos) and math.isfinite(vel)):
        raise ProtocolError(f"encoder estimates are not finite: {pos!r}, {vel!r}")
    return EncoderEstimates(pos, vel)
