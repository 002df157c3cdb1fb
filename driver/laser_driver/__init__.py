"""A Hokuyo URG laser range finder driver: SCIP 2.0 over pyserial (docs/laser.md).

```python
import laser_driver

with laser_driver.open("/dev/ttyACM0") as laser:        # or open() for the first Hokuyo, open("emu://walk")
    print(laser.version.serial, laser.params.model)
    for scan in laser.scans():                          # MD, full range, 3-character encoding
        scan.timestamp_ms, scan.angles_rad, scan.ranges_m, scan.errors
```
"""

from __future__ import annotations

from .errors import (
    ChecksumError,
    CommandError,
    DeviceGoneError,
    DeviceNotFoundError,
    LaserError,
    LaserTimeoutError,
    PortAccessError,
    PortBusyError,
    PortNotFoundError,
    ProtocolError,
    SensorFaultError,
    StreamClosedError,
)
from .ids import PortInfo, find_ports
from .laser import Laser, LaserConfig, LaserStats, ScanStream, open
from .scan import Scan
from .scip import SensorParams, SensorStatus, VersionInfo

__all__ = [
    "ChecksumError",
    "CommandError",
    "DeviceGoneError",
    "DeviceNotFoundError",
    "Laser",
    "LaserConfig",
    "LaserError",
    "LaserStats",
    "LaserTimeoutError",
    "PortAccessError",
    "PortBusyError",
    "PortInfo",
    "PortNotFoundError",
    "ProtocolError",
    "Scan",
    "ScanStream",
    "SensorFaultError",
    "SensorParams",
    "SensorStatus",
    "StreamClosedError",
    "VersionInfo",
    "find_ports",
    "open",
]

__version__ = "0.1.0"
