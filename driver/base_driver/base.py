"""The public API: :class:`Base`, a differential drive of two ODrive axes over CAN Simple (python-can).

Threads: python-can's ``Notifier`` thread hands every frame to the base's listener, which only decodes
heartbeats and encoder estimates into shared state (under one lock; it never raises). One control
thread (``base-control``) runs at ``command_rate_hz``: it checks heartbeat ages and axis states,
sends each axis its velocity (which also feeds the axis watchdog), and on a fault commands zero
velocity, then idle. No queue: the latest velocity command wins.
"""

from __future__ import annotations

import contextlib
import copy
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

import can

from . import cansimple as cs
from .errors import (
    AxisError,
    BaseError,
    BaseTimeoutError,
    BusError,
    EstopError,
    HeartbeatLostError,
    NotRunningError,
    ProtocolError,
)
from .kinematics import DiffDrive, OdometryIntegrator

__all__ = ["AxisStatus", "Base", "BaseConfig", "BaseState", "Odometry"]

Mode = Literal["idle", "starting", "running", "stopped", "estop", "closed"]

#: after a fault, zero velocity is commanded for this long, then the axes are set idle
_BRAKE_S = 0.5
#: consecutive failed sends (at the command rate) before the bus counts as gone
_SEND_FAILURES = 10


@dataclass(frozen=True, slots=True)
class BaseConfig:
    """Everything that configures a :class:`Base`. Unknown keys are refused (:meth:`from_mapping`).

    * ``node_ids``: CAN Simple node ids of the (left, right) axes;
    * ``wheel_radius_m``, ``track_m`` (distance between the wheels' contact points), ``gear_ratio``
      (motor turns per wheel turn), ``directions`` (+1/-1: which way each motor turns to drive forward);
    * ``heartbeat_timeout_s``: an axis silent for longer is lost (ODrive heartbeats come every 0.1 s);
    * ``command_rate_hz``: how often each axis is sent its velocity (feeding its watchdog);
    * ``max_wheel_speed_mps``: wheel speeds above it are scaled down together (keeping the curvature);
    * ``command_timeout_s``: if ``set_velocity`` is not called for this long, the base is slowed to 0
      (None: a command holds until the next one);
    * ``input_mode``: the ODrive input mode used, ``"passthrough"`` or ``"vel_ramp"`` (the ramp rate is the
      axis's own configuration).
    """

    wheel_radius_m: float
    track_m: float
    node_ids: tuple[int, int] = (0, 1)
    gear_ratio: float = 1.0
    directions: tuple[int, int] = (1, -1)
    heartbeat_timeout_s: float = 0.5
    command_rate_hz: float = 50.0
    max_wheel_speed_mps: float | None = None
    command_timeout_s: float | None = None
    input_mode: str = "passthrough"

    def __post_init__(self) -> None:
        object.__setattr__(self, "node_ids", tuple(self.node_ids))
        object.__setattr__(self, "directions", tuple(self.directions))
        DiffDrive(self.wheel_radius_m, self.track_m, self.gear_ratio, self.directions)  # validates
        if len(self.node_ids) != 2 or len(set(self.node_ids)) != 2 or not all(
                isinstance(n, int) and 0 <= n <= cs.MAX_NODE for n in self.node_ids):
            raise ValueError(f"node_ids must be two different ids 0..{cs.MAX_NODE} (left, right), got {self.node_ids!r}")
        if not self.heartbeat_timeout_s > 0:
            raise ValueError(f"heartbeat_timeout_s must be > 0, got {self.heartbeat_timeout_s!r}")
        if not 1.0 <= self.command_rate_hz <= 1000.0:
            raise ValueError(f"command_rate_hz must be 1..1000, got {self.command_rate_hz!r}")
        if self.max_wheel_speed_mps is not None and not self.max_wheel_speed_mps > 0:
            raise ValueError(f"max_wheel_speed_mps must be > 0 or None, got {self.max_wheel_speed_mps!r}")
        if self.command_timeout_s is not None and not self.command_timeout_s > 0:
            raise ValueError(f"command_timeout_s must be > 0 or None, got {self.command_timeout_s!r}")
        if self.input_mode not in ("passthrough", "vel_ramp"):
            raise ValueError(f"input_mode must be 'passthrough' or 'vel_ramp', got {self.input_mode!r}")

    @property
    def drive(self) -> DiffDrive:
        return DiffDrive(self.wheel_radius_m, self.track_m, self.gear_ratio, self.directions)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> BaseConfig:
        """A config from a dict (e.g. parsed JSON).

        Raises:
            ValueError: an unknown key (named), a missing required one, or a bad value.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown base config key(s) {unknown}; known: {sorted(known)}")
        missing = sorted({"wheel_radius_m", "track_m"} - set(data))
        if missing:
            raise ValueError(f"base config needs {missing}")
        return cls(**dict(data))


@dataclass(frozen=True, slots=True)
class Odometry:
    """Dead-reckoned pose since start (or :meth:`Base.reset_odometry`): ``x_m``, ``y_m`` (start frame:
    x forward, y left), ``yaw_rad`` (counter-clockwise, not wrapped), velocity from the encoders
    (``v_mps``, ``omega_rps``), ``distance_m`` travelled, ``timestamp_s`` (``time.monotonic()`` of the
    last encoder update; 0 before any)."""

    x_m: float
    y_m: float
    yaw_rad: float
    v_mps: float
    omega_rps: float
    distance_m: float
    timestamp_s: float


@dataclass(frozen=True, slots=True)
class AxisStatus:
    """One axis as its last frames describe it."""

    node_id: int
    state: int
    state_name: str
    axis_error: int
    error_names: tuple[str, ...]
    motor_error: bool
    encoder_error: bool
    controller_error: bool
    heartbeat_age_s: float | None
    pos_turns: float | None
    vel_turns_s: float | None
    wheel_mps: float | None


@dataclass(frozen=True, slots=True)
class BaseState:
    """The whole base: ``mode`` ("idle" before start, "starting", "running", "stopped" after a fault,
    "estop", "closed"), each axis, the fault that stopped it (text; None), the command in force
    (v m/s, omega rad/s), and frame counters."""

    mode: str
    axes: tuple[AxisStatus, ...]
    fault: str | None
    command: tuple[float, float]
    frames_received: int
    frames_sent: int
    malformed: int
    send_errors: int


class _Axis:
    __slots__ = ("enc_time", "hb_time", "heartbeat", "node_id", "pos", "vel")

    def __init__(self, node_id: int) -> None:
        self.node_id = node_id
        self.heartbeat: cs.Heartbeat | None = None
        self.hb_time: float | None = None
        self.pos: float | None = None
        self.vel: float | None = None
        self.enc_time: float | None = None


class _Listener(can.Listener):
    """Hands frames to the base; never raises (an exception would stop python-can's receive thread)."""

    def __init__(self, base: Base) -> None:
        self.base = base

    def on_message_received(self, msg: can.Message) -> None:
        try:
            self.base._on_frame(msg)
        except Exception:  # counted: a bug here must not silence the bus
            self.base._malformed += 1

    def on_error(self, exc: Exception) -> None:
        self.base._malformed += 1


class Base:
    """A differential-drive base: two ODrive axes (left, right) on one CAN bus, CAN Simple protocol.

    ``Base(bus, ...)`` does no I/O; :meth:`start` (or ``with``) waits for both axes' heartbeats, sets
    velocity control and closed loop, and starts the control thread. The bus stays the caller's: it is
    not shut down by :meth:`close`. If the bus already has a ``can.Notifier``, the base adds its listener
    to it (python-can allows one Notifier per bus); pass ``notifier=`` to choose one.

    Safety: a heartbeat missing for ``heartbeat_timeout_s``, an axis error, or an axis leaving closed
    loop stops the base (zero velocity to every axis, then idle) and latches a
    :class:`HeartbeatLostError` / :class:`AxisError` that :meth:`set_velocity` raises until
    :meth:`clear_errors`. The axes' own watchdogs (``axis.config.enable_watchdog``, set over USB) stop
    them if this process or the bus dies; the control thread feeds them.
    """

    def __init__(self, bus: can.BusABC, node_ids: tuple[int, int] = (0, 1), *, wheel_radius_m: float,
                 track_m: float, gear_ratio: float = 1.0, directions: tuple[int, int] = (1, -1),
                 heartbeat_timeout_s: float = 0.5, command_rate_hz: float = 50.0,
                 max_wheel_speed_mps: float | None = None, command_timeout_s: float | None = None,
                 input_mode: str = "passthrough", notifier: can.Notifier | None = None) -> None:
        config = BaseConfig(wheel_radius_m, track_m, tuple(node_ids), gear_ratio, tuple(directions),
                            heartbeat_timeout_s, command_rate_hz, max_wheel_speed_mps, command_timeout_s, input_mode)
        self._setup(bus, config, notifier)

    @classmethod
    def from_config(cls, bus: can.BusABC, config: BaseConfig, notifier: can.Notifier | None = None) -> Base:
        """A base from a :class:`BaseConfig`."""
        self = cls.__new__(cls)
        self._setup(bus, config, notifier)
        return self

    def _setup(self, bus: can.BusABC, config: BaseConfig, notifier: can.Notifier | None) -> None:
        self.bus = bus
        self.config = config
        self.drive = config.drive
        self.node_ids = config.node_ids
        self._axes = {n: _Axis(n) for n in config.node_ids}
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._mode: Mode = "idle"
        self._fault: BaseError | None = None
        self._command = (0.0, 0.0)
        self._wheel_target = (0.0, 0.0)       # motor turns/s (left, right)
        self._last_command = 0.0
        self._brake_until = 0.0
        self._idled = False
        self._odometry = OdometryIntegrator(self.drive)
        self._odo_time = 0.0
        self._listener = _Listener(self)
        self._notifier = notifier
        self._own_notifier = False
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._received = self._sent = self._malformed = self._send_errors = 0
        self._failures = 0
        self._input_mode = cs.InputMode.PASSTHROUGH if config.input_mode == "passthrough" else cs.InputMode.VEL_RAMP
        self.fault_time: float | None = None   # time.monotonic() when the last fault stopped the base

    # -- frames in ---------------------------------------------------------------------------------

    def _on_frame(self, msg: can.Message) -> None:
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        node, cmd = cs.split_id(msg.arbitration_id)
        axis = self._axes.get(node)
        if axis is None:
            return
        now = time.monotonic()
        try:
            if cmd == cs.Cmd.HEARTBEAT:
                hb = cs.parse_heartbeat(msg.data)
                with self._lock:
                    axis.heartbeat, axis.hb_time = hb, now
                    self._received += 1
            elif cmd == cs.Cmd.GET_ENCODER_ESTIMATES:
                enc = cs.parse_encoder_estimates(msg.data)
                with self._lock:
                    axis.pos, axis.vel, axis.enc_time = enc.pos_turns, enc.vel_turns_s, now
                    self._odometry.update(self.node_ids.index(node), enc.pos_turns)
                    self._odo_time = now
                    self._received += 1
        except ProtocolError:
            self._malformed += 1

    # -- frames out --------------------------------------------------------------------------------

    def _send(self, msg: can.Message) -> bool:
        with self._send_lock:
            try:
                self.bus.send(msg, timeout=0.05)
            except can.CanError:
                self._send_errors += 1
                self._failures += 1
                return False
            self._sent += 1
            self._failures = 0
            return True

    def _send_checked(self, msg: can.Message) -> None:
        with self._send_lock:
            try:
                self.bus.send(msg, timeout=0.05)
            except can.CanError as err:
                self._send_errors += 1
                raise BusError(f"cannot send on the CAN bus: {err}") from err
            self._sent += 1

    # -- lifetime ----------------------------------------------------------------------------------

    def _attach(self) -> None:
        if self._notifier is None:
            existing = can.Notifier.find_instances(self.bus) if hasattr(can.Notifier, "find_instances") else ()
            if existing:
                self._notifier = existing[0]
            else:
                self._notifier = can.Notifier(self.bus, [], timeout=0.05)
                self._own_notifier = True
        self._notifier.add_listener(self._listener)

    def _detach(self) -> None:
        notifier, self._notifier = self._notifier, None
        if notifier is None:
            return
        if self._own_notifier:
            notifier.stop(timeout=1.0)
        else:
            with contextlib.suppress(ValueError):
                notifier.remove_listener(self._listener)

    def _wait(self, what: str, done: Any, timeout: float, resend: Any = None, every: float = 0.2) -> None:
        deadline = time.monotonic() + timeout
        next_send = time.monotonic() + every
        while True:
            with self._lock:
                ok, missing = done()
            if ok:
                return
            now = time.monotonic()
            if now >= deadline:
                raise BaseTimeoutError(f"{what} within {timeout:g} s: node(s) {missing} (check wiring, bit rate, "
                                       f"node ids and that the ODrives are powered)")
            if resend is not None and now >= next_send:
                resend()
                next_send = now + every
            time.sleep(0.005)

    def start(self, timeout: float = 2.0, *, clear: bool = False) -> Base:
        """Wait for both axes, set velocity control and closed loop, start commanding zero. Returns self.

        ``clear=True`` clears the axes' errors first (else an axis that reports errors is an AxisError).

        Raises:
            BaseTimeoutError: an axis sent no heartbeat, or did not enter closed loop, within ``timeout``.
            AxisError: an axis reports errors. BusError: sending failed. NotRunningError: closed.
        """
        if self._mode == "closed":
            raise NotRunningError("this Base was closed; make a new one")
        if self._mode != "idle":
            return self
        self._mode = "starting"
        self._attach()
        try:
            began = time.monotonic()
            self._wait("no heartbeat", lambda: self._fresh_heartbeats(began), timeout)
            if clear:
                self._clear_and_wait(timeout)
            with self._lock:
                bad = [a for a in self._axes.values() if a.heartbeat and a.heartbeat.axis_error]
            if bad:
                a = bad[0]
                assert a.heartbeat is not None
                raise AxisError(f"axis {a.node_id} reports errors {cs.error_names(a.heartbeat.axis_error)}; "
                                f"start(clear=True) or clear_errors() to clear them", a.node_id,
                                a.heartbeat.axis_error, a.heartbeat.axis_state)
            self._enter_closed_loop(timeout)
            with self._lock:
                self._mode = "running"
                self._fault = None
                self._command, self._wheel_target = (0.0, 0.0), (0.0, 0.0)
                self._last_command = time.monotonic()
                self._odometry.reset()
            self._stop.clear()
            self._thread = threading.Thread(target=self._control, name="base-control", daemon=True)
            self._thread.start()
        except BaseException:
            self._mode = "idle"
            self._detach()
            raise
        return self

    def _fresh_heartbeats(self, since: float) -> tuple[bool, list[int]]:
        missing = [n for n, a in self._axes.items() if a.hb_time is None or a.hb_time < since]
        return not missing, missing

    def _configure(self) -> None:
        for n in self.node_ids:
            self._send_checked(cs.set_controller_mode(n, cs.ControlMode.VELOCITY_CONTROL, self._input_mode))
            self._send_checked(cs.set_input_vel(n, 0.0))
            self._send_checked(cs.set_axis_state(n, cs.AxisState.CLOSED_LOOP_CONTROL))

    def _enter_closed_loop(self, timeout: float) -> None:
        self._configure()

        def done() -> tuple[bool, list[int]]:
            missing = [n for n, a in self._axes.items()
                       if a.heartbeat is None or a.heartbeat.axis_state != cs.AxisState.CLOSED_LOOP_CONTROL]
            return not missing, missing

        # Requests are repeated until the heartbeats confirm: a lost frame must not hang start-up.
        self._wait("not in closed-loop control", done, timeout, resend=self._configure)

    def _clear_and_wait(self, timeout: float) -> None:
        began = time.monotonic()
        for n in self.node_ids:
            self._send_checked(cs.clear_errors(n))

        def done() -> tuple[bool, list[int]]:
            missing = [n for n, a in self._axes.items() if a.hb_time is None or a.hb_time <= began
                       or a.heartbeat is None or a.heartbeat.axis_error]
            return not missing, missing

        self._wait("errors not cleared", done, timeout,
                   resend=lambda: [self._send(cs.clear_errors(n)) for n in self.node_ids])

    def close(self) -> None:
        """Stop the control thread, command zero and idle, detach from the bus. Never raises; safe twice.
        The bus itself is left open (it is the caller's)."""
        if self._mode == "closed":
            return
        was = self._mode
        self._mode = "closed"
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)
        if was not in ("idle",):
            for _ in range(2):   # twice: a lost frame must not leave a wheel turning
                for n in self.node_ids:
                    self._send(cs.set_input_vel(n, 0.0))
                    self._send(cs.set_axis_state(n, cs.AxisState.IDLE))
        self._detach()

    def __enter__(self) -> Base:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<Base nodes={self.node_ids} {self._mode}>"

    # -- the control thread ------------------------------------------------------------------------

    def _latch(self, fault: BaseError, now: float, mode: Mode = "stopped") -> None:
        """Stop the base for a fault (call with the lock held)."""
        if self._mode == "running":
            self._mode = mode
        if self._fault is None or mode == "estop":
            self._fault = fault
        self._wheel_target = (0.0, 0.0)
        self._command = (0.0, 0.0)
        self._brake_until = now + _BRAKE_S
        self._idled = False
        self.fault_time = now

    def _check(self, now: float) -> None:
        """Heartbeats, axis errors and states, the command timeout (call with the lock held)."""
        if self._mode != "running":
            return
        timeout = self.config.heartbeat_timeout_s
        silent = tuple(n for n, a in self._axes.items() if a.hb_time is None or now - a.hb_time > timeout)
        if silent:
            self._latch(HeartbeatLostError(f"no heartbeat from axis node(s) {list(silent)} for more than "
                                           f"{timeout:g} s: the base was stopped", silent), now)
            return
        for n, a in self._axes.items():
            hb = a.heartbeat
            assert hb is not None
            if hb.axis_error or hb.axis_state != cs.AxisState.CLOSED_LOOP_CONTROL:
                try:
                    state = cs.AxisState(hb.axis_state).name
                except ValueError:
                    state = str(hb.axis_state)
                why = (f"errors {list(cs.error_names(hb.axis_error))}" if hb.axis_error
                       else f"left closed-loop control (state {state})")
                self._latch(AxisError(f"axis node {n} {why}: the base was stopped", n, hb.axis_error,
                                      hb.axis_state), now)
                return
        if self._failures >= _SEND_FAILURES:
            self._latch(BusError(f"{self._failures} CAN frames in a row could not be sent: the base was stopped"), now)
            return
        ct = self.config.command_timeout_s
        if ct is not None and now - self._last_command > ct:
            self._wheel_target, self._command = (0.0, 0.0), (0.0, 0.0)

    def _control(self) -> None:
        period = 1.0 / self.config.command_rate_hz
        next_tick = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                self._check(now)
                mode, target = self._mode, self._wheel_target
                brake = now < self._brake_until
                idle_now = mode in ("stopped", "estop") and not brake and not self._idled
                if idle_now:
                    self._idled = True
            if mode == "running" or (mode in ("stopped", "estop") and brake):
                for n, vel in zip(self.node_ids, target):
                    self._send(cs.set_input_vel(n, vel))
                if mode == "estop":
                    for n in self.node_ids:
                        self._send(cs.estop(n))
            elif idle_now:
                for _ in range(2):
                    for n in self.node_ids:
                        self._send(cs.set_axis_state(n, cs.AxisState.IDLE))
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -period:          # fell behind (a stall): do not burst to catch up
                next_tick = time.monotonic()
                delay = 0.0
            self._stop.wait(max(0.0, delay))

    # -- commands ----------------------------------------------------------------------------------

    def _raise_if_stopped(self) -> None:
        if self._mode == "estop":
            raise EstopError("the base is emergency-stopped: clear_errors() to drive again")
        if self._fault is not None:
            raise copy.copy(self._fault)
        if self._mode != "running":
            raise NotRunningError(f"the base is {self._mode}: start() it first" if self._mode != "closed"
                                  else "the base was closed")

    def set_velocity(self, v: float, omega: float) -> None:
        """Drive at ``v`` m/s forward and ``omega`` rad/s counter-clockwise. Holds until the next call
        (or ``command_timeout_s``). Wheel speeds over ``max_wheel_speed_mps`` are scaled down together.

        Raises:
            ValueError: not finite. HeartbeatLostError, AxisError, BusError: a fault stopped the base
            (latched until :meth:`clear_errors`). EstopError: after :meth:`estop`. NotRunningError.
        """
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"velocity must be finite, got v={v!r}, omega={omega!r}")
        left, right = self.drive.wheel_speeds(v, omega)
        limit = self.config.max_wheel_speed_mps
        if limit is not None:
            peak = max(abs(left), abs(right))
            if peak > limit:
                left, right = left * limit / peak, right * limit / peak
                v, omega = self.drive.body_velocity(left, right)
        target = self.drive.motor_turns_s(left, right)
        with self._lock:
            self._raise_if_stopped()
            self._command, self._wheel_target = (v, omega), target
            self._last_command = time.monotonic()
            # At once, not at the next tick; under the lock, so a fault latched by the control thread
            # cannot be followed by this command.
            for n, vel in zip(self.node_ids, target):
                self._send(cs.set_input_vel(n, vel))

    def stop(self) -> None:
        """``set_velocity(0, 0)``."""
        self.set_velocity(0.0, 0.0)

    def estop(self) -> None:
        """Emergency stop: Estop to every axis (they latch ESTOP_REQUESTED and go idle), zero velocity.
        Repeated by the control thread while braking, so one lost frame cannot leave an axis running.
        Never raises for a stopped base; ``set_velocity`` raises :class:`EstopError` until
        :meth:`clear_errors`."""
        now = time.monotonic()
        with self._lock:
            if self._mode in ("running", "stopped"):
                self._mode = "estop"
            self._latch(EstopError("the base is emergency-stopped: clear_errors() to drive again"), now, "estop")
        for n in self.node_ids:
            self._send(cs.estop(n))
            self._send(cs.set_input_vel(n, 0.0))

    def clear_errors(self, timeout: float = 2.0) -> None:
        """Clear the axes' errors and the latched fault, re-enter closed loop, command zero.

        Raises:
            BaseTimeoutError: an axis is still silent, keeps its errors, or does not enter closed loop.
            NotRunningError: before start() or after close().
        """
        if self._mode in ("idle", "closed"):
            raise NotRunningError(f"the base is {self._mode}: start() it first")
        with self._lock:
            self._wheel_target, self._command = (0.0, 0.0), (0.0, 0.0)
        began = time.monotonic()
        self._wait("no heartbeat", lambda: self._fresh_heartbeats(began), timeout)
        self._clear_and_wait(timeout)
        self._enter_closed_loop(timeout)
        with self._lock:
            self._mode = "running"
            self._fault = None
            self._last_command = time.monotonic()

    # -- state -------------------------------------------------------------------------------------

    def odometry(self) -> Odometry:
        """Dead-reckoned pose and velocity from the encoders. Never raises."""
        with self._lock:
            o = self._odometry
            vels = [self._axes[n].vel for n in self.node_ids]
            t = self._odo_time
            x, y, yaw, dist = o.x, o.y, o.yaw, o.distance
        if None in vels:
            v = omega = 0.0
        else:
            v, omega = self.drive.body_velocity(*self.drive.wheel_mps(vels[0], vels[1]))  # type: ignore[arg-type]
        return Odometry(x, y, yaw, v, omega, dist, t)

    def reset_odometry(self, x_m: float = 0.0, y_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        """Set the odometry pose; travel from now on is integrated from there."""
        with self._lock:
            self._odometry.reset(x_m, y_m, yaw_rad)

    def state(self) -> BaseState:
        """Mode, every axis, the latched fault and counters. Never raises."""
        now = time.monotonic()
        axes = []
        with self._lock:
            for side, n in enumerate(self.node_ids):
                a = self._axes[n]
                hb = a.heartbeat
                code = hb.axis_state if hb else 0
                try:
                    name = cs.AxisState(code).name
                except ValueError:
                    name = str(code)
                wheel = None
                if a.vel is not None:
                    wheel = self.drive.directions[side] * a.vel * self.drive.metres_per_motor_turn
                axes.append(AxisStatus(n, code, name, hb.axis_error if hb else 0,
                                       cs.error_names(hb.axis_error) if hb else (), bool(hb and hb.motor_error),
                                       bool(hb and hb.encoder_error), bool(hb and hb.controller_error),
                                       None if a.hb_time is None else now - a.hb_time, a.pos, a.vel, wheel))
            fault = None if self._fault is None else str(self._fault)
            return BaseState(self._mode, tuple(axes), fault, self._command, self._received, self._sent,
                             self._malformed, self._send_errors)
