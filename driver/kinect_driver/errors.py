"""The driver's exception tree.

Every error the driver raises is a :class:`KinectError`, and each leaf is also the builtin a caller
would naturally catch, so ``except TimeoutError`` or ``except PermissionError`` work too::

    KinectError
    ├── KinectTimeoutError (TimeoutError)      a blocking call ran out of time
    │   └── CommandTimeoutError (+ProtocolError) the camera never answered a command
    ├── DeviceGoneError (ConnectionError)      the device was unplugged (or reset) under us
    ├── DeviceNotFoundError (LookupError)      no Kinect matches
    ├── DeviceBusyError (OSError)              another process (or a kernel driver) holds the interface
    ├── UsbAccessError (PermissionError)       no permission to open the device: install the udev rules
    ├── LibusbMissingError (ImportError)       no libusb-1.0 to talk to USB with
    ├── TransferError (OSError)                any other USB failure, with libusb's code
    │   └── UsbBandwidthError                  the host controller has no isochronous bandwidth left
    ├── ProtocolError                          the device answered, but not as the protocol says
    ├── StreamClosedError                      reading a stream that was stopped
    └── MotorUnavailableError (RuntimeError)   tilt/LED/accelerometer cannot be reached on this device
        └── FirmwareMissingError (+FileNotFoundError) 1473/K4W: no audio firmware to upload

USB errors from pyusb are translated by :func:`kinect_driver.usb.translate_usb_error` and chained with
``raise … from``.
"""

from __future__ import annotations

__all__ = [
    "CommandTimeoutError",
    "DeviceBusyError",
    "DeviceGoneError",
    "DeviceNotFoundError",
    "FirmwareMissingError",
    "KinectError",
    "KinectTimeoutError",
    "LibusbMissingError",
    "MotorUnavailableError",
    "ProtocolError",
    "StreamClosedError",
    "TransferError",
    "UsbAccessError",
    "UsbBandwidthError",
]


class KinectError(Exception):
    """Base of every error raised by :mod:`kinect_driver`."""


class KinectTimeoutError(KinectError, TimeoutError):
    """A blocking call did not complete within its timeout."""


class ProtocolError(KinectError):
    """The device's reply broke the protocol (magic, command, tag, length, NACK)."""


class CommandTimeoutError(KinectTimeoutError, ProtocolError):
    """The camera did not answer a command within the timeout."""


class DeviceGoneError(KinectError, ConnectionError):
    """The device disappeared (unplugged, reset or re-enumerated) while in use."""


class DeviceNotFoundError(KinectError, LookupError):
    """No Kinect matches the request."""


class DeviceBusyError(KinectError, OSError):
    """The interface is claimed by someone else (another process or a kernel driver)."""


class UsbAccessError(KinectError, PermissionError):
    """The operating system refused access to the device."""


class LibusbMissingError(KinectError, ImportError):
    """No usable libusb-1.0 library was found."""


class TransferError(KinectError, OSError):
    """A USB transfer failed for a reason not covered by a more specific error.

    ``code`` is libusb's error or transfer-status code when known.
    """

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.code = code


class UsbBandwidthError(TransferError):
    """The USB host controller refused the stream's isochronous bandwidth.

    One Kinect streaming depth + IR holds 3840 of the 6000 bytes per microframe a USB 2.0 controller
    gives periodic transfers, so a second Kinect (or a webcam) on the same controller leaves too little.
    """


class StreamClosedError(KinectError):
    """The stream was stopped or its device closed."""


class MotorUnavailableError(KinectError, RuntimeError):
    """Tilt, LED or accelerometer cannot be reached on this device."""


class FirmwareMissingError(MotorUnavailableError, FileNotFoundError):
    """Model 1473 / Kinect for Windows: the audio firmware (audios.bin) was not found."""
