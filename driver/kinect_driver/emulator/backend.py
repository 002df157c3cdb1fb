"""The pyusb backend (``usb.backend.IBackend``) of an emulated Kinect.

pyusb's real core runs on top of it: ``usb.core.find(backend=emu.backend)``, descriptors, strings,
claims, alt settings, control and bulk transfers, kernel-driver calls. Errors are
``usb.core.USBError(strerror, libusb code, errno)`` with the codes and errnos pyusb's libusb1 backend
uses (timeouts as ``USBTimeoutError``). Streaming goes through :attr:`EmuBackend.iso_lib`
(docs/usb-seam.md §2) on :attr:`EmuBackend.ctx`.

Linux behaviours modelled: the camera's interface 0 may start bound to a kernel driver (claiming it
then fails with EBUSY until ``detach_kernel_driver``); ``set_configuration`` fails with EBUSY while
a kernel driver or another handle holds an interface; a second handle claiming an interface gets
EBUSY; releasing an interface returns it to alt setting 0; a USB reset re-binds the kernel driver to
unclaimed interfaces; without udev rules (``access="denied"``) opening fails with EACCES.
"""

from __future__ import annotations

import array
import threading
from typing import TYPE_CHECKING, Any

import usb.backend
import usb.core

from .bus import Handle, UsbDevice, UsbFail
from .constants import (
    LIBUSB_ERROR_ACCESS,
    LIBUSB_ERROR_BUSY,
    LIBUSB_ERROR_INVALID_PARAM,
    LIBUSB_ERROR_NO_DEVICE,
    LIBUSB_ERROR_NOT_FOUND,
    LIBUSB_ERROR_NOT_SUPPORTED,
    LIBUSB_ERROR_PIPE,
    LIBUSB_ERROR_TIMEOUT,
    LIBUSB_ERRORS,
    TRANSFER_CANCELLED,
    TRANSFER_ERROR,
)
from .descriptors import LANGID_DESCRIPTOR, string_descriptor
from .isolib import EventContext, IsoLib, Transfer

if TYPE_CHECKING:
    from .emulator import Emulator


def usb_error(fail: UsbFail) -> usb.core.USBError:
    """The pyusb exception libusb1's backend would raise for this libusb code."""
    text, err = LIBUSB_ERRORS.get(fail.code, ("Unknown error", None))
    cls = usb.core.USBTimeoutError if fail.code == LIBUSB_ERROR_TIMEOUT else usb.core.USBError
    return cls(text, fail.code, err)


def _guard(method):
    """Turn UsbFail raised inside a backend method into pyusb's USBError."""
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except UsbFail as fail:
            raise usb_error(fail) from None
    wrapper.__name__ = method.__name__
    wrapper.__doc__ = method.__doc__
    return wrapper


class EmuBackend(usb.backend.IBackend):
    """pyusb backend over one :class:`~kinect_driver.emulator.Emulator`'s devices.

    Attributes:
        ctx: the event context the driver passes back to ``iso_lib`` calls.
        iso_lib: the six-function libusb asynchronous table (usb-seam.md §2).
        firmware_image: a synthetic audio firmware the emulated bootloader accepts (absent when the
            emulator was created with ``provide_firmware=False``).
    """

    def __init__(self, emulator: Emulator, access: str, firmware: bytes | None) -> None:
        self._emu = emulator
        self._access = access
        self._handles: dict[int, Handle] = {}
        self._lock = threading.Lock()
        self.ctx = EventContext()
        self.iso_lib = IsoLib(self.ctx, self._resolve, emulator.controller)
        if firmware is not None:
            self.firmware_image = firmware

    def __repr__(self) -> str:
        return f"<EmuBackend of {self._emu!r}>"

    # -- enumeration and descriptors -----------------------------------------------------------

    def enumerate_devices(self) -> list[UsbDevice]:
        return self._emu._bus.devices()

    def get_parent(self, dev: UsbDevice) -> UsbDevice | None:
        return dev.parent

    def get_device_descriptor(self, dev: UsbDevice) -> Any:
        return dev.descriptor

    def get_configuration_descriptor(self, dev: UsbDevice, config: int) -> Any:
        if config != 0:
            raise IndexError(f"configuration index {config} out of range")
        return dev.spec.configuration

    def get_interface_descriptor(self, dev: UsbDevice, intf: int, alt: int, config: int) -> Any:
        interfaces = self.get_configuration_descriptor(dev, config).interfaces
        if not 0 <= intf < len(interfaces) or not 0 <= alt < len(interfaces[intf]):
            raise IndexError(f"interface {intf} alternate setting {alt} out of range")
        return interfaces[intf][alt]

    def get_endpoint_descriptor(self, dev: UsbDevice, ep: int, intf: int, alt: int, config: int) -> Any:
        endpoints = self.get_interface_descriptor(dev, intf, alt, config).endpoints
        if not 0 <= ep < len(endpoints):
            raise IndexError(f"endpoint index {ep} out of range")
        return endpoints[ep]

    # -- handles -------------------------------------------------------------------------------

    @_guard
    def open_device(self, dev: UsbDevice) -> Handle:
        if not dev.alive:
            raise UsbFail(LIBUSB_ERROR_NO_DEVICE)
        if self._access == "denied":
            raise UsbFail(LIBUSB_ERROR_ACCESS, "no udev rule grants access to this device")
        handle = Handle(dev)
        with self._lock:
            self._handles[handle.handle.value] = handle
        return handle

    def close_device(self, dev_handle: Handle) -> None:
        """Never raises (pyusb's dispose does not catch)."""
        if not dev_handle.open:
            return
        dev = dev_handle.device
        with dev.lock:
            for number in list(dev_handle.claimed):
                self._release(dev_handle, number)
            dev_handle.open = False
        self._emu._wire.cancel_handle(dev_handle, TRANSFER_CANCELLED)
        with self._lock:
            self._handles.pop(dev_handle.handle.value, None)

    @staticmethod
    def _live(dev_handle: Handle) -> UsbDevice:
        if not dev_handle.open:
            raise UsbFail(LIBUSB_ERROR_INVALID_PARAM, "handle is closed")
        if not dev_handle.device.alive:
            raise UsbFail(LIBUSB_ERROR_NO_DEVICE)
        return dev_handle.device

    @_guard
    def set_configuration(self, dev_handle: Handle, config_value: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            if config_value not in (0, dev.spec.configuration.bConfigurationValue):
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"no configuration {config_value}")
            if dev.kernel_bound or dev.claims:
                raise UsbFail(LIBUSB_ERROR_BUSY, "an interface is held by a driver or another handle")
            dev.configuration = config_value
            dev.alt.clear()

    @_guard
    def get_configuration(self, dev_handle: Handle) -> int:
        return self._live(dev_handle).configuration

    def _interface_exists(self, dev: UsbDevice, number: int) -> None:
        if dev.configuration == 0 or number not in dev.interface_numbers:
            raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"no interface {number} in the active configuration")

    @_guard
    def claim_interface(self, dev_handle: Handle, intf: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            self._interface_exists(dev, intf)
            if intf in dev_handle.claimed:
                return
            if intf in dev.kernel_bound:
                raise UsbFail(LIBUSB_ERROR_BUSY, "a kernel driver is bound to the interface")
            if intf in dev.claims:
                raise UsbFail(LIBUSB_ERROR_BUSY, "another handle has claimed the interface")
            dev.claims[intf] = dev_handle
            dev_handle.claimed.add(intf)

    def _release(self, dev_handle: Handle, intf: int) -> None:
        dev = dev_handle.device
        dev_handle.claimed.discard(intf)
        if dev.claims.get(intf) is dev_handle:
            del dev.claims[intf]
            dev.alt.pop(intf, None)

    @_guard
    def release_interface(self, dev_handle: Handle, intf: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            if intf not in dev_handle.claimed:
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"interface {intf} is not claimed")
            self._release(dev_handle, intf)
        self._emu._wire.cancel_handle(dev_handle, TRANSFER_CANCELLED, self._endpoints_of(dev, intf))

    @staticmethod
    def _endpoints_of(dev: UsbDevice, intf: int) -> tuple[int, ...]:
        return tuple(ep.bEndpointAddress for alt in dev.interface_alts(intf) for ep in alt.endpoints)

    @_guard
    def set_interface_altsetting(self, dev_handle: Handle, intf: int, altsetting: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            if intf not in dev_handle.claimed:
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"interface {intf} is not claimed")
            alts = dev.interface_alts(intf)
            if not any(a.bAlternateSetting == altsetting for a in alts):
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"interface {intf} has no alternate setting {altsetting}")
            changed = dev.alt.get(intf, 0) != altsetting
            dev.alt[intf] = altsetting
        if changed:
            # The kernel kills the URBs of endpoints whose bandwidth changes.
            self._emu._wire.cancel_handle(dev_handle, TRANSFER_ERROR, self._endpoints_of(dev, intf))

    # -- kernel drivers ------------------------------------------------------------------------

    @_guard
    def is_kernel_driver_active(self, dev_handle: Handle, intf: int) -> bool:
        dev = self._live(dev_handle)
        self._interface_exists(dev, intf)
        return intf in dev.kernel_bound

    @_guard
    def detach_kernel_driver(self, dev_handle: Handle, intf: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            self._interface_exists(dev, intf)
            if intf not in dev.kernel_bound:
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, "no kernel driver is active on the interface")
            dev.kernel_bound.discard(intf)

    @_guard
    def attach_kernel_driver(self, dev_handle: Handle, intf: int) -> None:
        dev = self._live(dev_handle)
        with dev.lock:
            self._interface_exists(dev, intf)
            if intf not in self._emu._kernel_drivers(dev):
                raise UsbFail(LIBUSB_ERROR_NOT_FOUND, "no kernel driver handles this interface")
            if intf in dev.claims or intf in dev.kernel_bound:
                raise UsbFail(LIBUSB_ERROR_BUSY, "the interface is claimed or already bound")
            dev.kernel_bound.add(intf)

    # -- transfers -----------------------------------------------------------------------------

    @_guard
    def ctrl_transfer(self, dev_handle: Handle, bmRequestType: int, bRequest: int, wValue: int,
                      wIndex: int, data: Any, timeout: int) -> int:
        dev = self._live(dev_handle)
        is_in = bool(bmRequestType & 0x80)
        length = len(data) if data is not None else 0
        if (bmRequestType >> 5) & 3 == 0:
            reply = self._standard(dev, bmRequestType, bRequest, wValue, wIndex, length)
        elif (bmRequestType >> 5) & 3 == 2:
            out = b"" if is_in or data is None else bytes(data)
            with dev.lock:
                reply = dev.function.control(bmRequestType, bRequest, wValue, wIndex, out, length)
            if not dev.alive:
                raise UsbFail(LIBUSB_ERROR_NO_DEVICE)
        else:
            raise UsbFail(LIBUSB_ERROR_PIPE, "class requests are not supported")
        if not is_in:
            return length if isinstance(reply, (bytes, bytearray)) else int(reply)
        reply = bytes(reply)[:length]
        if reply:
            memoryview(data).cast("B")[:len(reply)] = reply
        return len(reply)

    def _standard(self, dev: UsbDevice, bm: int, request: int, value: int, index: int, length: int) -> bytes:
        if bm == 0x80 and request == 0x06:  # GET_DESCRIPTOR
            kind, number = value >> 8, value & 0xFF
            if kind == 1:
                return dev.descriptor.pack()
            if kind == 2 and number == 0:
                return dev.spec.configuration.pack()
            if kind == 3:
                if number == 0:
                    return LANGID_DESCRIPTOR
                text = dev.spec.strings.get(number)
                if text is not None:
                    return string_descriptor(text)
            raise UsbFail(LIBUSB_ERROR_PIPE, f"no descriptor {value:#06x}")
        if bm == 0x80 and request == 0x00:  # GET_STATUS (device): self-powered bit
            return bytes(((dev.spec.configuration.bmAttributes >> 6) & 1, 0))
        if bm == 0x80 and request == 0x08:  # GET_CONFIGURATION
            return bytes((dev.configuration,))
        if bm in (0x00, 0x01, 0x02) and request in (0x01, 0x03):  # CLEAR/SET_FEATURE
            return b""
        raise UsbFail(LIBUSB_ERROR_PIPE, f"standard request {bm:#04x}/{request:#04x} not supported")

    def _bulk_function(self, dev_handle: Handle, intf: int) -> Any:
        dev = self._live(dev_handle)
        if intf not in dev_handle.claimed:
            # pyusb claims before bulk I/O; libusb itself would fail like this.
            raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"interface {intf} is not claimed")
        if not hasattr(dev.function, "bulk_write"):
            raise UsbFail(LIBUSB_ERROR_NOT_SUPPORTED, "this device has no bulk endpoints")
        return dev.function

    @_guard
    def bulk_write(self, dev_handle: Handle, ep: int, intf: int, data: Any, timeout: int) -> int:
        return self._bulk_function(dev_handle, intf).bulk_write(ep, bytes(data))

    @_guard
    def bulk_read(self, dev_handle: Handle, ep: int, intf: int, buff: array.array, timeout: int) -> int:
        function = self._bulk_function(dev_handle, intf)
        timeout_s = None if not timeout else timeout / 1000.0
        reply = function.bulk_read(ep, len(buff) * buff.itemsize, timeout_s)
        memoryview(buff).cast("B")[:len(reply)] = reply
        return len(reply)

    @_guard
    def intr_write(self, dev_handle: Handle, ep: int, intf: int, data: Any, timeout: int) -> int:
        raise UsbFail(LIBUSB_ERROR_NOT_SUPPORTED, "interrupt transfers are not emulated")

    @_guard
    def intr_read(self, dev_handle: Handle, ep: int, intf: int, buff: Any, timeout: int) -> int:
        raise UsbFail(LIBUSB_ERROR_NOT_SUPPORTED, "interrupt transfers are not emulated")

    @_guard
    def iso_write(self, dev_handle: Handle, ep: int, intf: int, data: Any, timeout: int) -> int:
        raise UsbFail(LIBUSB_ERROR_NOT_SUPPORTED, "audio streaming is not emulated")

    @_guard
    def iso_read(self, dev_handle: Handle, ep: int, intf: int, buff: Any, timeout: int) -> int:
        raise UsbFail(LIBUSB_ERROR_NOT_SUPPORTED,
                      "pyusb's synchronous iso path is not emulated; stream through iso_lib")

    @_guard
    def clear_halt(self, dev_handle: Handle, ep: int) -> None:
        self._live(dev_handle)

    @_guard
    def reset_device(self, dev_handle: Handle) -> None:
        dev = self._live(dev_handle)
        dev.function.reset()
        with dev.lock:
            for intf in self._emu._kernel_drivers(dev):
                if intf not in dev.claims:
                    dev.kernel_bound.add(intf)

    # -- iso_lib's view of handles -------------------------------------------------------------

    def _resolve(self, t: Transfer) -> tuple[int, Any, int]:
        with self._lock:
            handle = self._handles.get(t.struct.dev_handle or 0)
        if handle is None or not handle.open:
            return LIBUSB_ERROR_INVALID_PARAM, None, 0
        dev = handle.device
        if not dev.alive:
            return LIBUSB_ERROR_NO_DEVICE, None, 0
        with dev.lock:
            found = dev.endpoint(t.endpoint)
            if found is None or found[0] not in handle.claimed:
                return LIBUSB_ERROR_NOT_FOUND, None, 0
            _, ep = found
        if ep.bmAttributes & 3 != 1 or not ep.bEndpointAddress & 0x80:
            return LIBUSB_ERROR_INVALID_PARAM, None, 0
        if dev.spec.role != "camera":
            return LIBUSB_ERROR_NOT_SUPPORTED, None, 0
        w = ep.wMaxPacketSize
        t.handle = handle
        return 0, self._emu._wire, (w & 0x7FF) * (1 + ((w >> 11) & 3))
