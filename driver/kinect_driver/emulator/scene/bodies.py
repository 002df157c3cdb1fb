"""People: scripted paths on the floor, a simple walking gait, and articulated capsule bodies.

A person's script (:class:`~.schema.PersonSpec` ``path``) becomes a timeline of segments (walk, pause,
turn). At time t the timeline gives the floor position, heading, distance walked and gait amplitude;
the gait turns those into joint angles, and the skeleton into 3-D joints and capsules (world frame).
Proportions follow standard anthropometric fractions of the body height H (hip joint 0.53 H, shoulder
0.82 H, thigh and shin 0.245 H each, upper arm 0.186 H, forearm 0.146 H, shoulder breadth 0.26 H).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from .schema import PersonSpec

__all__ = ["JOINTS", "Body", "BodyPose", "Capsule", "Timeline"]

TURN_RATE_DPS = 150.0    # turning on the spot
RAMP_S = 0.35            # gait amplitude ramps in/out over this at the start/end of a walk
STRIDE_PER_HEIGHT = 0.74  # one gait cycle (two steps) in body heights, at full amplitude
JOINTS = ("head", "neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_hand",
          "right_hand", "left_hip", "right_hip", "left_knee", "right_knee", "left_foot", "right_foot")


@dataclass(frozen=True, slots=True)
class _Segment:
    t0: float
    t1: float
    kind: str                # "walk", "pause", "turn"
    p0: tuple[float, float]
    p1: tuple[float, float]
    h0: float                # heading (rad) at t0 and t1
    h1: float
    s0: float                # distance walked before t0


@dataclass(frozen=True, slots=True)
class Place:
    """Where a person is at a time: floor position, heading (rad), distance walked, gait amplitude 0..1."""

    x: float
    y: float
    heading: float
    walked: float
    amplitude: float


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Timeline:
    """A person's script as timed segments; with ``loop`` it repeats (walking back to the start)."""

    def __init__(self, spec: PersonSpec) -> None:
        first = spec.path[0]
        assert first.kind == "at" and first.point is not None
        self._segments: list[_Segment] = []
        self._t = 0.0
        self._s = 0.0
        self._p = first.point
        self._h = math.radians(first.heading_deg)
        start_p, start_h = self._p, self._h
        for step in spec.path[1:]:
            if step.kind == "to":
                assert step.point is not None
                self._walk(step.point, step.speed_mps or spec.speed_mps)
            elif step.kind == "pause":
                self._add("pause", step.seconds, self._p, self._h)
            elif step.kind == "turn":
                self._turn(self._h + math.radians(step.degrees), exact=True)
            elif step.kind == "face":
                self._turn(math.radians(step.degrees))
        if spec.loop:
            self._walk(start_p, spec.speed_mps)
            self._turn(start_h)
        self.loop = spec.loop and self._t > 0
        self.period = self._t
        self._starts = [seg.t0 for seg in self._segments]
        self._final = Place(self._p[0], self._p[1], self._h, self._s, 0.0)

    def _add(self, kind: str, duration: float, p1: tuple[float, float], h1: float) -> None:
        if duration <= 0:
            return
        seg = _Segment(self._t, self._t + duration, kind, self._p, p1, self._h, h1, self._s)
        self._segments.append(seg)
        if kind == "walk":
            self._s += math.dist(self._p, p1)
        self._t += duration
        self._p, self._h = p1, h1

    def _turn(self, heading: float, exact: bool = False) -> None:
        delta = heading - self._h if exact else _wrap(heading - self._h)
        if abs(delta) > 1e-6:
            self._add("turn", abs(math.degrees(delta)) / TURN_RATE_DPS, self._p, self._h + delta)
        self._h = _wrap(self._h)

    def _walk(self, point: tuple[float, float], speed: float) -> None:
        distance = math.dist(self._p, point)
        if distance < 1e-3:
            return
        direction = math.atan2(point[1] - self._p[1], point[0] - self._p[0])
        if abs(_wrap(direction - self._h)) > math.radians(2.0):
            self._turn(direction)
        self._h = direction
        self._add("walk", distance / speed, point, direction)

    def at(self, t: float) -> Place:
        """The person's place at scene time t (seconds)."""
        if self.loop:
            laps, t = divmod(t, self.period)
            walked_per_lap = self._final.walked
        else:
            laps, walked_per_lap = 0.0, 0.0
            if t >= self.period:
                return self._final
        i = max(0, bisect.bisect_right(self._starts, t) - 1)
        if not self._segments:
            return self._final
        seg = self._segments[i]
        f = min(1.0, max(0.0, (t - seg.t0) / (seg.t1 - seg.t0)))
        extra = laps * walked_per_lap
        if seg.kind == "walk":
            x = seg.p0[0] + f * (seg.p1[0] - seg.p0[0])
            y = seg.p0[1] + f * (seg.p1[1] - seg.p0[1])
            walked = seg.s0 + f * math.dist(seg.p0, seg.p1)
            # The gait ramps in after a stop and out before one; back-to-back walks keep it going.
            ramp_in = 1.0 if self._neighbour_walks(i, -1) else (t - seg.t0) / RAMP_S
            ramp_out = 1.0 if self._neighbour_walks(i, +1) else (seg.t1 - t) / RAMP_S
            ramp = min(1.0, ramp_in, ramp_out)
            return Place(x, y, seg.h0, walked + extra, max(0.0, ramp))
        heading = seg.h0 + f * (seg.h1 - seg.h0)
        return Place(seg.p0[0], seg.p0[1], heading, seg.s0 + extra, 0.0)

    def _neighbour_walks(self, i: int, step: int) -> bool:
        j = i + step
        if self.loop:
            j %= len(self._segments)
        elif not 0 <= j < len(self._segments):
            return False
        return self._segments[j].kind == "walk" and j != i


@dataclass(frozen=True, slots=True)
class Capsule:
    """A segment from ``a`` to ``b`` (world frame, metres) swept by a sphere of ``radius``; ``caps``
    says which end spheres can be seen (ends buried in a neighbouring part are skipped)."""

    a: np.ndarray
    b: np.ndarray
    radius: float
    caps: tuple[bool, bool]


@dataclass(frozen=True, slots=True)
class BodyPose:
    """A person at one instant: joints and torso centre (world frame) and the capsules to render."""

    joints: dict[str, np.ndarray]
    center: np.ndarray
    capsules: tuple[Capsule, ...]


class Body:
    """One person's body and gait. ``details`` (seeded) varies the gait phase and arm swing slightly."""

    def __init__(self, spec: PersonSpec, details: np.random.Generator) -> None:
        self.spec = spec
        self.timeline = Timeline(spec)
        self.phase0 = float(details.uniform(0.0, 2.0 * math.pi))
        self.arm_gain = float(details.uniform(0.85, 1.15))
        self.sway = float(details.uniform(0.6, 1.4))
        h, b = spec.height_m, spec.build
        self.h = h
        self.thigh, self.shin = 0.245 * h, 0.246 * h
        self.ankle = 0.039 * h
        self.upper_arm, self.forearm, self.hand = 0.186 * h, 0.146 * h, 0.06 * h
        self.hip_half = 0.052 * h * b
        self.shoulder_half = 0.112 * h * b
        self.r_head = 0.056 * h
        self.r_torso = 0.062 * h * b
        self.torso_half = 0.046 * h * b
        self.r_neck = 0.03 * h * b
        self.r_upper, self.r_fore = 0.025 * h * b, 0.02 * h * b
        self.r_thigh, self.r_shin, self.r_foot = 0.036 * h * b, 0.027 * h * b, 0.022 * h * b

    def pose(self, t: float) -> BodyPose:
        """Joints and capsules at scene time t (world frame)."""
        place = self.timeline.at(t)
        h = self.h
        amp = place.amplitude
        stride = STRIDE_PER_HEIGHT * h
        phase = self.phase0 + 2.0 * math.pi * place.walked / stride
        # Sagittal joint angles (rad): hip flexion forward +, knee flexion +, shoulder flexion forward +.
        hip_amp, knee_amp, arm_amp = math.radians(24) * amp, math.radians(58) * amp, math.radians(20) * amp * self.arm_gain
        legs = {}
        for side, offset in (("left", 0.0), ("right", math.pi)):
            ph = phase + offset
            hip = hip_amp * math.sin(ph)
            knee = math.radians(4) + knee_amp * max(0.0, math.cos(ph)) ** 2
            legs[side] = (hip, knee)
        # The stance leg carries the pelvis: its vertical extent sets the hip height.
        extents = [self.thigh * math.cos(a) + self.shin * math.cos(a - k) for a, k in legs.values()]
        hip_z = max(extents) + self.ankle
        lean = math.radians(4) * amp
        sway = 0.012 * h * amp * self.sway * math.sin(phase)  # side-to-side over the stance foot
        local: dict[str, tuple[float, float, float]] = {}

        def up(dz: float, y: float = 0.0) -> tuple[float, float, float]:
            return (dz * math.sin(lean), y + sway, hip_z + dz * math.cos(lean))

        pelvis = up(0.0)
        neck = up(0.31 * h)
        local["neck"] = neck
        local["head"] = up(0.405 * h)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            hip_a, knee_a = legs[side]
            hx, hy, hz = 0.0, sign * self.hip_half + sway, hip_z
            kx, kz = hx + self.thigh * math.sin(hip_a), hz - self.thigh * math.cos(hip_a)
            shin_a = hip_a - knee_a
            ax, az = kx + self.shin * math.sin(shin_a), kz - self.shin * math.cos(shin_a)
            local[f"{side}_hip"] = (hx, hy, hz)
            local[f"{side}_knee"] = (kx, hy, kz)
            local[f"{side}_foot"] = (ax, hy, az)
            sx, sy, sz = up(0.285 * h, sign * self.shoulder_half)
            leg_phase = phase + (0.0 if side == "left" else math.pi)
            arm = -arm_amp * math.sin(leg_phase)      # opposite to the leg on the same side
            elbow_flex = math.radians(12) + math.radians(18) * amp * max(0.0, math.sin(-leg_phase + math.pi / 2)) ** 2
            abduct = math.radians(5)
            ex = sx + self.upper_arm * math.sin(arm)
            ey = sy + sign * self.upper_arm * math.sin(abduct)
            ez = sz - self.upper_arm * math.cos(arm)
            fa = arm + elbow_flex
            reach = self.forearm + self.hand
            wx, wy, wz = ex + reach * math.sin(fa), ey + sign * 0.01 * h, ez - reach * math.cos(fa)
            local[f"{side}_shoulder"] = (sx, sy, sz)
            local[f"{side}_elbow"] = (ex, ey, ez)
            local[f"{side}_hand"] = (wx, wy, wz)
        c, s = math.cos(place.heading), math.sin(place.heading)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        origin = np.array([place.x, place.y, 0.0])

        def world(p: tuple[float, float, float]) -> np.ndarray:
            return rot @ np.asarray(p, dtype=np.float64) + origin

        joints = {name: world(local[name]) for name in JOINTS}
        center = world(up(0.15 * h))
        caps: list[Capsule] = []

        def cap(a: tuple[float, float, float] | np.ndarray, b: tuple[float, float, float] | np.ndarray,
                r: float, ends: tuple[bool, bool] = (False, True)) -> None:
            aw = a if isinstance(a, np.ndarray) else world(a)
            bw = b if isinstance(b, np.ndarray) else world(b)
            caps.append(Capsule(aw, bw, r, ends))

        cap(up(0.375 * h), up(0.435 * h), self.r_head, (True, True))
        cap(up(0.26 * h), up(0.36 * h), self.r_neck, (False, False))
        for sign in (1.0, -1.0):
            lo = up(0.02 * h, sign * self.torso_half)
            hi = up(0.25 * h, sign * self.torso_half)
            cap(lo, hi, self.r_torso, (True, True))
        for side in ("left", "right"):
            cap(joints[f"{side}_shoulder"], joints[f"{side}_elbow"], self.r_upper, (True, True))
            cap(joints[f"{side}_elbow"], joints[f"{side}_hand"], self.r_fore)
            cap(joints[f"{side}_hip"], joints[f"{side}_knee"], self.r_thigh)
            cap(joints[f"{side}_knee"], joints[f"{side}_foot"], self.r_shin)
            ax, ay, az = local[f"{side}_foot"]
            heading_toe = (ax + 0.11 * h, ay, max(az - 0.5 * self.ankle, self.r_foot))
            cap(joints[f"{side}_foot"], world(heading_toe), self.r_foot)
        del pelvis
        return BodyPose(joints=joints, center=center, capsules=tuple(caps))
