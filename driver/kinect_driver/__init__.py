"""kinect_driver — a pure-Python driver for the Kinect v1 (models 1414, 1473, Kinect for Windows).

Depth (11-bit, mm) and IR over libusb, tilt, LED and accelerometer, and a USB-level emulator in
:mod:`kinect_driver.emulator` that plugs in under pyusb::

    import kinect_driver as kd
    with kd.open("emu://pattern") as dev, dev.start_depth("mm") as depth:
        frame = depth.read(timeout=1.0)
"""

from .depth import Calibration, Intrinsics, depth_to_points, raw_to_mm
from .device import DeviceInfo, KinectDevice, list_devices, open
from .errors import (
    CommandTimeoutError,
    DeviceBusyError,
    DeviceGoneError,
    DeviceNotFoundError,
    FirmwareMissingError,
    KinectError,
    KinectTimeoutError,
    LibusbMissingError,
    MotorUnavailableError,
    ProtocolError,
    StreamClosedError,
    TransferError,
    UsbAccessError,
    UsbBandwidthError,
)
from .motor import LED_COLORS, TiltState
from .stream import Frame, FrameStream, StreamStats
from .unpack import unpack10, unpack11

__version__ = "0.1.0"

__all__ = [
    "LED_COLORS",
    "Calibration",
    "CommandTimeoutError",
    "DeviceBusyError",
    "DeviceGoneError",
    "DeviceInfo",
    "DeviceNotFoundError",
    "FirmwareMissingError",
    "Frame",
    "FrameStream",
    "Intrinsics",
    "KinectDevice",
    "KinectError",
    "KinectTimeoutError",
    "LibusbMissingError",
    "MotorUnavailableError",
    "ProtocolError",
    "StreamClosedError",
    "StreamStats",
    "TiltState",
    "TransferError",
    "UsbAccessError",
    "UsbBandwidthError",
    "depth_to_points",
    "list_devices",
    "open",
    "raw_to_mm",
    "unpack10",
    "unpack11",
]
