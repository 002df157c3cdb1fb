"""Laser: SCIP 2.0 scans parsed per second, through the pty, the driver's CPU at 10 Hz, unplug latency.

``kinectd bench laser [--quick]`` prints one JSON line per figure.

parse: whole scan messages (the emulator's bytes for the laser_room scene, URG-04LX-UG01: 682 points,
       2137 bytes) through the driver's decoder and Scan construction, in memory; the figure to compare
       with the sensor's 10 scans/s (the target is at least 100 times that).
pty: scans per second read by ``laser.scans()`` from an unpaced emulator on a pty (the emulator's
     ray casting shares the process and its GIL, so this is a lower bound for the driver).
cpu: this process's CPU share while streaming the walk scene at 10 Hz, driver and emulator together.
unplug: streaming at 10 Hz, the emulator's pty is closed (a USB unplug as pyserial sees it): time until
        ``stream.read()`` raises ``DeviceGoneError`` in the reading thread, from the moment the port
        closed; and time for ``laser_driver.open`` (QT, flush, VV, PP) on a realtime emulator.
"""

from __future__ import annotations

import argparse
import statistics
import time

import laser_driver
from laser_driver.emulator import LaserEmulator
from laser_driver.emulator.models import MODELS
from laser_driver.emulator.sensor import Faults, ScanRequest, SensorCore
from laser_driver.emulator.world import load_laser_scene
from laser_driver.laser import Laser, ScanStream
from laser_driver.scan import ScanGeometry
from laser_driver.scip import parse_params, split_reply

from . import emit


def _messages(n: int) -> tuple[list[bytes], list[bytes]]:
    model = MODELS["URG-04LX-UG01"]
    scene = load_laser_scene("laser_room", 1)
    core = SensorCore(model, scene, 1, "H0000001", 0, Faults())
    req = ScanRequest("MD", model.amin, model.amax, 1)
    pp = core.handle("PP", 0, scene.robot)[0]
    return [core.scan_message(req, i, scene.robot)[0] for i in range(n)], [pp]


def bench_parse(n: int, repeat: int) -> None:
    messages, (pp,) = _messages(n)
    laser = Laser("bench")
    laser.params = parse_params(split_reply(pp).lines)
    p = laser.params
    geometry = ScanGeometry.of(p, p.amin, p.amax, 1, 3)
    stream = ScanStream(laser, "MD0044072501000", geometry, 0, 0, 4, "drop_oldest")
    rates = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for block in messages:
            scan = stream._handle(block)
        rates.append(n / (time.perf_counter() - t0))
    assert scan is not None and len(scan) == 682 and laser.stats.scans_dropped == 0
    rate = statistics.median(rates)
    emit("laser", "scans_per_s_parsed", rate, unit="scans/s", points=682, bytes_per_scan=len(messages[0]),
         repeat=repeat, times_sensor_rate=round(rate / 10.0, 1), target=1000)
    emit("laser", "parse_us_per_scan", 1e6 / rate, unit="us")


def bench_pty(n: int, repeat: int) -> None:
    rates = []
    for r in range(repeat):
        with LaserEmulator("laser_room", seed=r + 1) as emu, laser_driver.open(emu.port) as laser:
            with laser.scans(overflow="block", maxsize=16) as stream:
                stream.read(2.0)
                t0 = time.perf_counter()
                for _ in range(n):
                    stream.read(2.0)
                rates.append(n / (time.perf_counter() - t0))
    emit("laser", "scans_per_s_through_pty", statistics.median(rates), unit="scans/s", scans=n, repeat=repeat,
         note="unpaced emulator in the same process (its ray casting included)")


def bench_cpu(seconds: float) -> None:
    with LaserEmulator("walk", seed=1, pace="realtime") as emu, laser_driver.open(emu.port) as laser:
        with laser.scans() as stream:
            stream.read(2.0)
            c0, t0, n = time.process_time(), time.perf_counter(), 0
            while time.perf_counter() - t0 < seconds:
                stream.read(2.0)
                n += 1
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    emit("laser", "cpu_share_at_10hz", 100 * cpu / wall, unit="% of a core", scans=n, seconds=round(wall, 1),
         note="driver and emulator (walk scene) in one process")


def bench_unplug(trials: int) -> None:
    noticed, opened = [], []
    for r in range(trials):
        with LaserEmulator("laser_room", seed=r + 1, pace="realtime") as emu:
            t0 = time.perf_counter()
            laser = laser_driver.open(emu.port)
            opened.append(time.perf_counter() - t0)
            stream = laser.scans()
            stream.read(2.0)
            time.sleep(0.03 + 0.01 * r)              # at various points of the 100 ms scan period
            # Stop the emulator's thread first, so the instant the port closes is the one measured.
            emu._closing = True
            emu._thread.join(2.0)
            t0 = time.perf_counter()
            emu._close_fds()
            try:
                while True:
                    stream.read(2.0)
            except laser_driver.DeviceGoneError:
                noticed.append(time.perf_counter() - t0)
            laser.close()
    emit("laser", "unplug_noticed_s", statistics.median(noticed), unit="s", max=round(max(noticed), 4),
         trials=len(noticed), note="pty closed -> DeviceGoneError from stream.read() (10 Hz stream)")
    emit("laser", "open_s", statistics.median(opened), unit="s", max=round(max(opened), 4), trials=trials,
         note="QT, flush, VV, PP on a realtime emulator")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke check)")


def run(args: argparse.Namespace) -> int:
    q = args.quick
    bench_parse(300 if q else 2000, 3 if q else 7)
    bench_pty(200 if q else 1000, 1 if q else 3)
    bench_cpu(2.0 if q else 10.0)
    bench_unplug(3 if q else 10)
    return 0
