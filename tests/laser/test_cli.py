"""`kinectd laser scan` as a user runs it, in a subprocess, on an emulated laser."""

from __future__ import annotations

import re
import subprocess
import sys


def kinectd(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kinect_service.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_laser_scan_prints_a_summary_line_per_second():
    result = kinectd("laser", "scan", "--emulate", "laser_room?seed=2", "--duration", "2.5")
    assert result.returncode == 0, result.stderr
    out = result.stdout.splitlines()
    assert out[0].startswith("laser URG-04LX-UG01") and "682 steps" in out[0]
    lines = [line for line in out if "scans/s" in line]
    assert len(lines) == 2
    rate = float(re.search(r"([\d.]+) scans/s", lines[-1]).group(1))
    assert 8.0 <= rate <= 12.0 and "682 points" in lines[-1] and "dropped 0" in lines[-1]
    assert out[-1].startswith("stopped after")


def test_laser_scan_counts_what_the_faults_did():
    result = kinectd("laser", "scan", "--emulate", "laser_room?seed=2&corrupt=0.03&drop_line=0.01&fault_seed=3",
                     "--duration", "2.5")
    assert result.returncode == 0, result.stderr
    line = [line for line in result.stdout.splitlines() if "scans/s" in line][-1]
    dropped = int(re.search(r"dropped (\d+) \((\d+) bad-checksum lines, (\d+) malformed\)", line).group(1))
    assert dropped > 0 and "682 points" in line
    last = result.stdout.splitlines()[-1]
    delivered, dropped_total = map(int, re.search(r"(\d+) scans delivered, (\d+) dropped", last).groups())
    assert 15 <= delivered + dropped_total <= 30            # about 25 scans at 10 Hz, each either way
    assert dropped_total >= dropped


def test_laser_scan_reports_an_unplug_as_one_line():
    result = kinectd("laser", "scan", "--emulate", "laser_room?unplug_at_s=1.5")
    assert result.returncode == 1
    assert result.stderr.strip().startswith("kinectd: error: the laser on /dev/pts/")
    assert "is gone (unplugged?)" in result.stderr and "Traceback" not in result.stderr


def test_laser_scan_errors_are_one_line():
    result = kinectd("laser", "scan", "--port", "/dev/no-such-laser")
    assert result.returncode == 1
    assert result.stderr.strip() == "kinectd: error: no serial port '/dev/no-such-laser' (is the laser plugged in?)"
    result = kinectd("laser", "scan", "--emulate", "nosuchscene")
    assert result.returncode == 1 and "laser_room" in result.stderr


def test_udev_rules_cover_the_laser_and_the_base():
    from kinect_service.udev import rules_text

    text = rules_text()
    hokuyo = next(line for line in text.splitlines() if 'ATTRS{idVendor}=="15d1"' in line)
    assert hokuyo.startswith('SUBSYSTEM=="tty", KERNEL=="ttyACM[0-9]*"')
    assert 'ATTRS{idProduct}=="0000"' in hokuyo and 'ENV{ID_MM_DEVICE_IGNORE}="1"' in hokuyo
    assert 'TAG+="uaccess"' in hokuyo and 'SYMLINK+="hokuyo%n"' in hokuyo
    assert 'ATTR{idVendor}=="1d50", ATTR{idProduct}=="606f"' in text      # gs_usb CAN adapters
    assert 'ATTR{idVendor}=="1209", ATTR{idProduct}=="0d32"' in text      # the ODrive's USB port
