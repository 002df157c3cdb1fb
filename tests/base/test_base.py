"""The base driver through python-can's virtual bus against two emulated ODrive axes (no mocks)."""

from __future__ import annotations

import math
import time

import can
import numpy as np
import pytest
from base_driver import (
    AxisError,
    Base,
    BaseConfig,
    BaseTimeoutError,
    EstopError,
    HeartbeatLostError,
    NotRunningError,
)
from base_driver.emulator import BaseEmulator

from .conftest import geometry


def wait_until(condition, timeout: float, step: float = 0.01) -> float:
    """Seconds until condition() holds (fails after timeout)."""
    t0 = time.monotonic()
    while not condition():
        assert time.monotonic() - t0 < timeout, "condition not reached in time"
        time.sleep(step)
    return time.monotonic() - t0


def relative(p, p0) -> tuple[float, float, float]:
    """True pose p in the frame of true pose p0 (where the odometry was reset)."""
    dx, dy = p.x_m - p0.x_m, p.y_m - p0.y_m
    c, s = math.cos(-p0.yaw_rad), math.sin(-p0.yaw_rad)
    return c * dx - s * dy, s * dx + c * dy, p.yaw_rad - p0.yaw_rad


def test_reaches_half_a_metre_per_second_within_5_percent_after_1_s(make_emu, bus):
    emu = make_emu()
    with Base(bus, node_ids=(0, 1), **geometry(emu)) as base:
        base.set_velocity(0.5, 0.0)
        time.sleep(1.0)
        odo, truth = base.odometry(), emu.true_pose()
        assert truth.v_mps == pytest.approx(0.5, rel=0.05)
        assert odo.v_mps == pytest.approx(0.5, rel=0.05)
        assert all(w == pytest.approx(0.5, rel=0.05) for w in emu.wheel_speeds())
        assert abs(truth.omega_rps) < 0.01 and odo.x_m == pytest.approx(truth.x_m, abs=0.01)
        state = base.state()
        assert state.mode == "running" and all(a.state_name == "CLOSED_LOOP_CONTROL" for a in state.axes)
        assert state.command == (0.5, 0.0) and state.malformed == 0


def test_square_path_with_dropped_frames_odometry_within_2_percent(make_emu, bus):
    """A 1 m x 1 m square (4 m of path) driven by time, 1 % of all CAN frames lost both ways."""
    emu = make_emu(drop=0.01, seed=3)
    with Base(bus, **geometry(emu)) as base:
        time.sleep(0.2)
        base.reset_odometry()
        start = emu.true_pose()
        for _ in range(4):
            base.set_velocity(1.0, 0.0)
            time.sleep(1.0)
            base.set_velocity(0.0, (math.pi / 2) / 0.8)
            time.sleep(0.8)
        base.stop()
        time.sleep(0.6)
        odo, truth = base.odometry(), emu.true_pose()
    x, y, yaw = relative(truth, start)
    path = truth.distance_m - start.distance_m
    assert path == pytest.approx(4.0, rel=0.05) and emu.frames_dropped > 10
    assert math.hypot(odo.x_m - x, odo.y_m - y) < 0.02 * path
    assert abs(odo.yaw_rad - yaw) < math.radians(2)


def test_a_stopped_heartbeat_stops_the_base(make_emu, bus):
    emu = make_emu()
    with Base(bus, heartbeat_timeout_s=0.3, **geometry(emu)) as base:
        base.set_velocity(0.5, 0.0)
        time.sleep(0.8)
        t0 = time.monotonic()
        emu.stop_heartbeats(1)
        detected = wait_until(lambda: base.state().mode == "stopped", 2.0)
        stopped = wait_until(lambda: max(map(abs, emu.wheel_speeds())) < 0.02, 3.0) + detected
        assert detected < 1.0 and stopped < 2.0          # heartbeat 0.1 s, timeout 0.3 s, tau 0.15 s
        assert base.fault_time is not None and base.fault_time - t0 < 1.0
        with pytest.raises(HeartbeatLostError) as info:
            base.set_velocity(0.5, 0.0)
        assert info.value.node_ids == (1,) and isinstance(info.value, ConnectionError)
        wait_until(lambda: emu.axis(0).state == 1 and emu.axis(1).state == 1, 2.0)   # then idle
        emu.resume_heartbeats(1)
        base.clear_errors()
        base.set_velocity(0.3, 0.0)
        wait_until(lambda: emu.true_pose().v_mps > 0.25, 2.0)


def test_the_control_thread_feeds_the_watchdogs(make_emu, bus):
    """With the axes' watchdogs on (0.3 s), a base left alone for 1.5 s (no set_velocity) stays in
    closed loop because the control thread resends each velocity at command_rate_hz; at 2 Hz (slower
    than the watchdog) the same axes trip, so it is the feeding that keeps them alive."""
    emu = make_emu(watchdog_s=0.3)
    with Base(bus, **geometry(emu)) as base:
        base.set_velocity(0.3, 0.0)
        before = emu.frames_received
        time.sleep(1.5)
        fed = emu.frames_received - before
        assert all(emu.axis(n).state == 8 and emu.axis(n).error == 0 for n in (0, 1))
        assert base.state().mode == "running" and emu.true_pose().v_mps == pytest.approx(0.3, rel=0.05)
        assert fed > 2 * 1.5 * 50 * 0.5            # both axes at 50 Hz, with a generous margin for load
    emu = make_emu(watchdog_s=0.3, channel=f"{emu.channel}-slow")
    with can.Bus(interface="virtual", channel=emu.channel) as slow_bus, \
            Base(slow_bus, command_rate_hz=2.0, **geometry(emu)) as base:
        base.set_velocity(0.3, 0.0)
        wait_until(lambda: base.state().mode == "stopped", 3.0)
        assert any(emu.axis(n).error & 0x800 for n in (0, 1))        # WATCHDOG_TIMER_EXPIRED
        with pytest.raises(AxisError, match="WATCHDOG_TIMER_EXPIRED"):
            base.set_velocity(0.3, 0.0)


def test_cut_wires_stop_the_axis_on_its_own_watchdog(make_emu, bus):
    emu = make_emu(watchdog_s=0.3)
    with Base(bus, **geometry(emu)) as base:
        base.set_velocity(0.5, 0.0)
        time.sleep(0.6)
        emu.disconnect(0)                 # the left axis hears nothing and says nothing
        wait_until(lambda: emu.axis(0).state == 1, 1.0)
        assert emu.axis(0).error & 0x800                  # WATCHDOG_TIMER_EXPIRED
        wait_until(lambda: base.state().mode == "stopped", 2.0)
        wait_until(lambda: max(map(abs, emu.wheel_speeds())) < 0.02, 3.0)
        with pytest.raises(HeartbeatLostError):
            base.set_velocity(0.1, 0.0)


def test_an_axis_error_stops_both_wheels(make_emu, bus):
    emu = make_emu()
    with Base(bus, **geometry(emu)) as base:
        base.set_velocity(0.4, 0.5)
        time.sleep(0.5)
        emu.inject_error(1)               # MOTOR_FAILED on the right axis
        wait_until(lambda: base.state().mode == "stopped", 1.0)
        with pytest.raises(AxisError) as info:
            base.set_velocity(0.4, 0.0)
        assert info.value.node_id == 1 and info.value.axis_error == 0x40 and "MOTOR_FAILED" in str(info.value)
        wait_until(lambda: max(map(abs, emu.wheel_speeds())) < 0.02, 2.0)
        assert base.state().axes[1].motor_error
        base.clear_errors()
        assert base.state().mode == "running" and emu.axis(1).error == 0


def test_estop_and_clear_errors(make_emu, bus):
    emu = make_emu()
    with Base(bus, **geometry(emu)) as base:
        base.set_velocity(0.5, 0.0)
        time.sleep(0.4)
        base.estop()
        wait_until(lambda: all(emu.axis(n).error & 0x4000 for n in (0, 1)), 1.0)   # ESTOP_REQUESTED
        with pytest.raises(EstopError):
            base.set_velocity(0.1, 0.0)
        assert base.state().mode == "estop"
        wait_until(lambda: max(map(abs, emu.wheel_speeds())) < 0.02, 2.0)
        base.clear_errors()
        base.set_velocity(-0.2, 0.0)
        wait_until(lambda: emu.true_pose().v_mps < -0.15, 2.0)


def test_start_needs_heartbeats_and_clean_axes(make_emu, bus, channel):
    with pytest.raises(BaseTimeoutError, match="node"):
        Base(bus, wheel_radius_m=0.05, track_m=0.3).start(timeout=0.3)    # nobody on the bus
    emu = make_emu()
    emu.inject_error(0, 0x100)
    base = Base(bus, **geometry(emu))
    with pytest.raises(AxisError, match="ENCODER_FAILED"):
        base.start()
    base.start(clear=True)
    assert base.state().mode == "running"
    base.close()
    base.close()                                           # safe twice
    with pytest.raises(NotRunningError):
        base.set_velocity(0.1, 0.0)
    assert emu.axis(0).state == 1 and emu.axis(1).state == 1      # close() leaves the axes idle


def test_limits_and_the_command_timeout(make_emu, bus):
    emu = make_emu()
    with Base(bus, max_wheel_speed_mps=0.4, command_timeout_s=0.3, **geometry(emu)) as base:
        base.set_velocity(1.0, 1.0)                        # wheels 0.85 and 1.15 m/s: scaled to 0.4 max
        v, omega = base.state().command
        assert max(abs(w) for w in base.drive.wheel_speeds(v, omega)) == pytest.approx(0.4)
        assert omega / v == pytest.approx(1.0)             # the curvature is kept
        time.sleep(0.25)
        assert emu.true_pose().v_mps > 0.1
        wait_until(lambda: abs(emu.true_pose().v_mps) < 0.02, 2.0)   # no new command: slowed to 0
        assert base.state().mode == "running"
    with pytest.raises(ValueError):
        BaseConfig.from_mapping({"wheel_radius_m": 0.05, "track_m": 0.3, "track": 0.3})
    with pytest.raises(ValueError):
        BaseConfig.from_mapping({"wheel_radius_m": 0.05})
    assert BaseConfig.from_mapping({"wheel_radius_m": 0.05, "track_m": 0.3}).node_ids == (0, 1)
    with pytest.raises(ValueError):
        Base(bus, node_ids=(1, 1), wheel_radius_m=0.05, track_m=0.3)


def test_other_nodes_extended_ids_and_bad_frames_are_ignored(make_emu, bus, channel):
    emu = make_emu(node_ids=(4, 5))
    with can.Bus(interface="virtual", channel=channel) as other:
        with Base(bus, node_ids=(4, 5), **geometry(emu)) as base:
            other.send(can.Message(arbitration_id=4 << 5 | 0x09, data=b"\0" * 7, is_extended_id=False))
            other.send(can.Message(arbitration_id=4 << 5 | 0x01, data=b"\0" * 8, is_extended_id=True))
            other.send(can.Message(arbitration_id=0 << 5 | 0x01, data=b"\0" * 8, is_extended_id=False))
            base.set_velocity(0.2, 0.0)
            time.sleep(0.3)
            state = base.state()
            assert state.malformed == 1 and state.mode == "running" and emu.true_pose().v_mps > 0.1


def test_an_existing_notifier_is_shared(make_emu, bus):
    emu = make_emu()
    seen = []
    with can.Notifier(bus, [seen.append], timeout=0.05):
        with Base(bus, **geometry(emu)) as base:
            base.set_velocity(0.2, 0.0)
            time.sleep(0.2)
            assert base.odometry().v_mps > 0.05
        assert len(seen) > 10                    # the user's listener kept getting frames


def test_the_emulator_moves_the_scene_for_the_laser(make_emu, bus):
    """The base emulator drives a laser emulator's robot pose: facing the left wall of laser_room
    (y = 2.5 m) and driving 0.5 m toward it shortens the laser's range by as much (the loop closed in
    simulation)."""
    import laser_driver
    from laser_driver.emulator import LaserEmulator

    with LaserEmulator("laser_room", seed=2) as laser_emu:
        emu = make_emu(pose=(0.0, 0.0, 90.0), pose_sink=laser_emu.set_robot_pose)
        with laser_driver.open(laser_emu.port) as laser, Base(bus, **geometry(emu)) as base:
            def ahead() -> float:
                scan = laser.scan_once()
                return float(np.nanmean(scan.ranges_m[np.abs(scan.angles_rad) < 0.05]))
            wait_until(lambda: laser_emu.robot_pose[2] == pytest.approx(90.0), 1.0)
            before = ahead()
            assert before == pytest.approx(2.5 - 0.12, abs=0.05)
            base.set_velocity(0.5, 0.0)
            time.sleep(1.0)
            base.stop()
            wait_until(lambda: abs(emu.true_pose().v_mps) < 0.005, 2.0)
            time.sleep(0.1)
            truth = emu.true_pose()
            assert 0.4 < truth.y_m < 0.65 and laser_emu.robot_pose[1] == pytest.approx(truth.y_m, abs=0.01)
            assert before - ahead() == pytest.approx(truth.y_m, abs=0.05)


def test_emulator_rejects_bad_arguments(channel):
    for kwargs in ({"node_ids": (1, 1)}, {"tau_s": 0}, {"drop": 2.0}):
        with pytest.raises(ValueError):
            BaseEmulator(channel=channel, **kwargs)


def test_emulator_wheels_are_first_order_and_encoders_quantized(make_emu, bus, channel):
    """The emulator's model as the issue fixes it: a first-order wheel response with τ = 0.15 s, and
    encoder positions in steps of 1/8192 turn (read off the bus as the driver sees them)."""
    emu = make_emu()
    positions = []
    with can.Bus(interface="virtual", channel=channel) as spy:
        with Base(bus, **geometry(emu)) as base:
            while spy.recv(timeout=0.0) is not None:      # what came before the step
                pass
            samples = []
            base.set_velocity(0.5, 0.0)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.8:
                samples.append((time.monotonic(), emu.true_pose().v_mps))
                msg = spy.recv(timeout=0.002)
                while msg is not None:
                    if msg.arbitration_id == 0 << 5 | 0x09 and len(msg.data) == 8:
                        positions.append(np.frombuffer(bytes(msg.data[:4]), "<f4")[0])
                    msg = spy.recv(timeout=0.0)
    t = np.array([s[0] for s in samples])
    v = np.array([s[1] for s in samples])
    rising = (v > 0.1) & (v < 0.45)
    assert rising.sum() > 20
    slope = np.polyfit(t[rising], np.log(0.5 - v[rising]), 1)[0]     # ln(v∞ − v) falls at 1/τ
    assert -1.0 / slope == pytest.approx(0.15, rel=0.15)
    assert v[-1] == pytest.approx(0.5, rel=0.02)
    counts = np.asarray(positions, dtype=np.float64) * 8192
    assert len(counts) > 30 and np.array_equal(counts, np.round(counts)) and np.ptp(counts) > 4096      # over half a turn
