"""USB transport over pyusb: finding libusb, discovery, opening and claiming, control and bulk transfers.

Isochronous streaming is not here: pyusb cannot keep transfers in flight, so :mod:`kinect_driver.iso`
drives libusb's asynchronous API on the context and handle opened here (``docs/usb-seam.md``).
All timeouts are seconds; pyusb's milliseconds stay inside this module.
"""

from __future__ import annotations

import contextlib
import errno
import math
from collections.abc import Callable, Iterable
from typing import Any

import usb.backend.libusb1
import usb.core
import usb.util

from .errors import (
    DeviceBusyError,
    DeviceGoneError,
    KinectError,
    KinectTimeoutError,
    LibusbMissingError,
    TransferError,
    UsbAccessError,
)

__all__ = [
    "UDEV_HINT",
    "UsbDevice",
    "find_devices",
    "load_backend",
    "read_string",
    "sibling",
    "translate_usb_error",
]

UDEV_HINT = (
    "install the udev rules so a normal user may open the Kinect: "
    "`kinectd udev-rules | sudo tee /etc/udev/rules.d/60-kinectd.rules && "
    "sudo udevadm control --reload-rules && sudo udevadm trigger`, then replug it "
    "(or copy udev/60-kinectd.rules from the source tree)"
)
LIBUSB_HINT = (
    "libusb-1.0 was not found: install it with `sudo apt install libusb-1.0-0` (Debian/Ubuntu), "
    "`brew install libusb` (macOS), or `pip install libusb-package` where it has wheels"
)


def load_backend(
    find_library: Callable[[str], str | None] | None = None,
    *,
    use_package: bool = True,
) -> Any:
    """pyusb's libusb1 backend on the system's libusb, else on the ``libusb-package`` wheel's copy.

    ``find_library`` overrides how the system library is looked up (pyusb's hook). Raises
    :class:`LibusbMissingError` naming what to install when neither exists.
    """
    backend = usb.backend.libusb1.get_backend(find_library=find_library) if find_library else (
        usb.backend.libusb1.get_backend()
    )
    if backend is None and use_package:
        try:
            import libusb_package
        except ImportError:
            pass
        else:
            backend = usb.backend.libusb1.get_backend(find_library=libusb_package.find_library)
    if backend is None:
        raise LibusbMissingError(LIBUSB_HINT)
    return backend


def translate_usb_error(err: BaseException, what: str) -> KinectError:
    """The driver's error for a pyusb error (to be raised ``from err``)."""
    if isinstance(err, KinectError):
        return err
    code = getattr(err, "backend_error_code", None)
    number = getattr(err, "errno", None)
    text = getattr(err, "strerror", None) or str(err)
    if isinstance(err, usb.core.USBTimeoutError) or number == errno.ETIMEDOUT:
        return KinectTimeoutError(f"{what}: timed out")
    if number in (errno.EACCES, errno.EPERM):
        return UsbAccessError(f"{what}: permission denied by the operating system; {UDEV_HINT}")
    if number == errno.ENODEV or code == -4:
        return DeviceGoneError(f"{what}: the device is gone (unplugged?)")
    if number == errno.EBUSY:
        return DeviceBusyError(
            f"{what}: the interface is busy: another program (another kinectd, libfreenect, or a kernel "
            "driver) holds it"
        )
    if isinstance(err, NotImplementedError):
        return TransferError(f"{what}: not supported on this platform")
    return TransferError(f"{what}: {text}", code=code)


def find_devices(backend: Any, pids: Iterable[int], vid: int = 0x045E) -> list[usb.core.Device]:
    """Every attached device with one of these product IDs."""
    wanted = frozenset(pids)
    try:
        found = usb.core.find(
            find_all=True, backend=backend, idVendor=vid, custom_match=lambda d: d.idProduct in wanted
        )
        return list(found)
    except usb.core.USBError as err:
        raise translate_usb_error(err, "enumerating USB devices") from err


def sibling(device: usb.core.Device, pids: Iterable[int], backend: Any) -> usb.core.Device | None:
    """The motor or audio device that belongs to the same Kinect as ``device``.

    libfreenect's rule (§1.7): the match under the same parent hub; else the only match on the same bus;
    else the only match in the system.
    """
    candidates = find_devices(backend, pids)
    if not candidates:
        return None
    try:
        parent = device.parent
    except (usb.core.USBError, NotImplementedError):
        parent = None
    if parent is not None:
        same_parent = [c for c in candidates if _same(c.parent, parent)]
        if same_parent:
            return same_parent[0]
    same_bus = [c for c in candidates if c.bus == device.bus]
    if len(same_bus) == 1:
        return same_bus[0]
    return candidates[0] if len(candidates) == 1 else None


def _same(a: usb.core.Device | None, b: usb.core.Device) -> bool:
    return a is not None and (a.bus, a.address) == (b.bus, b.address)


def read_string(device: usb.core.Device, index: int, what: str) -> str | None:
    """A string descriptor (opens the device: needs access)."""
    if not index:
        return None
    try:
        # open first: pyusb's get_string turns a permission error into "The device has no langid"
        device._ctx.managed_open()
        return usb.util.get_string(device, index)
    except (usb.core.USBError, ValueError, NotImplementedError) as err:
        raise translate_usb_error(err, f"reading the {what}") from err


def _ms(timeout: float) -> int:
    if timeout is None or not timeout > 0 or math.isinf(timeout):
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    return max(1, math.ceil(timeout * 1000))


class UsbDevice:
    """One opened USB device with interface 0 claimed.

    ``close()`` releases the interface, gives a detached kernel driver back, and never raises — not
    even after the device was unplugged. Safe to call twice.
    """

    def __init__(self, device: usb.core.Device, name: str, *, alt_setting: int | None = None) -> None:
        self.device = device
        self.name = name
        self._alt_setting = alt_setting
        self._claimed = False
        self._detached = False
        self._closed = False
        self.gone = False

    def open(self) -> UsbDevice:
        dev = self.device
        try:
            dev._ctx.managed_open()
            try:
                if dev.is_kernel_driver_active(0):
                    dev.detach_kernel_driver(0)
                    self._detached = True
            except NotImplementedError:
                pass  # platforms without kernel-driver control (macOS, Windows)
            try:
                config = dev.get_active_configuration()
                if config.bConfigurationValue != 1:
                    dev.set_configuration(1)
            except usb.core.USBError:
                dev.set_configuration(1)  # unconfigured: libfreenect relies on config 1 being active
            usb.util.claim_interface(dev, 0)
            self._claimed = True
            if self._alt_setting is not None:
                dev.set_interface_altsetting(interface=0, alternate_setting=self._alt_setting)
        except (usb.core.USBError, NotImplementedError) as err:
            self.close()
            raise translate_usb_error(err, f"opening the {self.name}") from err
        return self

    @property
    def libusb_handle(self) -> int:
        """The libusb device handle pyusb opened, for the asynchronous transfer calls."""
        handle = self.device._ctx.handle
        if handle is None:
            raise DeviceGoneError(f"the {self.name} is not open")
        value = handle.handle
        return int(value.value if hasattr(value, "value") else value)

    @property
    def backend(self) -> Any:
        return self.device._ctx.backend

    def _fail(self, err: BaseException, what: str) -> KinectError:
        translated = translate_usb_error(err, f"{what} ({self.name})")
        if isinstance(translated, DeviceGoneError):
            self.gone = True
        return translated

    def ctrl_out(self, request_type: int, request: int, value: int, index: int, data: bytes, timeout: float) -> int:
        try:
            return self.device.ctrl_transfer(request_type, request, value, index, data, timeout=_ms(timeout))
        except (usb.core.USBError, NotImplementedError) as err:
            raise self._fail(err, "control transfer out") from err

    def ctrl_in(self, request_type: int, request: int, value: int, index: int, length: int, timeout: float) -> bytes:
        try:
            return bytes(self.device.ctrl_transfer(request_type, request, value, index, length, timeout=_ms(timeout)))
        except (usb.core.USBError, NotImplementedError) as err:
            raise self._fail(err, "control transfer in") from err

    def bulk_write(self, endpoint: int, data: bytes, timeout: float) -> int:
        try:
            return self.device.write(endpoint, data, timeout=_ms(timeout))
        except (usb.core.USBError, NotImplementedError) as err:
            raise self._fail(err, f"bulk write to {endpoint:#04x}") from err

    def bulk_read(self, endpoint: int, size: int, timeout: float) -> bytes:
        try:
            return bytes(self.device.read(endpoint, size, timeout=_ms(timeout)))
        except (usb.core.USBError, NotImplementedError) as err:
            raise self._fail(err, f"bulk read from {endpoint:#04x}") from err

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        dev = self.device
        if self._claimed:
            with contextlib.suppress(usb.core.USBError, NotImplementedError):
                usb.util.release_interface(dev, 0)
        if self._detached:
            with contextlib.suppress(usb.core.USBError, NotImplementedError):
                dev.attach_kernel_driver(0)
        with contextlib.suppress(usb.core.USBError, NotImplementedError):
            usb.util.dispose_resources(dev)

    def __enter__(self) -> UsbDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
