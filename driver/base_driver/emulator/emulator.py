"""Two ODrive axes of a differential-drive robot on python-can's ``virtual`` bus, and the robot they move.

Written from ``reference/laser-and-base.md`` §3.1 independently of the driver (it imports nothing from
``base_driver`` outside this package), so that a misreading on either side shows up in the tests.

One thread does everything, on the monotonic clock: it receives frames (dispatched to the axis whose
node id matches, standard ids only, every command feeding that axis's watchdog), advances the wheel
dynamics (first order toward the commanded velocity in closed loop, time constant ``tau_s``; coasting
down with the same time constant when idle), integrates the robot's true pose from the true wheel
speeds in 1 ms steps, and sends each axis's heartbeat (100 ms) and encoder estimates (10 ms; position
quantized to ``counts_per_turn``, velocity from the quantized positions over the interval).
"""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

__all__ = ["AxisTruth", "BaseEmulator", "TruePose"]

# CAN Simple command ids and the values used (reference §3.1; firmware 0.5.x)
HEARTBEAT, ESTOP, SET_AXIS_STATE, ENCODER_ESTIMATES = 0x01, 0x02, 0x07, 0x09
SET_CONTROLLER_MODE, SET_INPUT_VEL, SET_LIMITS, REBOOT, BUS_VOLTAGE, CLEAR_ERRORS = 0x0B, 0x0D, 0x0F, 0x16, 0x17, 0x18
IDLE, CLOSED_LOOP = 1, 8
CALIBRATION_STATES = (2, 3, 4, 6, 7, 10, 11)   # finish at once: the emulated axes are calibrated
VELOCITY_CONTROL = 2
ERR_INVALID_STATE, ERR_MOTOR_FAILED, ERR_WATCHDOG, ERR_ESTOP = 0x1, 0x40, 0x800, 0x4000

_STEP_S = 0.001      # pose integration step


@dataclass(frozen=True, slots=True)
class TruePose:
    """The robot's true pose in the world (x forward at start, y left, yaw counter-clockwise) and speed."""

    x_m: float
    y_m: float
    yaw_rad: float
    v_mps: float
    omega_rps: float
    distance_m: float

    @property
    def yaw_deg(self) -> float:
        return math.degrees(self.yaw_rad)


@dataclass(frozen=True, slots=True)
class AxisTruth:
    """One emulated axis as it really is."""

    node_id: int
    state: int
    error: int
    control_mode: int
    input_mode: int
    input_vel: float
    vel_turns_s: float
    pos_turns: float
    wheel_mps: float
    heartbeat: bool
    connected: bool


class _Axis:
    def __init__(self, node_id: int, stagger: float, now: float) -> None:
        self.node_id = node_id
        self.state = IDLE
        self.error = 0
        self.control_mode = VELOCITY_CONTROL   # as configured over USB and saved on the robot's ODrives
        self.input_mode = 1                    # passthrough
        self.input_vel = 0.0
        self.torque_ff = 0.0
        self.vel_limit: float | None = None
        self.vel = 0.0                         # true motor velocity (turns/s)
        self.pos = 0.0                         # true motor position (turns)
        self.fed = now                         # last command (watchdog)
        self.next_heartbeat = now + stagger
        self.next_encoder = now + stagger / 10
        self.enc_pos_q = 0.0
        self.enc_time = now
        self.heartbeat_on = True
        self.connected = True

    def target(self) -> float:
        if self.state != CLOSED_LOOP or self.control_mode != VELOCITY_CONTROL:
            return 0.0
        v = self.input_vel
        if self.vel_limit is not None:
            v = max(-self.vel_limit, min(self.vel_limit, v))
        return v


class BaseEmulator:
    """A differential-drive robot with two emulated ODrive axes on a python-can bus.

    Args:
        channel: the ``virtual`` channel (any hashable; use one per test). The driver opens the same
            channel: ``can.Bus(interface="virtual", channel=channel)``.
        node_ids: CAN Simple node ids of the (left, right) axes.
        wheel_radius_m, track_m, gear_ratio, directions: the robot (the driver must be told the same).
        tau_s: time constant of the wheels' first-order response.
        counts_per_turn: encoder resolution.
        heartbeat_ms, encoder_ms: cyclic message periods (0 disables).
        watchdog_s: the axes' watchdog timeout (None: disabled, ODrive's default; the robot is assumed
            configured with it on).
        drop: probability that any frame, received or sent, is lost (seeded by ``seed``).
        pose: the robot's initial pose (x_m, y_m, yaw_deg).
        pose_sink: called as ``pose_sink(x_m, y_m, yaw_deg)`` at ``pose_sink_hz`` from the emulator's
            thread, e.g. a Kinect or laser emulator's ``set_robot_pose``, so the scene is seen from where
            the robot really is.
        bus: use this bus instead of opening a ``virtual`` one (it is not shut down by close()).
    """

    def __init__(self, channel: object = "base-emulator", *, node_ids: tuple[int, int] = (0, 1),
                 wheel_radius_m: float = 0.05, track_m: float = 0.30, gear_ratio: float = 1.0,
                 directions: tuple[int, int] = (1, -1), tau_s: float = 0.15, counts_per_turn: int = 8192,
                 heartbeat_ms: float = 100.0, encoder_ms: float = 10.0, watchdog_s: float | None = 0.5,
                 drop: float = 0.0, seed: int = 1, pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 pose_sink: Callable[[float, float, float], object] | None = None, pose_sink_hz: float = 30.0,
                 bus: can.BusABC | None = None) -> None:
        if len(set(node_ids)) != 2 or not all(0 <= n <= 63 for n in node_ids):
            raise ValueError(f"node_ids must be two different ids 0..63, got {node_ids!r}")
        for name, value in (("wheel_radius_m", wheel_radius_m), ("track_m", track_m), ("gear_ratio", gear_ratio),
                            ("tau_s", tau_s)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not 0.0 <= drop <= 1.0:
            raise ValueError(f"drop is a probability in [0, 1], got {drop!r}")
        if counts_per_turn < 1:
            raise ValueError(f"counts_per_turn must be >= 1, got {counts_per_turn!r}")
        self.channel = channel
        self.node_ids = tuple(node_ids)
        self.wheel_radius_m, self.track_m, self.gear_ratio = wheel_radius_m, track_m, gear_ratio
        self.directions = tuple(directions)
        self.tau_s = tau_s
        self.counts_per_turn = counts_per_turn
        self.heartbeat_s = heartbeat_ms / 1000.0
        self.encoder_s = encoder_ms / 1000.0
        self.watchdog_s = watchdog_s
        self.drop = drop
        self.pose_sink = pose_sink
        self.pose_sink_s = 1.0 / pose_sink_hz
        self._rng = random.Random(seed)
        self._own_bus = bus is None
        self.bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel,
                                                       receive_own_messages=False)
        now = time.monotonic()
        self._axes = {n: _Axis(n, 0.013 * i, now) for i, n in enumerate(self.node_ids)}
        self._x, self._y, self._yaw = pose[0], pose[1], math.radians(pose[2])
        self._distance = 0.0
        self._time = now
        self._next_sink = now
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._bus_off = False
        self.frames_received = self.frames_sent = self.frames_dropped = 0
        self.sink_errors = 0
        self._thread = threading.Thread(target=self._run, name="base-emulator", daemon=True)
        self._thread.start()

    # -- the public surface ------------------------------------------------------------------------

    def true_pose(self) -> TruePose:
        """Where the robot really is, and how fast it moves (from the true wheel speeds)."""
        with self._lock:
            v, omega = self._body_velocity()
            return TruePose(self._x, self._y, self._yaw, v, omega, self._distance)

    def wheel_speeds(self) -> tuple[float, float]:
        """True (left, right) wheel ground speeds (m/s)."""
        with self._lock:
            return self._wheel_mps()

    def axis(self, node_id: int) -> AxisTruth:
        """The true state of one axis."""
        with self._lock:
            a = self._axes[node_id]
            side = self.node_ids.index(node_id)
            return AxisTruth(node_id, a.state, a.error, a.control_mode, a.input_mode, a.input_vel, a.vel, a.pos,
                             self._wheel_mps()[side], a.heartbeat_on, a.connected)

    def set_pose(self, x_m: float, y_m: float, yaw_deg: float) -> None:
        """Put the robot somewhere (the encoders do not notice)."""
        with self._lock:
            self._x, self._y, self._yaw = x_m, y_m, math.radians(yaw_deg)

    def stop_heartbeats(self, node_id: int | None = None) -> None:
        """An axis (None: both) stops sending heartbeats; everything else carries on."""
        self._set(node_id, heartbeat_on=False)

    def resume_heartbeats(self, node_id: int | None = None) -> None:
        self._set(node_id, heartbeat_on=True)

    def disconnect(self, node_id: int | None = None) -> None:
        """Cut an axis's (None: both) CAN wires: it neither sends nor receives; its watchdog still runs."""
        self._set(node_id, connected=False)

    def reconnect(self, node_id: int | None = None) -> None:
        self._set(node_id, connected=True)

    def inject_error(self, node_id: int, error: int = ERR_MOTOR_FAILED) -> None:
        """Set axis error bits (default MOTOR_FAILED); the axis drops to idle as the firmware does."""
        with self._lock:
            a = self._axes[node_id]
            a.error |= error
            a.state = IDLE

    def close(self) -> None:
        """Stop the thread and (if the emulator opened it) shut its bus down. Safe to call twice."""
        if self._closing.is_set():
            return
        self._closing.set()
        if self._thread is not threading.current_thread():
            self._thread.join(2.0)
        if self._own_bus:
            self.bus.shutdown()

    def __enter__(self) -> BaseEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<BaseEmulator channel={self.channel!r} nodes={self.node_ids}>"

    # -- internals ---------------------------------------------------------------------------------

    def _set(self, node_id: int | None, **values: bool) -> None:
        with self._lock:
            for n, a in self._axes.items():
                if node_id is None or n == node_id:
                    for key, value in values.items():
                        setattr(a, key, value)

    def _wheel_mps(self) -> tuple[float, float]:
        k = 2.0 * math.pi * self.wheel_radius_m / self.gear_ratio
        left, right = (self._axes[n] for n in self.node_ids)
        return self.directions[0] * left.vel * k, self.directions[1] * right.vel * k

    def _body_velocity(self) -> tuple[float, float]:
        left, right = self._wheel_mps()
        return (left + right) / 2.0, (right - left) / self.track_m

    def _advance(self, now: float) -> None:
        """Wheel dynamics, watchdogs and the robot's pose up to ``now`` (lock held)."""
        dt_total = now - self._time
        if dt_total <= 0:
            return
        steps = max(1, math.ceil(dt_total / _STEP_S))
        dt = dt_total / steps
        decay = math.exp(-dt / self.tau_s)
        for _ in range(steps):
            for a in self._axes.values():
                target = a.target()
                v0 = a.vel
                a.vel = target + (v0 - target) * decay
                # exact integral of the first-order response over the step
                a.pos += target * dt + (v0 - target) * self.tau_s * (1.0 - decay)
            v, omega = self._body_velocity()
            ds, dyaw = v * dt, omega * dt
            mid = self._yaw + dyaw / 2.0
            self._x += ds * math.cos(mid)
            self._y += ds * math.sin(mid)
            self._yaw += dyaw
            self._distance += abs(ds)
        self._time = now
        if self.watchdog_s is not None:
            for a in self._axes.values():
                if a.state != IDLE and now - a.fed > self.watchdog_s:
                    a.error |= ERR_WATCHDOG
                    a.state = IDLE

    def _send(self, node_id: int, cmd: int, data: bytes) -> None:
        if self._rng.random() < self.drop:
            self.frames_dropped += 1
            return
        try:
            self.bus.send(can.Message(arbitration_id=node_id << 5 | cmd, data=data, is_extended_id=False))
            self.frames_sent += 1
        except can.CanError:
            self.frames_dropped += 1

    def _periodic(self, now: float) -> list[tuple[int, int, bytes]]:
        """Frames due now (lock held)."""
        out = []
        for a in self._axes.values():
            if self.encoder_s > 0 and now >= a.next_encoder:
                pos_q = math.floor(a.pos * self.counts_per_turn) / self.counts_per_turn
                dt = now - a.enc_time
                vel = (pos_q - a.enc_pos_q) / dt if dt > 0 else 0.0
                a.enc_pos_q, a.enc_time = pos_q, now
                a.next_encoder = max(a.next_encoder + self.encoder_s, now - self.encoder_s)
                if a.connected:
                    out.append((a.node_id, ENCODER_ESTIMATES, struct.pack("<ff", pos_q, vel)))
            if self.heartbeat_s > 0 and now >= a.next_heartbeat:
                a.next_heartbeat = max(a.next_heartbeat + self.heartbeat_s, now - self.heartbeat_s)
                if a.connected and a.heartbeat_on:
                    out.append((a.node_id, HEARTBEAT, self._heartbeat(a)))
        return out

    @staticmethod
    def _heartbeat(a: _Axis) -> bytes:
        motor = 1 if a.error & ERR_MOTOR_FAILED else 0
        return struct.pack("<IBBBB", a.error, a.state, motor, 0, 0)

    def _receive(self, msg: can.Message) -> list[tuple[int, int, bytes]]:
        """Dispatch one frame to its axis (lock held); returns replies."""
        if msg.is_extended_id or msg.is_error_frame:
            return []
        node, cmd = msg.arbitration_id >> 5 & 0x3F, msg.arbitration_id & 0x1F
        a = self._axes.get(node)
        if a is None or not a.connected:
            return []
        if self._rng.random() < self.drop:
            self.frames_dropped += 1
            return []
        self.frames_received += 1
        a.fed = self._time                      # every command feeds the watchdog
        data = bytes(msg.data)
        request = msg.is_remote_frame or len(data) == 0
        if cmd == ESTOP:
            a.error |= ERR_ESTOP
            a.state = IDLE
        elif cmd == SET_AXIS_STATE and len(data) >= 4:
            requested = struct.unpack_from("<I", data)[0]
            if requested == CLOSED_LOOP:
                if a.error == 0:
                    a.state = CLOSED_LOOP
            elif requested == IDLE or requested in CALIBRATION_STATES:
                a.state = IDLE
            else:
                a.error |= ERR_INVALID_STATE
                a.state = IDLE
        elif cmd == SET_CONTROLLER_MODE and len(data) >= 8:
            a.control_mode, a.input_mode = struct.unpack_from("<II", data)
        elif cmd == SET_INPUT_VEL and len(data) >= 8:
            vel, torque = struct.unpack_from("<ff", data)
            if math.isfinite(vel) and math.isfinite(torque):
                a.input_vel, a.torque_ff = vel, torque
        elif cmd == SET_LIMITS and len(data) >= 8:
            a.vel_limit = struct.unpack_from("<f", data)[0]
        elif cmd == CLEAR_ERRORS:
            a.error = 0
        elif cmd == REBOOT:
            a.error, a.state, a.input_vel = 0, IDLE, 0.0
        elif cmd == ENCODER_ESTIMATES and request:
            pos_q = math.floor(a.pos * self.counts_per_turn) / self.counts_per_turn
            return [(node, ENCODER_ESTIMATES, struct.pack("<ff", pos_q, a.vel))]
        elif cmd == BUS_VOLTAGE and request:
            return [(node, BUS_VOLTAGE, struct.pack("<ff", 24.0, abs(a.vel) * 0.5))]
        return []

    def _run(self) -> None:
        while not self._closing.is_set():
            now = time.monotonic()
            with self._lock:
                self._advance(now)
                frames = self._periodic(now)
                sink = None
                if self.pose_sink is not None and now >= self._next_sink:
                    self._next_sink = now + self.pose_sink_s
                    sink = (self._x, self._y, math.degrees(self._yaw))
                wake = min([a.next_encoder for a in self._axes.values()] +
                           [a.next_heartbeat for a in self._axes.values()] + [now + 0.002])
            for node, cmd, data in frames:
                self._send(node, cmd, data)
            if sink is not None:
                try:
                    self.pose_sink(*sink)   # type: ignore[misc]
                except Exception:
                    self.sink_errors += 1
            msg = self.bus.recv(timeout=max(0.0, wake - time.monotonic()))
            budget = 200               # a flood of frames must not starve the cyclic ones
            while msg is not None:
                with self._lock:
                    self._advance(time.monotonic())
                    replies = self._receive(msg)
                for node, cmd, data in replies:
                    self._send(node, cmd, data)
                budget -= 1
                msg = self.bus.recv(timeout=0.0) if budget else None
