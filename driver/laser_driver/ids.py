"""The Hokuyo device table and port discovery.

Every URG (URG-04LX, URG-04LX-UG01, UTM-30LX) enumerates as USB CDC-ACM **15d1:0000** and shows up
as ``/dev/ttyACM<n>``; the product ID is shared by the whole family, so models are told apart by the
``VV``/``PP`` replies, not by USB ID (reference §1.1). This table feeds ``kinectd udev-rules``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

__all__ = ["DEVICES", "HOKUYO_VID", "PortInfo", "UsbId", "find_ports", "udev_devices"]

HOKUYO_VID = 0x15D1


@dataclass(frozen=True)
class UsbId:
    """One USB identity of a Hokuyo laser."""

    vid: int
    pid: int
    models: tuple[str, ...]
    name: str


DEVICES: tuple[UsbId, ...] = (
    UsbId(HOKUYO_VID, 0x0000, ("URG-04LX", "URG-04LX-UG01", "UTM-30LX"), "Hokuyo URG laser (USB CDC-ACM)"),
)

#: extra udev clauses for the tty: ModemManager probes fresh ttyACM ports with AT commands and holds
#: them for seconds unless told to ignore them (honoured by every filter policy since ModemManager 1.12)
_TTY_EXTRAS = ('KERNEL=="ttyACM[0-9]*"', 'SYMLINK+="hokuyo%n"', 'ENV{ID_MM_DEVICE_IGNORE}="1"')


def udev_devices() -> list[tuple[str, int, int, str, tuple[str, ...]]]:
    """(subsystem, vid, pid, comment, extra clauses) for every device a normal user must open."""
    return [("tty", d.vid, d.pid, f"{d.name} ({', '.join(d.models)}): /dev/hokuyo<n>, ignored by ModemManager",
             _TTY_EXTRAS) for d in DEVICES]


@dataclass(frozen=True)
class PortInfo:
    """A serial port that looks like a Hokuyo: its path, USB identity and the USB serial (often absent)."""

    path: str
    vid: int
    pid: int
    serial: str | None = None
    description: str = ""


def _comports() -> Iterable[tuple[str, int | None, int | None, str | None, str]]:
    from serial.tools import list_ports

    for p in list_ports.comports():
        yield p.device, p.vid, p.pid, p.serial_number, p.description or ""


def find_ports(comports: Callable[[], Iterable[tuple[str, int | None, int | None, str | None, str]]] | None = None
               ) -> list[PortInfo]:
    """Serial ports with a Hokuyo's USB identity, sorted by path.

    ``comports`` returns ``(path, vid, pid, serial, description)`` tuples; the default reads pyserial's
    ``list_ports`` (sysfs). Tests pass their own, since a pty has no USB identity.
    """
    known = {(d.vid, d.pid) for d in DEVICES}
    found = [PortInfo(path, vid, pid, serial, desc) for path, vid, pid, serial, desc in (comports or _comports)()
             if (vid, pid) in known]
    return sorted(found, key=lambda p: p.path)
