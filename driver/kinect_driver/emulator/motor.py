"""Tilt servo, LED and accelerometer (reference §6), and the 1414's motor device that drives them.

The servo moves at a finite speed toward its target and stops at the mechanical limits; motor time
is wall-clock (monotonic) at any pace. Choices where the reference is silent [unverified]:

* speed 25 °/s, limits ±27° (a target beyond stops at the limit with status 0x01 "at limit");
* accelerometer axes: x to the device's right, y up, z forward out of the lenses; the reading is
  the specific force (minus gravity), so a level Kinect reads (0, +819, 0) counts and tilting up by
  θ reads (0, 819·cos θ, 819·sin θ), plus seeded Gaussian noise (σ 1.5 counts);
* the 1414 LED shows blinking green at power-on.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from .bus import UsbFail
from .constants import (
    COUNTS_PER_G,
    LIBUSB_ERROR_PIPE,
    MOTOR_GET_STATE,
    MOTOR_READINESS,
    MOTOR_SET_LED,
    MOTOR_SET_TILT,
)

SPEED_DEG_S = 25.0
LIMIT_DEG = 27.0
NOISE_COUNTS = 1.5
STATUS_STOPPED, STATUS_AT_LIMIT, STATUS_MOVING = 0x00, 0x01, 0x04
STATUS_NAMES = {STATUS_STOPPED: "stopped", STATUS_AT_LIMIT: "at_limit", STATUS_MOVING: "moving"}

# LED codes of the 1414 motor (libfreenect.h) and of the 1473/K4W audio firmware (§6.3).
LED_NAMES = {0: "off", 1: "green", 2: "red", 3: "yellow", 4: "blink_green", 5: "blink_green", 6: "blink_red_yellow"}
ALT_LED_NAMES = {1: "off", 2: "blink_green", 3: "green", 4: "red"}


@dataclass(frozen=True)
class MotorTruth:
    """The motor's true state, for tests (not what the device reports, which is quantised)."""

    angle_deg: float
    target_deg: float
    status: str
    status_code: int
    led: str
    led_code: int
    accel_counts: tuple[int, int, int]


class Servo:
    """The tilt mechanism and the accelerometer riding on it. Thread-safe."""

    def __init__(self, seed: int, alt_led: bool = False, angle_deg: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._noise = np.random.default_rng([seed, 0x7117])
        angle_deg = max(-LIMIT_DEG, min(LIMIT_DEG, float(angle_deg)))
        self._start_angle = angle_deg  # where the arm rests at power-on (a scene's initial tilt)
        self._target = angle_deg
        self._t_cmd = time.monotonic()
        self._at_limit = False
        # 1473/K4W LEDs are driven with the audio firmware's codes, the 1414's with the motor's.
        self.led_names = ALT_LED_NAMES if alt_led else LED_NAMES
        self._led_power_on = 2 if alt_led else 4
        self.led_code = self._led_power_on

    def set_led(self, code: int) -> None:
        with self._lock:
            self.led_code = code

    def set_target(self, degrees: float) -> None:
        """Command a tilt; beyond the limits the servo stops at the limit."""
        with self._lock:
            now = time.monotonic()
            self._start_angle = self._angle(now)
            self._at_limit = abs(degrees) > LIMIT_DEG
            self._target = max(-LIMIT_DEG, min(LIMIT_DEG, float(degrees)))
            self._t_cmd = now

    def power_on(self) -> None:
        """After a replug: the arm stays where it is, the LED blinks green again."""
        with self._lock:
            now = time.monotonic()
            angle = self._angle(now)
            self._start_angle = self._target = angle
            self._t_cmd = now
            self._at_limit = False
            self.led_code = self._led_power_on

    def _angle(self, now: float) -> float:
        distance = self._target - self._start_angle
        travelled = SPEED_DEG_S * (now - self._t_cmd)
        if travelled >= abs(distance):
            return self._target
        return self._start_angle + math.copysign(travelled, distance)

    def angle(self) -> float:
        """The true angle now (degrees)."""
        with self._lock:
            return self._angle(time.monotonic())

    def state(self) -> tuple[float, int]:
        """(true angle in degrees, status code) now."""
        with self._lock:
            angle = self._angle(time.monotonic())
            if angle != self._target:
                return angle, STATUS_MOVING
            return angle, STATUS_AT_LIMIT if self._at_limit else STATUS_STOPPED

    def accel_counts(self, angle_deg: float) -> tuple[int, int, int]:
        theta = math.radians(angle_deg)
        with self._lock:
            noise = self._noise.normal(0.0, NOISE_COUNTS, 3)
        ideal = (0.0, COUNTS_PER_G * math.cos(theta), COUNTS_PER_G * math.sin(theta))
        x, y, z = (round(v + n) for v, n in zip(ideal, noise))
        return x, y, z

    def truth(self) -> MotorTruth:
        angle, status = self.state()
        with self._lock:
            target = self._target
            led = self.led_code
        return MotorTruth(angle, target, STATUS_NAMES[status], status, self.led_names.get(led, f"code {led}"), led,
                          self.accel_counts(angle))


class MotorFunction:
    """The 1414 motor device (0x02B0): vendor control requests on EP0 (§6.1-6.2)."""

    def __init__(self, servo: Servo) -> None:
        self.servo = servo

    def reset(self) -> None:
        """A USB reset leaves the mechanism alone."""

    def control(self, bm_request_type: int, b_request: int, w_value: int, w_index: int,
                data: bytes, w_length: int) -> bytes | int:
        if bm_request_type == 0x40 and b_request == MOTOR_SET_TILT:
            half_degrees = w_value - 0x10000 if w_value & 0x8000 else w_value
            self.servo.set_target(half_degrees / 2.0)
            return len(data)
        if bm_request_type == 0x40 and b_request == MOTOR_SET_LED:
            if w_value not in LED_NAMES:
                raise UsbFail(LIBUSB_ERROR_PIPE, f"LED code {w_value} is not one of 0..6")
            self.servo.set_led(w_value)
            return len(data)
        if bm_request_type == 0xC0 and b_request == MOTOR_GET_STATE:
            angle, status = self.servo.state()
            x, y, z = self.servo.accel_counts(angle)
            half = max(-128, min(127, round(angle * 2)))
            reply = struct.pack(">HhhhbB", 0, x, y, z, half, status)
            return reply[:w_length]
        if bm_request_type == 0xC0 and b_request == MOTOR_READINESS:
            return b"\x22"[:w_length]
        raise UsbFail(LIBUSB_ERROR_PIPE, f"motor stalls request {bm_request_type:#04x}/{b_request:#04x}")
