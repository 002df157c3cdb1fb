"""A differential-drive base of two ODrive axes over CAN ("CAN Simple", python-can) (docs/base.md).

```python
import can
import base_driver

with can.Bus(interface="socketcan", channel="can0") as bus:
    with base_driver.Base(bus, node_ids=(0, 1), wheel_radius_m=0.08, track_m=0.42) as base:
        base.set_velocity(0.3, 0.0)        # m/s forward, rad/s counter-clockwise
        base.odometry(), base.state()
        base.estop(); base.clear_errors()
```
"""

from __future__ import annotations

from .base import AxisStatus, Base, BaseConfig, BaseState, Odometry
from .cansimple import AxisErrorCode, AxisState, Cmd, ControlMode, InputMode
from .errors import (
    AxisError,
    BaseError,
    BaseTimeoutError,
    BusError,
    EstopError,
    HeartbeatLostError,
    NotRunningError,
    ProtocolError,
)
from .kinematics import DiffDrive

__all__ = [
    "AxisError",
    "AxisErrorCode",
    "AxisState",
    "AxisStatus",
    "Base",
    "BaseConfig",
    "BaseError",
    "BaseState",
    "BaseTimeoutError",
    "BusError",
    "Cmd",
    "ControlMode",
    "DiffDrive",
    "EstopError",
    "HeartbeatLostError",
    "InputMode",
    "NotRunningError",
    "Odometry",
    "ProtocolError",
]

__version__ = "0.1.0"
