"""The laser driver's exception tree.

Every error :mod:`laser_driver` raises is a :class:`LaserError`, and each leaf is also the builtin a
caller would naturally catch (``except TimeoutError``, ``except ConnectionError`` …)::

    LaserError
    ├── LaserTimeoutError (TimeoutError)       a blocking call ran out of time (no reply, no scan)
    ├── DeviceGoneError (ConnectionError)      the sensor was unplugged (or its port closed) under us
    ├── DeviceNotFoundError (LookupError)      no Hokuyo found
    │   └── PortNotFoundError (+FileNotFoundError)  the named port does not exist
    ├── PortBusyError (OSError)                another process holds the port (exclusive lock)
    ├── PortAccessError (PermissionError)      no permission to open the port: install the udev rules
    ├── ProtocolError                          the sensor answered, but not as SCIP 2.0 says
    │   └── ChecksumError                      a line's check character is wrong
    ├── CommandError                           the sensor refused a command (``status`` code)
    ├── SensorFaultError (RuntimeError)        the sensor reports a hardware fault (status 50-97)
    └── StreamClosedError                      reading a scan stream that was stopped

pyserial's exceptions are translated in :mod:`laser_driver.laser` and chained with ``raise … from``.
"""

from __future__ import annotations

__all__ = [
    "ChecksumError",
    "CommandError",
    "DeviceGoneError",
    "DeviceNotFoundError",
    "LaserError",
    "LaserTimeoutError",
    "PortAccessError",
    "PortBusyError",
    "PortNotFoundError",
    "ProtocolError",
    "SensorFaultError",
    "StreamClosedError",
]


class LaserError(Exception):
    """Base of every error raised by :mod:`laser_driver`."""


class LaserTimeoutError(LaserError, TimeoutError):
    """A blocking call did not complete within its timeout."""


class DeviceGoneError(LaserError, ConnectionError):
    """The sensor disappeared (unplugged, or its port went away) while in use."""


class DeviceNotFoundError(LaserError, LookupError):
    """No Hokuyo laser matches the request."""


class PortNotFoundError(DeviceNotFoundError, FileNotFoundError):
    """The serial port named does not exist."""


class PortBusyError(LaserError, OSError):
    """Another process holds the port (pyserial's exclusive lock failed; often ModemManager)."""


class PortAccessError(LaserError, PermissionError):
    """The operating system refused to open the port."""


class ProtocolError(LaserError):
    """The sensor's reply broke SCIP 2.0 (framing, lengths, characters, an unexpected echo).

    ``bad_lines`` counts the lines of the reply found with a wrong check character (0 if none or
    not checked).
    """

    def __init__(self, message: str, bad_lines: int = 0) -> None:
        super().__init__(message)
        self.bad_lines = bad_lines


class ChecksumError(ProtocolError):
    """A line's check character does not match its content."""


class CommandError(LaserError):
    """The sensor answered a command with an error status.

    ``command`` is the command sent (without LF), ``status`` the two-character status it answered.
    """

    def __init__(self, message: str, command: str = "", status: str = "") -> None:
        super().__init__(message)
        self.command = command
        self.status = status


class SensorFaultError(LaserError, RuntimeError):
    """The sensor reports a hardware fault (laser or motor) while scanning. ``status`` is its code."""

    def __init__(self, message: str, status: str = "") -> None:
        super().__init__(message)
        self.status = status


class StreamClosedError(LaserError):
    """The scan stream was stopped or its laser closed."""
