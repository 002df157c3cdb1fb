"""Base: CAN frames handled per second, the stop time after a lost heartbeat, the step response, odometry.

``kinectd bench base [--quick]`` prints one JSON line per figure. Everything runs on python-can's
``virtual`` bus against the emulated ODrive axes (base_driver.emulator), on the monotonic clock.

frames: encoder-estimate frames flooded onto the bus from another bus; how many per second the base's
        listener (python-can's Notifier thread + decoding + odometry) takes in.
heartbeat_stop: driving at 0.5 m/s, one axis stops sending heartbeats (timeout 0.5 s, the default):
        time until the driver stops the base (fault latched, zero commanded), and until both wheels
        are below 2 cm/s (true speeds).
step: 0 -> 0.5 m/s: 10-90 % rise time, settling into 5 %, overshoot (true speed; wheel time constant
      0.15 s in the emulator) and the driver's odometry speed after 1 s.
square: a 1 m x 1 m square (4 m) with 1 % of frames lost both ways: odometry error / path length.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import struct
import threading
import time

import can
from base_driver import Base
from base_driver.emulator import BaseEmulator

from . import emit

_channels = itertools.count()


def _channel(name: str) -> str:
    return f"bench-base-{name}-{next(_channels)}"


def _geometry(emu: BaseEmulator) -> dict:
    return {"wheel_radius_m": emu.wheel_radius_m, "track_m": emu.track_m}


def _send_all(bus: can.BusABC, frames: list[can.Message]) -> None:
    for m in frames:
        bus.send(m)


def bench_frames(n: int, repeat: int) -> None:
    rates = []
    for _ in range(repeat):
        ch = _channel("frames")
        with BaseEmulator(channel=ch) as emu, can.Bus(interface="virtual", channel=ch) as bus, \
                can.Bus(interface="virtual", channel=ch) as flood, Base(bus, **_geometry(emu)) as base:
            frames = [can.Message(arbitration_id=0 << 5 | 0x09, data=struct.pack("<ff", i * 1e-4, 0.0),
                                  is_extended_id=False) for i in range(n)]
            before = base.state().frames_received
            t0 = time.perf_counter()
            sender = threading.Thread(target=_send_all, args=(flood, frames))
            sender.start()
            while base.state().frames_received - before < n:
                time.sleep(0.001)
                if time.perf_counter() - t0 > 60:
                    break
            rates.append((base.state().frames_received - before) / (time.perf_counter() - t0))
            sender.join()
    emit("base", "can_frames_per_s_handled", statistics.median(rates), unit="frames/s", frames=n, repeat=repeat,
         normal_load=220, note="encoder estimates through the Notifier thread, decoding and odometry; "
                               "the emulator's own 220 frames/s included")


def bench_heartbeat_stop(trials: int) -> None:
    detect, stopped = [], []
    for _ in range(trials):
        ch = _channel("hb")
        with BaseEmulator(channel=ch) as emu, can.Bus(interface="virtual", channel=ch) as bus, \
                Base(bus, **_geometry(emu)) as base:
            base.set_velocity(0.5, 0.0)
            time.sleep(0.8)
            t0 = time.monotonic()
            emu.stop_heartbeats(1)
            while base.fault_time is None and time.monotonic() - t0 < 5:
                time.sleep(0.002)
            while max(map(abs, emu.wheel_speeds())) >= 0.02 and time.monotonic() - t0 < 5:
                time.sleep(0.002)
            if base.fault_time is not None:
                detect.append(base.fault_time - t0)
            stopped.append(time.monotonic() - t0)
    emit("base", "heartbeat_loss_detect_s", statistics.median(detect), unit="s", max=round(max(detect), 3),
         trials=trials, heartbeat_timeout_s=0.5, heartbeat_period_s=0.1)
    emit("base", "heartbeat_loss_stopped_s", statistics.median(stopped), unit="s", max=round(max(stopped), 3),
         trials=trials, from_mps=0.5, below_mps=0.02)


def bench_step(trials: int) -> None:
    rise, settle, overshoot, odo = [], [], [], []
    for _ in range(trials):
        ch = _channel("step")
        with BaseEmulator(channel=ch) as emu, can.Bus(interface="virtual", channel=ch) as bus, \
                Base(bus, **_geometry(emu)) as base:
            time.sleep(0.2)
            samples = []
            t0 = time.monotonic()
            base.set_velocity(0.5, 0.0)
            while (t := time.monotonic() - t0) < 1.5:
                samples.append((t, emu.true_pose().v_mps))
                if len(samples) == 1 or t < 1.0:
                    odo_v = base.odometry().v_mps
                time.sleep(0.002)
            t10 = next(t for t, v in samples if v >= 0.05)
            t90 = next(t for t, v in samples if v >= 0.45)
            outside = [t for t, v in samples if abs(v - 0.5) > 0.025]
            rise.append(t90 - t10)
            settle.append(outside[-1] if outside else 0.0)
            overshoot.append(max(0.0, max(v for _, v in samples) - 0.5) / 0.5 * 100)
            odo.append(odo_v)
    emit("base", "step_rise_10_90_s", statistics.median(rise), unit="s", trials=trials, target_mps=0.5,
         first_order_tau_s=0.15, ideal=round(0.15 * math.log(9), 3))
    emit("base", "step_settle_5pct_s", statistics.median(settle), unit="s", trials=trials)
    emit("base", "step_overshoot_pct", statistics.median(overshoot), unit="%", trials=trials)
    emit("base", "odometry_speed_after_1s", statistics.median(odo), unit="m/s", commanded=0.5)


def bench_square(runs: int) -> None:
    errors = []
    for r in range(runs):
        ch = _channel("square")
        with BaseEmulator(channel=ch, drop=0.01, seed=r + 1) as emu, \
                can.Bus(interface="virtual", channel=ch) as bus, Base(bus, **_geometry(emu)) as base:
            time.sleep(0.2)
            base.reset_odometry()
            p0 = emu.true_pose()
            for _ in range(4):
                base.set_velocity(1.0, 0.0)
                time.sleep(1.0)
                base.set_velocity(0.0, (math.pi / 2) / 0.8)
                time.sleep(0.8)
            base.stop()
            time.sleep(0.6)
            o, p = base.odometry(), emu.true_pose()
            dx, dy = p.x_m - p0.x_m, p.y_m - p0.y_m
            c, s = math.cos(-p0.yaw_rad), math.sin(-p0.yaw_rad)
            x, y = c * dx - s * dy, s * dx + c * dy
            errors.append(math.hypot(o.x_m - x, o.y_m - y) / (p.distance_m - p0.distance_m) * 100)
    emit("base", "square_odometry_error_pct_of_path", statistics.median(errors), unit="%", max=round(max(errors), 3),
         runs=runs, path_m=4.0, dropped_frames_pct=1.0, limit=2.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke check)")


def run(args: argparse.Namespace) -> int:
    q = args.quick
    bench_frames(5000 if q else 50000, 1 if q else 3)
    bench_heartbeat_stop(2 if q else 7)
    bench_step(1 if q else 5)
    bench_square(1 if q else 3)
    return 0
