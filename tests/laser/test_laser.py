"""The driver through its real I/O path: pyserial opening the emulator's pty slave."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import laser_driver
import numpy as np
import pytest
from laser_driver import (
    CommandError,
    DeviceGoneError,
    DeviceNotFoundError,
    LaserConfig,
    LaserTimeoutError,
    PortBusyError,
    PortNotFoundError,
    StreamClosedError,
)
from laser_driver.emulator import Faults, LaserEmulator
from laser_driver.ids import find_ports


def matches(scan, emu) -> bool:
    return np.array_equal(scan.values, emu.sent(emu.index_of(scan.timestamp_ms)).values)


def test_open_reads_version_and_parameters(emu):
    with laser_driver.open(emu.port) as laser:
        assert laser.version.serial == emu.serial and laser.version.protocol == "SCIP 2.0"
        p = laser.params
        assert (p.dmin_mm, p.dmax_mm, p.amin, p.amax, p.afrt, p.ares, p.scan_rpm) == (20, 5600, 44, 725, 384, 1024, 600)
        status = laser.status()
        assert status.laser_on is False and status.status == "Sensor works well." and status.time_ms is not None
        laser.laser_on()
        laser.laser_on()                 # "already on" (02) is success
        assert laser.status().laser_on is True
        laser.laser_off()
        assert laser.status().laser_on is False


def test_streamed_scans_equal_what_the_emulator_sent(emu):
    with laser_driver.open(emu.port) as laser, laser.scans(overflow="block") as stream:
        scans = [stream.read(2.0) for _ in range(40)]
    assert all(matches(s, emu) for s in scans)
    first = scans[0]
    assert len(first) == 682 and first.angles_rad.dtype == np.float32
    assert first.angles_rad[0] == pytest.approx(np.radians(-119.53), abs=1e-4)
    assert first.angles_rad[-1] == pytest.approx(np.radians(119.88), abs=1e-4)
    # consecutive revolutions, 100 ms apart on the sensor's clock
    assert np.diff([s.timestamp_ms for s in scans]).tolist() == [100] * 39
    valid = first.valid
    assert np.allclose(first.ranges_m[valid], first.values[valid] / 1000.0)
    assert np.isnan(first.ranges_m[~valid]).all() and (first.errors[valid] == -1).all()
    assert (first.errors[~valid] == first.values[~valid].astype(np.int32)).all()
    assert laser.stats.scans_dropped == 0 and laser.stats.unexpected == 0


def test_ranges_see_the_room_where_it_is(emu):
    """laser_room: the wall ahead is at x = 5 m, the scanner 0.12 m ahead of the base centre."""
    with laser_driver.open(emu.port) as laser:
        scan = laser.scan_once()
    ahead = np.argmin(np.abs(scan.angles_rad))
    window = scan.ranges_m[ahead - 3 : ahead + 4]
    person_or_wall = np.nanmax(window)
    assert person_or_wall == pytest.approx(4.88, abs=0.1)
    xy = scan.points_xy()
    assert xy.shape[1] == 2 and np.all(np.abs(xy[:, 1]) < 2.5 + 0.25)   # the side walls, with noise


def test_two_character_encoding_cluster_and_interval(emu):
    with laser_driver.open(emu.port) as laser:
        with laser.scans(first_step=100, last_step=600, cluster=3, interval=1, chars=2, overflow="block") as stream:
            scans = [stream.read(2.0) for _ in range(5)]
        assert all(len(s) == 167 for s in scans)          # ceil(501 / 3)
        assert np.diff([s.timestamp_ms for s in scans]).tolist() == [200] * 4     # every other revolution
        assert all(matches(s, emu) for s in scans) and all(int(s.values.max()) <= 4095 for s in scans)
        assert laser.stats.scans_missed == 0
        with laser.scans(count=3, overflow="block") as stream:
            got = list(stream)
        assert len(got) == 3 and all(matches(s, emu) for s in got)
        with pytest.raises(StreamClosedError):
            stream.read(0.5)


def test_bad_parameters_and_refused_commands(emu):
    with laser_driver.open(emu.port) as laser:
        with pytest.raises(ValueError):
            laser.scans(first_step=10, last_step=800)
        with pytest.raises(ValueError):
            laser.scans(overflow="newest")
        with pytest.raises(CommandError) as info:
            laser._command("MD0044072501", 1.0)           # too short: "insufficient parameters"
        assert info.value.status == "0C"
        with pytest.raises(CommandError) as info:
            laser._command("XX", 1.0)
        assert info.value.status == "0E" and "undefined" in str(info.value)
        with laser.scans():
            with pytest.raises(laser_driver.LaserError, match="stream is running"):
                laser.status()
            with pytest.raises(laser_driver.LaserError):
                laser.scans()
        assert laser.status().status                       # after the stream: commands work again


@pytest.mark.parametrize("pace", ["unpaced", "realtime"])
def test_a_stream_left_running_is_stopped_at_open(make_emu, pace):
    """QT at open: the stream stops, the scans already in the pty (and those still in flight behind
    them, which arrive before the QT echo) are discarded, and VV/PP answer cleanly."""
    emu = make_emu("laser_room", seed=4, stale_stream=True, pace=pace)
    wait = time.monotonic() + 5.0
    while len(emu.history()) < 3 and time.monotonic() < wait:   # the sensor is streaming to nobody
        time.sleep(0.02)
    stale = max(r.index for r in emu.history())
    with laser_driver.open(emu.port) as laser:
        assert laser.params.amax == 725 and laser.version.serial == emu.serial
        assert not emu.streaming
        assert laser.stats.unexpected == 0 and laser.stats.checksum_errors == 0
        with laser.scans(overflow="block") as stream:
            scan = stream.read(2.0)
        assert matches(scan, emu) and emu.index_of(scan.timestamp_ms) > stale
        assert laser.stats.scans_dropped == 0


def test_a_classic_sensor_is_switched_to_scip2(make_emu):
    emu = make_emu("laser_room", protocol="1.1")
    with laser_driver.open(emu.port) as laser:
        assert laser.version.protocol == "SCIP 2.0"


def test_iteration_without_with_stops_the_stream_on_break(emu):
    with laser_driver.open(emu.port) as laser:
        for n, _scan in enumerate(laser.scans()):
            if n == 3:
                break
        assert laser.status().measuring_mode == "IDLE"   # the stream was stopped (QT)


def test_drop_oldest_keeps_the_latest_scans(emu):
    with laser_driver.open(emu.port) as laser, laser.scans(maxsize=2) as stream:
        time.sleep(0.3)
        stream.read(1.0)
        assert laser.stats.overflowed > 0


def test_timer_wrap_is_unwrapped(make_emu):
    emu = make_emu("laser_room", timer_start_ms=(1 << 24) - 450)
    with laser_driver.open(emu.port) as laser, laser.scans(overflow="block") as stream:
        scans = [stream.read(2.0) for _ in range(10)]
    ts = [s.timestamp_ms for s in scans]
    assert np.diff(ts).tolist() == [100] * 9 and ts[-1] > 1 << 24
    assert all(matches(s, emu) for s in scans)


def test_reset_restarts_the_timer_without_a_jump(make_emu):
    emu = make_emu("laser_room", seed=3, timer_start_ms=5_000_000)
    with laser_driver.open(emu.port) as laser:
        laser.laser_on()
        before = laser.scan_once().timestamp_ms
        assert laser.status().time_ms >= 5_000_000 and laser.status().laser_on is True
        laser.reset()
        status = laser.status()
        assert status.laser_on is False and status.time_ms < 1000      # RS: laser off, the timer from 0
        after = laser.scan_once().timestamp_ms
        assert before <= after < before + 1000     # unpaced: no time passed between the two
        with laser.scans(overflow="block") as stream:
            scans = [stream.read(2.0) for _ in range(3)]
    # the sensor's own timestamps restarted near 0; the driver's carried on from where they were
    since_reset = [r for r in emu.history() if r.timestamp_ms < 5_000_000]
    assert since_reset[0].timestamp_ms < 1000 and since_reset[0].chars == 3     # the GD after RS
    assert np.diff([s.timestamp_ms for s in scans]).tolist() == [100, 100] and scans[0].timestamp_ms > after
    for scan, record in zip(scans, since_reset[1:4]):
        assert np.array_equal(scan.values, emu.sent(record.index).values)


def test_a_short_stall_is_ridden_out_a_long_one_times_out(make_emu):
    emu = make_emu("laser_room", faults=Faults(stall=0.2, stall_ms=100, seed=2))
    with laser_driver.open(emu.port) as laser, laser.scans(overflow="block") as stream:
        scans = [stream.read(1.0) for _ in range(20)]
    assert emu.stats.stalls > 0 and all(matches(s, emu) for s in scans)
    emu = make_emu("laser_room", faults=Faults(stall=1.0, stall_ms=800, seed=2))
    with laser_driver.open(emu.port) as laser, laser.scans() as stream:
        with pytest.raises(LaserTimeoutError):
            stream.read(0.5)


def test_unplug_while_streaming_raises_device_gone(make_emu):
    emu = make_emu("laser_room", pace="realtime")
    laser = laser_driver.open(emu.port)
    stream = laser.scans()
    stream.read(1.0)
    threading.Timer(0.15, emu.unplug).start()
    t0 = time.monotonic()
    with pytest.raises(DeviceGoneError):
        while True:
            stream.read(1.0)
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(DeviceGoneError):
        stream.read(0.1)                      # and every later read
    with pytest.raises(DeviceGoneError):
        laser.status()
    laser.close()
    laser.close()                             # never raises, safe twice


def test_unplug_by_fault_and_at_open(make_emu):
    emu = make_emu("laser_room", faults=Faults(unplug_at_s=2.0))
    with laser_driver.open(emu.port) as laser, laser.scans(overflow="block") as stream:
        got = 0
        with pytest.raises(DeviceGoneError):
            while True:
                stream.read(1.0)
                got += 1
        # 2 s of emulated time at 10 scans/s; what was still in the pty when it vanished is lost, as on
        # a real unplug
        assert len(emu.history()) == 20 and 1 <= got <= 20
    emu = make_emu("laser_room")
    port = emu.port
    emu.unplug()
    with pytest.raises(PortNotFoundError):
        laser_driver.open(port)


def test_a_busy_port_is_a_clear_error(emu):
    with laser_driver.open(emu.port):
        with pytest.raises(PortBusyError) as info:
            laser_driver.open(emu.port)
        assert isinstance(info.value, OSError) and "another process" in str(info.value)
        assert "ModemManager" in str(info.value)
    with laser_driver.open(emu.port) as laser:          # free again once closed
        assert laser.status().status


def test_a_port_held_by_another_process_is_a_clear_error(emu):
    code = ("import sys, time, serial\n"
            "s = serial.Serial(sys.argv[1], exclusive=True)\n"
            "print('held', flush=True)\n"
            "time.sleep(30)\n")
    holder = subprocess.Popen([sys.executable, "-c", code, emu.port], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(PortBusyError, match="in use by another process"):
            laser_driver.open(emu.port)
    finally:
        holder.kill()
        holder.wait(10)


def test_a_silent_device_times_out(tmp_path):
    master, slave = os.openpty()
    try:
        with pytest.raises(LaserTimeoutError, match="does not answer QT"):
            laser_driver.open(os.ttyname(slave), timeout=0.3)
    finally:
        os.close(master)
        os.close(slave)


def test_port_discovery_and_config():
    fake = [("/dev/ttyACM1", 0x15D1, 0x0000, None, "URG-Series USB Driver"),
            ("/dev/ttyACM0", 0x15D1, 0x0000, None, "URG-Series USB Driver"),
            ("/dev/ttyUSB0", 0x0403, 0x6001, "A1", "FT232R")]
    assert [p.path for p in find_ports(lambda: fake)] == ["/dev/ttyACM0", "/dev/ttyACM1"]
    if not find_ports():
        with pytest.raises(DeviceNotFoundError):
            laser_driver.open()
    assert LaserConfig.from_mapping({"timeout_s": 2.0}).timeout_s == 2.0
    with pytest.raises(ValueError, match="timeout"):
        LaserConfig.from_mapping({"timeout": 2.0})
    with pytest.raises(ValueError):
        LaserConfig(timeout_s=0)


def test_the_emulator_url_is_opened_and_closed_with_the_laser():
    with laser_driver.open("emu://laser_room?seed=5&pace=unpaced&model=UTM-30LX") as laser:
        assert laser.params.amax == 1080 and laser._owned.serial == laser.version.serial
        with laser.scans(overflow="block") as stream:
            scan = stream.read(1.0)
        assert len(scan) == 1081
        emu = laser._owned
    assert not emu.plugged
    for bad in ("emu://laser_room?seed=x", "emu://laser_room?nope=1", "emu://laser_room?seed=1&seed=2",
                "emu://nosuchscene"):
        with pytest.raises(ValueError):
            LaserEmulator.from_url(bad)
