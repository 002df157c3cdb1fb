"""Issue 7's acceptance for the laser: 1 000 unpaced scans with seeded faults through the pty."""

from __future__ import annotations

import laser_driver
import numpy as np
import pytest
from laser_driver import DeviceGoneError
from laser_driver.emulator import Faults


@pytest.mark.parametrize(("scene", "seed"), [("laser_room", 1), ("walk", 2)])
def test_a_thousand_scans_with_faults(make_emu, scene, seed):
    """laser_room is the laser's own room; walk is a Kinect emulator world seen by the laser."""
    faults = Faults(corrupt=0.004, drop_line=0.002, stall=0.005, stall_ms=60, seed=seed)
    emu = make_emu(scene, seed=seed, faults=faults, scan_limit=1000)
    delivered = {}
    with laser_driver.open(emu.port) as laser:
        with laser.scans(overflow="block", maxsize=8) as stream:
            while True:
                try:
                    scan = stream.read(1.0)
                except laser_driver.LaserTimeoutError:    # the emulator sent its 1000 and stopped
                    break
                index = emu.index_of(scan.timestamp_ms)
                assert index not in delivered
                delivered[index] = scan
            stats = laser.stats
        sent = {r.index: r for r in emu.history()}
        assert len(sent) == 1000
        clean = sorted(i for i, r in sent.items() if not r.faulted)
        faulted = [i for i, r in sent.items() if r.faulted]
        assert len(faulted) > 20 and emu.stats.stalls > 0 and emu.stats.lines_dropped > 0
        assert emu.stats.lines_corrupted > 20 and len(clean) > 700
        # every clean scan delivered, no faulted one
        assert sorted(delivered) == clean
        # no delivered range differs from what the emulator sent
        for index, scan in delivered.items():
            record = emu.sent(index)
            assert np.array_equal(scan.values, record.values), index
            valid = scan.valid
            assert np.array_equal(scan.ranges_m[valid], (record.values[valid] / 1000.0).astype(np.float32))
        # every corrupted line counted, every faulted scan dropped, the gaps seen in the timestamps
        assert stats.checksum_errors == emu.stats.lines_corrupted == sum(sent[i].corrupted_lines for i in faulted)
        assert stats.scans_dropped == len(faulted)
        assert stats.malformed == sum(sent[i].dropped_lines > 0 for i in faulted)
        assert stats.scans_missed == sum(1 for i in faulted if i < max(delivered))
        assert stats.scans == len(delivered) and stats.unexpected == 0
        # unplug: a typed error (also a ConnectionError), after the scans already queued
        emu.scan_limit = None
        stream = laser.scans(overflow="block")
        stream.read(2.0)
        emu.unplug()
        with pytest.raises(DeviceGoneError) as info:
            for _ in range(100):
                stream.read(2.0)
        assert isinstance(info.value, ConnectionError)
