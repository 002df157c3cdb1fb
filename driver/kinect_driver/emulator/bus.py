"""Enumerated device instances, open handles, and the small bus they sit on.

A :class:`UsbDevice` is one enumeration of a device: it keeps its address until it goes away
(unplug, or the audio device re-enumerating after its firmware starts), and a later enumeration is a
new instance with a new address. Handles of a device that went away fail with NO_DEVICE.
"""

from __future__ import annotations

import ctypes
import itertools
import threading
from typing import Any

from .constants import LIBUSB_ERROR_NOT_FOUND, LIBUSB_ERRORS
from .descriptors import DeviceDescriptor, DeviceSpec


class UsbFail(Exception):
    """A libusb error code raised inside the emulator; the backend turns it into a USBError."""

    def __init__(self, code: int, detail: str = "") -> None:
        text = LIBUSB_ERRORS.get(code, ("Unknown error", None))[0]
        super().__init__(f"{text}{': ' + detail if detail else ''}")
        self.code = code


class UsbDevice:
    """One enumerated device instance."""

    def __init__(self, spec: DeviceSpec, bus: int, address: int, port: int, ports: tuple[int, ...],
                 parent: UsbDevice | None, function: Any, kernel_bound: set[int] | None = None) -> None:
        self.spec = spec
        self.bus, self.address, self.port, self.ports = bus, address, port, ports
        self.parent = parent
        self.function = function
        self.alive = True
        self.kernel_bound: set[int] = set(kernel_bound or ())
        self.claims: dict[int, Handle] = {}
        self.alt: dict[int, int] = {}
        self.configuration = 1
        self.lock = threading.RLock()
        self.descriptor: DeviceDescriptor = spec.device_descriptor(bus, address, port, ports)

    @property
    def interface_numbers(self) -> list[int]:
        return [alts[0].bInterfaceNumber for alts in self.spec.configuration.interfaces]

    def interface_alts(self, number: int) -> tuple:
        for alts in self.spec.configuration.interfaces:
            if alts[0].bInterfaceNumber == number:
                return alts
        raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"no interface {number}")

    def endpoint(self, address: int) -> tuple[int, Any] | None:
        """(interface number, endpoint descriptor) of an endpoint in the current alt settings."""
        for alts in self.spec.configuration.interfaces:
            number = alts[0].bInterfaceNumber
            current = self.alt.get(number, 0)
            for alt in alts:
                if alt.bAlternateSetting != current:
                    continue
                for ep in alt.endpoints:
                    if ep.bEndpointAddress == address:
                        return number, ep
        return None

    def __repr__(self) -> str:
        state = "" if self.alive else " gone"
        return (f"<emulated {self.spec.role} {self.spec.idVendor:04x}:{self.spec.idProduct:04x} "
                f"bus {self.bus} address {self.address}{state}>")


class Handle:
    """An open device handle. ``handle`` is the c_void_p the driver hands to ``iso_lib``."""

    _ids = itertools.count(1)

    def __init__(self, device: UsbDevice) -> None:
        self.device = device
        self.handle = ctypes.c_void_p(0x4B1000 + 0x10 * next(Handle._ids))
        self.open = True
        self.claimed: set[int] = set()

    def __repr__(self) -> str:
        return f"<emulated handle {self.handle.value:#x} on {self.device!r}>"


class Bus:
    """The live devices of one emulated Kinect, in enumeration order, and address allocation."""

    def __init__(self, number: int = 1) -> None:
        self.number = number
        self._lock = threading.Lock()
        self._devices: list[UsbDevice] = []
        self._next_address = 2  # 1 is the root hub's

    def allocate_address(self) -> int:
        """Linux hands out increasing addresses, skipping ones in use, wrapping at 127."""
        with self._lock:
            used = {d.address for d in self._devices}
            for _ in range(126):
                address = self._next_address
                self._next_address = 2 if address >= 127 else address + 1
                if address not in used:
                    return address
        raise RuntimeError("no free USB address")

    def add(self, device: UsbDevice) -> None:
        with self._lock:
            self._devices.append(device)

    def remove(self, device: UsbDevice) -> None:
        with self._lock:
            device.alive = False
            if device in self._devices:
                self._devices.remove(device)

    def devices(self) -> list[UsbDevice]:
        with self._lock:
            return list(self._devices)
