"""Tilt motor, LED and accelerometer.

Model 1414 has a motor device (0x02B0) driven by vendor control transfers; models 1473 and Kinect for
Windows have none, and reach the same functions through bulk commands to the audio device once its
firmware runs (``reference/kinect-v1-usb.md`` §6). Both sit behind :class:`Motor`.
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass
from typing import Literal

from .errors import ProtocolError
from .usb import UsbDevice

__all__ = ["LED_COLORS", "TILT_RANGE_DEG", "AudioMotor", "Motor", "MotorDevice1414", "TiltState", "check_tilt"]

#: the Kinect SDK's range; libfreenect allows ±31 but the motor stalls near the mechanical stops
TILT_RANGE_DEG = 27.0
GRAVITY = 9.80665
COUNTS_PER_G = 819  # Kionix KXSD9 (libfreenect's FREENECT_COUNTS_PER_G)

LED_COLORS = ("off", "green", "red", "yellow", "blink_green", "blink_red_yellow")
_LED_1414 = {"off": 0, "green": 1, "red": 2, "yellow": 3, "blink_green": 4, "blink_red_yellow": 6}
#: the audio firmware's LED values; it has no yellow and no red/yellow blink (libfreenect silently shows
#: green and off for those: here they are refused)
_LED_AUDIO = {"off": 1, "blink_green": 2, "green": 3, "red": 4}
_STATUS_1414 = {0x00: "stopped", 0x01: "at_limit", 0x04: "moving"}


@dataclass(frozen=True)
class TiltState:
    """The motor's state: angle relative to the horizon, what it is doing, and the accelerometer."""

    angle_deg: float
    status: Literal["stopped", "at_limit", "moving"]
    accel_mps2: tuple[float, float, float]


def check_tilt(degrees: float) -> float:
    """Validate a tilt request; raises ValueError naming the range."""
    degrees = float(degrees)
    if not math.isfinite(degrees) or abs(degrees) > TILT_RANGE_DEG:
        raise ValueError(f"tilt must be within -{TILT_RANGE_DEG:g}..+{TILT_RANGE_DEG:g} degrees, got {degrees!r}")
    return degrees


def _led_code(table: dict[str, int], color: str, model: str) -> int:
    if color not in LED_COLORS:
        raise ValueError(f"unknown LED color {color!r}; choose one of {', '.join(LED_COLORS)}")
    if color not in table:
        raise ValueError(f"model {model} cannot show {color!r}; it supports {', '.join(table)}")
    return table[color]


def _accel(counts: tuple[int, int, int]) -> tuple[float, float, float]:
    return tuple(c / COUNTS_PER_G * GRAVITY for c in counts)  # type: ignore[return-value]


class Motor:
    """Tilt, LED and accelerometer of one Kinect."""

    def set_tilt(self, degrees: float) -> None:
        raise NotImplementedError

    def set_led(self, color: str) -> None:
        raise NotImplementedError

    def get_tilt_state(self) -> TiltState:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class MotorDevice1414(Motor):
    """The 1414's motor device: vendor control requests 0x31 (tilt), 0x06 (LED), 0x32 (state)."""

    TIMEOUT_S = 1.0

    def __init__(self, usb: UsbDevice) -> None:
        self.usb = usb

    def set_tilt(self, degrees: float) -> None:
        half_degrees = round(2 * check_tilt(degrees))
        self.usb.ctrl_out(0x40, 0x31, half_degrees & 0xFFFF, 0, b"", self.TIMEOUT_S)

    def set_led(self, color: str) -> None:
        self.usb.ctrl_out(0x40, 0x06, _led_code(_LED_1414, color, "1414"), 0, b"", self.TIMEOUT_S)

    def get_tilt_state(self) -> TiltState:
        data = self.usb.ctrl_in(0xC0, 0x32, 0, 0, 10, self.TIMEOUT_S)
        if len(data) != 10:
            raise ProtocolError(f"motor state reply has {len(data)} bytes, expected 10")
        x, y, z = struct.unpack_from(">3h", data, 2)
        angle = struct.unpack_from("b", data, 8)[0] / 2.0
        status = _STATUS_1414.get(data[9])
        if status is None:
            raise ProtocolError(f"motor reports unknown tilt status {data[9]:#04x}")
        return TiltState(angle_deg=angle, status=status, accel_mps2=_accel((x, y, z)))

    def close(self) -> None:
        self.usb.close()


AUDIO_MAGIC = 0x06022009
AUDIO_STATUS_MAGIC = 0x0A6FE000
AUDIO_OUT, AUDIO_IN = 0x01, 0x81


def read_audio_status(usb: UsbDevice, tag: int | None, timeout: float, what: str) -> None:
    """The 12-byte status the audio device answers every command with; raises on anything but OK."""
    data = usb.bulk_read(AUDIO_IN, 512, timeout)
    if len(data) != 12:
        raise ProtocolError(f"{what}: audio status has {len(data)} bytes, expected 12")
    magic, reply_tag, status = struct.unpack("<3I", data)
    if magic != AUDIO_STATUS_MAGIC:
        raise ProtocolError(f"{what}: audio status magic {magic:#010x} is not {AUDIO_STATUS_MAGIC:#010x}")
    if tag is not None and reply_tag != tag:
        raise ProtocolError(f"{what}: audio status tag {reply_tag} does not answer command tag {tag}")
    if status:
        raise ProtocolError(f"{what}: the audio device refused with status {status:#x}")


class AudioMotor(Motor):
    """Models 1473 and K4W: motor, LED and accelerometer through the audio device's firmware.

    The firmware reports the angle in whole degrees and no motion status; the status is derived from
    the last requested angle (``"moving"`` until the angle is within a degree of it).
    """

    TIMEOUT_S = 0.25

    def __init__(self, usb: UsbDevice, model: str) -> None:
        self.usb = usb
        self.model = model
        self._tag = 0
        self._target: float | None = None
        self._lock = threading.Lock()

    def _next_tag(self) -> int:
        tag, self._tag = self._tag, (self._tag + 1) & 0xFFFFFFFF
        return tag

    def _command(self, words: tuple[int, ...], what: str) -> None:
        # libfreenect does not check the tag of these replies; neither do we (not established on hardware)
        with self._lock:
            tag = self._next_tag()
            self.usb.bulk_write(AUDIO_OUT, struct.pack("<5I", AUDIO_MAGIC, tag, *words), self.TIMEOUT_S)
            read_audio_status(self.usb, None, self.TIMEOUT_S, what)

    def set_led(self, color: str) -> None:
        self._command((0, 0x10, _led_code(_LED_AUDIO, color, self.model)), "set LED")

    def set_tilt(self, degrees: float) -> None:
        whole = round(check_tilt(degrees))
        self._command((0, 0x803B, whole & 0xFFFFFFFF), "set tilt")
        self._target = float(whole)

    def get_tilt_state(self) -> TiltState:
        with self._lock:
            tag = self._next_tag()
            self.usb.bulk_write(AUDIO_OUT, struct.pack("<4I", AUDIO_MAGIC, tag, 0x68, 0x8032), self.TIMEOUT_S)
            data = self.usb.bulk_read(AUDIO_IN, 256, self.TIMEOUT_S)
            if len(data) != 104:
                raise ProtocolError(f"audio motor state has {len(data)} bytes, expected 104")
            read_audio_status(self.usb, None, self.TIMEOUT_S, "read tilt state")
        x, y, z, tilt = struct.unpack_from("<4i", data, 16)
        angle = float(tilt)
        if self._target is None or abs(angle - self._target) <= 1.0:
            status = "stopped"
        elif abs(angle) >= TILT_RANGE_DEG and abs(self._target) > abs(angle):
            status = "at_limit"
        else:
            status = "moving"
        return TiltState(angle_deg=angle, status=status, accel_mps2=_accel((x, y, z)))

    def close(self) -> None:
        self.usb.close()
