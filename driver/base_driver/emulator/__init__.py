"""Two emulated ODrive axes (CAN Simple) of a differential-drive robot on python-can's ``virtual`` bus
(docs/base.md). Independent of the driver: it imports nothing from ``base_driver`` outside this package.

```python
import can
from base_driver import Base
from base_driver.emulator import BaseEmulator

with BaseEmulator(channel="test-1", drop=0.01) as emu, can.Bus(interface="virtual", channel="test-1") as bus:
    with Base(bus, wheel_radius_m=emu.wheel_radius_m, track_m=emu.track_m) as base:
        base.set_velocity(0.5, 0.0)
        ...
        emu.true_pose(), base.odometry()
```
"""

from __future__ import annotations

from .emulator import AxisTruth, BaseEmulator, TruePose

__all__ = ["AxisTruth", "BaseEmulator", "TruePose"]
