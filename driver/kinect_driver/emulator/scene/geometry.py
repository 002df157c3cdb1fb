"""Camera geometry from the emulated camera's own calibration profile (reference §5.2, §5.4).

The depth image's pinhole model is the one the zero-plane parameters imply (libfreenect's
camera_to_world): f = reference_distance / (2 * reference_pixel_size) pixels, principal point
(320, 240), pixel (u, v) looking along ((u - 320) / f, (v - 240) / f, 1) in the camera frame (x right,
y down, z forward). Rays are kept with z = 1, so a ray's parameter at a hit *is* the depth z.
The projector sits ``dcmos_emitter_dist`` (cm) from the IR camera along the camera's +x axis.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..depthmodel import Calibration
from ..scenes import DEPTH_SHAPE, SensorState
from .schema import SensorSpec

__all__ = ["CX", "CY", "CameraPose", "Rays", "camera_pose", "rays_for"]

CX, CY = 320.0, 240.0


@dataclass(frozen=True)
class Rays:
    """Per-pixel rays of one calibration: ``x[u]`` and ``y[v]`` (float32, the ray's x/z and y/z), |d|²
    per pixel, the focal length (px) and the projector baseline (m)."""

    x: np.ndarray
    y: np.ndarray
    dd: np.ndarray
    f: float
    baseline_m: float


def rays_for(calibration: Calibration) -> Rays:
    """The (cached, read-only) rays of a calibration."""
    return _rays(calibration.reference_distance, calibration.reference_pixel_size, calibration.dcmos_emitter_dist)


@functools.lru_cache(maxsize=8)
def _rays(reference_distance: float, reference_pixel_size: float, emitter_cm: float) -> Rays:
    f = reference_distance / (2.0 * reference_pixel_size)
    h, w = DEPTH_SHAPE
    x = ((np.arange(w, dtype=np.float64) - CX) / f).astype(np.float32)
    y = ((np.arange(h, dtype=np.float64) - CY) / f).astype(np.float32)
    dd = (x[None, :] ** 2 + y[:, None] ** 2 + 1.0).astype(np.float32)
    for a in (x, y, dd):
        a.setflags(write=False)
    return Rays(x=x, y=y, dd=dd, f=float(f), baseline_m=emitter_cm / 100.0)


@dataclass(frozen=True)
class CameraPose:
    """The IR camera in the world: ``position`` (m) and ``rotation`` (rows = the camera's x right,
    y down, z forward axes in world coordinates), so p_cam = rotation @ (p_world - position)."""

    position: np.ndarray
    rotation: np.ndarray

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera frame (..., 3)."""
        return (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation.T

    def key(self) -> tuple[float, ...]:
        return tuple(np.round(np.concatenate([self.position, self.rotation.ravel()]), 9).tolist())


def camera_pose(sensor: SensorSpec, state: SensorState) -> CameraPose:
    """Where the camera is for a mount and a state: the robot at ``state.robot_pose``, the mount's offset
    and yaw on it, ``sensor.height_m`` above the floor, pitched up by the motor's ``state.tilt_deg``."""
    rx, ry, ryaw = state.robot_pose
    base = math.radians(ryaw)
    cb, sb = math.cos(base), math.sin(base)
    px = rx + cb * sensor.x_m - sb * sensor.y_m
    py = ry + sb * sensor.x_m + cb * sensor.y_m
    yaw = base + math.radians(sensor.yaw_deg)
    pitch = math.radians(state.tilt_deg)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    return CameraPose(position=np.array([px, py, sensor.height_m]), rotation=np.stack([right, down, forward]))
