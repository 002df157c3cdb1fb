"""USB devices a differential-drive base on ODrives needs a normal user to open (feeds ``kinectd udev-rules``).

The driver itself talks CAN through python-can. A USB-CAN adapter running candleLight/gs_usb firmware
(1d50:606f) is either bound by the kernel's ``gs_usb`` module (then it is a SocketCAN interface such as
``can0`` and needs no rule) or opened from user space with python-can's ``gs_usb`` interface over pyusb,
which needs access to the USB device. The ODrive's own USB port (1209:0d32) is where its CAN node ids,
bit rate and axis watchdog are configured (``odrivetool``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEVICES", "UsbId", "udev_devices"]


@dataclass(frozen=True)
class UsbId:
    vid: int
    pid: int
    name: str


DEVICES: tuple[UsbId, ...] = (
    UsbId(0x1D50, 0x606F, "USB-CAN adapter with candleLight/gs_usb firmware (python-can interface 'gs_usb')"),
    UsbId(0x1209, 0x0D32, "ODrive v3 USB (configuration: node ids, CAN bit rate, axis watchdog)"),
)


def udev_devices() -> list[tuple[str, int, int, str]]:
    """(subsystem, vid, pid, comment) for every device a normal user must be able to open."""
    return [("usb", d.vid, d.pid, d.name) for d in DEVICES]
