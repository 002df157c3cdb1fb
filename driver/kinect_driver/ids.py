"""The Kinect v1 USB device table: every vendor/product ID, its role and the models that carry it.

This table is the single source for device discovery and for the udev rules (``kinectd udev-rules``).
Facts from ``reference/kinect-v1-usb.md`` §1.1 (libfreenect ``freenect_internal.h``, its udev rules).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = [
    "AUDIO_PIDS",
    "CAMERA_PIDS",
    "DEVICES",
    "MICROSOFT_VID",
    "MODEL_1414_CAMERA_BCD",
    "UsbId",
    "by_pid",
]

Role = Literal["camera", "motor", "audio", "hub"]

MICROSOFT_VID = 0x045E

#: bcdDevice of the model-1414 camera; any other 0x02AE camera is treated as a 1473 (libfreenect's rule).
MODEL_1414_CAMERA_BCD = 0x010B


@dataclass(frozen=True)
class UsbId:
    """One USB device of a Kinect."""

    vid: int
    pid: int
    role: Role
    models: tuple[str, ...]
    name: str
    #: whether the driver opens it (hubs need no access)
    needs_access: bool = True


DEVICES: tuple[UsbId, ...] = (
    UsbId(MICROSOFT_VID, 0x02AE, "camera", ("1414", "1473"), "Xbox NUI Camera"),
    UsbId(MICROSOFT_VID, 0x02BF, "camera", ("k4w",), "Kinect for Windows camera"),
    UsbId(MICROSOFT_VID, 0x02B0, "motor", ("1414",), "Xbox NUI Motor"),
    UsbId(MICROSOFT_VID, 0x02AD, "audio", ("1414", "1473"), "Xbox NUI Audio"),
    UsbId(MICROSOFT_VID, 0x02BE, "audio", ("k4w",), "Kinect for Windows audio (bootloader)"),
    UsbId(MICROSOFT_VID, 0x02C3, "audio", ("k4w",), "Kinect for Windows audio (SDK firmware, motor)"),
    UsbId(MICROSOFT_VID, 0x02BB, "audio", ("k4w",), "Kinect for Windows audio (beta-SDK firmware, no motor)"),
    UsbId(MICROSOFT_VID, 0x02C2, "hub", ("1473", "k4w"), "Kinect internal hub", needs_access=False),
)

CAMERA_PIDS = frozenset(d.pid for d in DEVICES if d.role == "camera")
AUDIO_PIDS = frozenset(d.pid for d in DEVICES if d.role == "audio")
MOTOR_PID = 0x02B0
K4W_CAMERA_PID = 0x02BF
#: K4W audio firmware without motor control (libfreenect: "beta-SDK firmware")
AUDIO_PID_NO_MOTOR = 0x02BB


def by_pid(pid: int) -> UsbId | None:
    """The table entry for a Microsoft product ID, or None."""
    for d in DEVICES:
        if d.pid == pid:
            return d
    return None


def udev_devices() -> list[tuple[str, int, int, str]]:
    """(subsystem, vid, pid, comment) for every device a normal user must be able to open."""
    return [("usb", d.vid, d.pid, f"{d.name} ({', '.join(d.models)})") for d in DEVICES if d.needs_access]
