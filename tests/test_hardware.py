"""Checks on a real Kinect. Run when one is attached; otherwise every test is skipped, saying why.

    .venv/bin/python -m pytest tests/test_hardware.py -v
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

import kinect_driver as kd

pytestmark = pytest.mark.hardware


def _attached() -> str | None:
    """None if a Kinect can be used, else the reason it cannot."""
    try:
        devices = kd.list_devices()
    except kd.LibusbMissingError as err:
        return f"no libusb: {err}"
    except kd.KinectError as err:
        return f"USB enumeration failed: {err}"
    if not devices:
        return "no Kinect v1 attached (kinectd devices finds none)"
    if devices[0].problem:
        return f"a Kinect is attached but cannot be opened: {devices[0].problem}"
    return None


REASON = _attached()


@pytest.fixture(scope="module")
def dev():
    if REASON:
        pytest.skip(REASON)
    with kd.open() as device:
        yield device


def test_depth_and_ir_at_30_fps_with_whole_frames(dev):
    with dev.start_depth("mm") as depth, dev.start_ir() as ir:
        counts = {"depth": 0, "ir": 0}
        last: dict[str, kd.Frame] = {}

        def read(stream: kd.FrameStream) -> None:
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                last[stream.stream] = stream.read(timeout=2.0)
                counts[stream.stream] += 1

        for s in (depth, ir):
            s.read(timeout=5.0)  # the first frames after start may be garbage on real devices
        threads = [threading.Thread(target=read, args=(s,)) for s in (depth, ir)]
        start = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.monotonic() - start
        for stream, expected_packets in ((depth, 242), (ir, 205)):
            stats = stream.stats
            assert counts[stream.stream] / elapsed >= 29.0, stats
            assert stats.invalid_magic == 0, stats
            frames = stats.assembler["frames_complete"] + stats.assembler["frames_incomplete"]
            assert stats.packets["packets"] / frames == pytest.approx(expected_packets, rel=0.02)
        mm = last["depth"].data
        valid = mm[mm > 0]
        assert valid.size > 0.5 * mm.size
        assert np.mean((valid >= 500) & (valid <= 8000)) > 0.9


def test_tilt_reaches_its_target_and_gravity_is_one_g(dev):
    for target in (10.0, -10.0, 0.0):
        dev.set_tilt(target)
        deadline = time.monotonic() + 8.0
        state = dev.get_tilt_state()
        while (state.status == "moving" or abs(state.angle_deg - target) > 2.0) and time.monotonic() < deadline:
            time.sleep(0.2)
            state = dev.get_tilt_state()
        assert abs(state.angle_deg - target) <= 2.0, state
        assert math.hypot(*state.accel_mps2) == pytest.approx(9.81, abs=1.0), state


def test_led_colours_are_accepted(dev):
    for color in ("red", "green"):
        dev.set_led(color)
