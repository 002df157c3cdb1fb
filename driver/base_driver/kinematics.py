"""Differential-drive kinematics and odometry. Pure code.

Robot frame: x forward, y left, yaw counter-clockwise (rad). Wheel speeds are ground speeds (m/s) of
the left and right wheels; motor speeds are what the ODrive axes see (turns/s at the motor, with the
gear ratio and each motor's mounting direction applied).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DiffDrive", "OdometryIntegrator", "integrate_arc"]


@dataclass(frozen=True, slots=True)
class DiffDrive:
    """Geometry of a differential drive.

    ``gear_ratio``: motor turns per wheel turn. ``directions``: +1 where a positive motor velocity drives
    that wheel forward, -1 where the motor is mounted mirrored (usually the right one).
    """

    wheel_radius_m: float
    track_m: float
    gear_ratio: float = 1.0
    directions: tuple[int, int] = (1, -1)

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "track_m", "gear_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if len(self.directions) != 2 or any(d not in (1, -1) for d in self.directions):
            raise ValueError(f"directions must be two of +1/-1 (left, right), got {self.directions!r}")

    @property
    def metres_per_motor_turn(self) -> float:
        return 2.0 * math.pi * self.wheel_radius_m / self.gear_ratio

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """Body velocity (m/s, rad/s) → (left, right) wheel ground speeds (m/s)."""
        half = omega * self.track_m / 2.0
        return v - half, v + half

    def body_velocity(self, left_mps: float, right_mps: float) -> tuple[float, float]:
        """(left, right) wheel ground speeds → (v m/s, omega rad/s)."""
        return (left_mps + right_mps) / 2.0, (right_mps - left_mps) / self.track_m

    def motor_turns_s(self, left_mps: float, right_mps: float) -> tuple[float, float]:
        """Wheel ground speeds → motor velocities (turns/s) for the (left, right) axes."""
        k = self.metres_per_motor_turn
        return self.directions[0] * left_mps / k, self.directions[1] * right_mps / k

    def wheel_mps(self, left_turns_s: float, right_turns_s: float) -> tuple[float, float]:
        """Motor velocities (or turn deltas) of the (left, right) axes → wheel ground speeds (or metres)."""
        k = self.metres_per_motor_turn
        return self.directions[0] * left_turns_s * k, self.directions[1] * right_turns_s * k


def integrate_arc(x: float, y: float, yaw: float, ds: float, dyaw: float) -> tuple[float, float, float]:
    """Move a pose along a circular arc of length ``ds`` turning by ``dyaw`` (exact for constant
    curvature; a straight line when ``dyaw`` is 0)."""
    if abs(dyaw) < 1e-9:
        mid = yaw + dyaw / 2.0
        return x + ds * math.cos(mid), y + ds * math.sin(mid), yaw + dyaw
    radius = ds / dyaw
    return (x + radius * (math.sin(yaw + dyaw) - math.sin(yaw)),
            y - radius * (math.cos(yaw + dyaw) - math.cos(yaw)),
            yaw + dyaw)


class OdometryIntegrator:
    """Dead reckoning from the axes' position estimates.

    Positions are absolute (turns), so a lost encoder frame loses no distance: the next one carries it.
    The two axes report separately, a few milliseconds apart; integrating each report alone would
    swing the heading back and forth (one wheel seems to move, then the other). So the wheel travel
    is integrated as one arc once both axes have reported since the last step; a side that lost a
    frame simply contributes its latest position at the next step.
    """

    def __init__(self, drive: DiffDrive) -> None:
        self.drive = drive
        self.x = self.y = self.yaw = 0.0
        self.distance = 0.0
        self._last: list[float | None] = [None, None]
        self._pos: list[float | None] = [None, None]
        self._fresh = [False, False]

    def reset(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> None:
        """Set the pose; travel from now on is integrated from there."""
        self.x, self.y, self.yaw, self.distance = x, y, yaw, 0.0
        self._last = list(self._pos)
        self._fresh = [False, False]

    def update(self, side: int, pos_turns: float) -> None:
        """A new position estimate of the left (0) or right (1) axis."""
        self._pos[side] = pos_turns
        if self._last[side] is None:
            self._last[side] = pos_turns
        self._fresh[side] = True
        if not all(self._fresh):
            return
        self._fresh = [False, False]
        dl_turns = self._pos[0] - self._last[0]   # type: ignore[operator]
        dr_turns = self._pos[1] - self._last[1]   # type: ignore[operator]
        dl, dr = self.drive.wheel_mps(dl_turns, dr_turns)
        ds = (dl + dr) / 2.0
        dyaw = (dr - dl) / self.drive.track_m
        self.x, self.y, self.yaw = integrate_arc(self.x, self.y, self.yaw, ds, dyaw)
        self.distance += abs(ds)
        self._last = list(self._pos)
