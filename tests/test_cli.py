"""The kinectd command line, run as a user would, in a subprocess."""

from __future__ import annotations

import re
import subprocess
import sys


def kinectd(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kinect_service.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_stream_prints_a_status_line_per_second_at_30_fps():
    result = kinectd("stream", "--device", "emu://pattern?seed=2", "--duration", "3.2")
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stdout.splitlines() if " fps" in line]
    assert len(lines) == 3
    rates = [float(x) for x in re.findall(r"depth +([\d.]+) fps", lines[-1]) + re.findall(r"ir +([\d.]+) fps", lines[-1])]
    assert len(rates) == 2 and all(28 <= r <= 32 for r in rates), lines[-1]
    assert re.search(r"dropped \d+, lost \d+ pkts", lines[-1]) and "tilt" in lines[-1]
    assert result.stdout.splitlines()[-1].startswith("stopped after")


def test_devices_tilt_and_led_on_an_emulated_kinect():
    result = kinectd("devices", "--emulate", "pattern?model=1473&seed=4")
    assert result.returncode == 0 and "Kinect 1473  serial" in result.stdout
    result = kinectd("tilt", "12", "--wait", "5", "--device", "emu://pattern?pace=unpaced")
    assert result.returncode == 0, result.stderr
    assert re.search(r"tilt \+1[12]\.\d deg \(stopped\)", result.stdout), result.stdout
    assert kinectd("led", "blink_green", "--device", "emu://pattern").returncode == 0


def test_errors_are_one_clear_line_and_exit_status_1():
    result = kinectd("tilt", "40", "--device", "emu://pattern")
    assert result.returncode == 1
    assert result.stderr.strip() == "kinectd: error: tilt must be within -27..+27 degrees, got 40.0"
    result = kinectd("stream", "--device", "emu://nosuchscene")
    assert result.returncode == 1 and "kinectd: error:" in result.stderr and "pattern" in result.stderr
    assert kinectd("led", "purple").returncode == 2  # argparse: not a colour
