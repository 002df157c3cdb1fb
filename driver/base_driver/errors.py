"""The base driver's exception tree.

Every error :mod:`base_driver` raises is a :class:`BaseError`, and each leaf is also the builtin a
caller would naturally catch::

    BaseError
    ├── BaseTimeoutError (TimeoutError)      start() or clear_errors() waited too long for the axes
    ├── HeartbeatLostError (ConnectionError) an axis stopped sending heartbeats: the base was stopped
    ├── AxisError (RuntimeError)             an axis reports error bits or left closed-loop control:
    │                                        the base was stopped (``node_id``, ``axis_error``, ``state``)
    ├── EstopError (RuntimeError)            estop() is in force until clear_errors()
    ├── BusError (OSError)                   python-can could not send (the adapter's error chained)
    ├── NotRunningError (RuntimeError)       a command before start() or after close()
    └── ProtocolError (ValueError)           a CAN Simple frame of the wrong length

python-can's exceptions are chained with ``raise … from``. Malformed frames that arrive on the bus are
counted (``state().malformed``), never raised on python-can's receive thread.
"""

from __future__ import annotations

__all__ = [
    "AxisError",
    "BaseError",
    "BaseTimeoutError",
    "BusError",
    "EstopError",
    "HeartbeatLostError",
    "NotRunningError",
    "ProtocolError",
]


class BaseError(Exception):
    """Base of every error raised by :mod:`base_driver`."""


class BaseTimeoutError(BaseError, TimeoutError):
    """The axes did not answer (heartbeat, state change) within the timeout."""


class HeartbeatLostError(BaseError, ConnectionError):
    """No heartbeat from an axis for longer than ``heartbeat_timeout_s``; the base was commanded to stop.

    ``node_ids`` lists the silent axes.
    """

    def __init__(self, message: str, node_ids: tuple[int, ...] = ()) -> None:
        super().__init__(message)
        self.node_ids = node_ids


class AxisError(BaseError, RuntimeError):
    """An axis reports an error, or dropped out of closed-loop control; the base was stopped.

    ``node_id``, ``axis_error`` (the 32-bit error word) and ``state`` (the axis state) say which and why.
    """

    def __init__(self, message: str, node_id: int = -1, axis_error: int = 0, state: int = 0) -> None:
        super().__init__(message)
        self.node_id = node_id
        self.axis_error = axis_error
        self.state = state


class EstopError(BaseError, RuntimeError):
    """The base was emergency-stopped; call ``clear_errors()`` to drive again."""


class BusError(BaseError, OSError):
    """Sending on the CAN bus failed."""


class NotRunningError(BaseError, RuntimeError):
    """The base is not running: start() it (or use ``with``), or it was closed."""


class ProtocolError(BaseError, ValueError):
    """A CAN Simple frame with the wrong length or flags."""
