"""An emulated Hokuyo URG laser speaking SCIP 2.0 on a pty pair (docs/laser.md).

It is a second, independent implementation of ``reference/laser-and-base.md`` §1: it imports nothing
from the driver (``tests/laser/test_independence.py`` checks this), so a misreading on either side shows
up as a disagreement.

```python
from laser_driver.emulator import LaserEmulator, Faults
import laser_driver

with LaserEmulator(scene="walk", seed=1, pace="unpaced", faults=Faults(corrupt=0.01)) as emu:
    with laser_driver.open(emu.port) as laser:
        for scan in laser.scans():
            assert (scan.values == emu.sent(emu.index_of(scan.timestamp_ms)).values).all()
```
"""

from __future__ import annotations

from .emulator import LaserEmulator, LaserEmulatorStats
from .models import MODELS, Model
from .sensor import Faults, SentScan
from .world import LASER_SCENES, KinectWorld, LaserScene, Primitives, SimpleRoom, load_laser_scene

__all__ = ["LASER_SCENES", "MODELS", "Faults", "KinectWorld", "LaserEmulator", "LaserEmulatorStats", "LaserScene",
           "Model", "Primitives", "SentScan", "SimpleRoom", "load_laser_scene"]
