"""Timestamp unwrapping and host-time mapping."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_driver.clock import HostClockMapper, TimestampUnwrapper


def test_unwrap_counts_through_several_wraps():
    u = TimestampUnwrapper()
    start = 2**32 - 5_000_000
    values = [start + k * 2_000_000 for k in range(200)]  # ~2.8 wraps of headroom; crosses 2**32 and beyond
    assert [u.unwrap(v & 0xFFFFFFFF) for v in values] == values


def test_a_damaged_value_does_not_shift_later_frames():
    u = TimestampUnwrapper()
    assert u.unwrap(1000) == 1000
    assert u.unwrap(2_001_000) == 2_001_000
    assert u.unwrap(5, advance=False) < 2_001_000  # behind: unwrapped relative, state untouched
    assert u.unwrap(1_500_000_000, advance=False) == 1_500_000_000  # ahead, not trusted: no move
    assert u.unwrap(4_001_000) == 4_001_000


@pytest.mark.parametrize("drift_ppm", [-80.0, 0.0, 50.0])
def test_host_mapping_recovers_drift_and_the_latency_floor(drift_ppm):
    rng = np.random.default_rng(1)
    mapper = HostClockMapper(window_s=1.0)
    host0 = 1_700_000_000_000_000_000
    ns_per_tick = 1e9 / 60e6 / (1 + drift_ppm * 1e-6)
    for k in range(30 * 60):  # one minute at 30 fps
        ticks = 123_456 + k * 2_000_000
        latency = 2_000_000 + rng.exponential(3_000_000)  # >= 2 ms
        mapper.observe(ticks, int(host0 + (ticks - 123_456) * ns_per_tick + latency))
    assert mapper.drift_ppm == pytest.approx(drift_ppm, abs=5.0)
    ticks = 123_456 + 1800 * 2_000_000
    truth = host0 + (ticks - 123_456) * ns_per_tick + 2_000_000
    assert abs(mapper.to_host_ns(ticks) - truth) < 1_000_000  # within 1 ms of the latency floor
