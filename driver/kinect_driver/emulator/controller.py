"""The host controller's periodic bandwidth, shared by every device on it.

A USB 2.0 high-speed controller gives periodic (isochronous + interrupt) transfers at most 80 % of each
125 µs microframe (USB 2.0 §5.6.4): 7500 B × 0.8 = 6000 B. Each Kinect camera endpoint asks for
wMaxPacketSize 0x0BC0 = 2 × 960 = 1920 B per microframe, so one Kinect streaming depth + IR holds 3840 B
and a second Kinect on the same controller gets one stream, not two. An EHCI controller refuses the
isochronous URB that would overcommit it (usb_submit_urb → -ENOSPC), which libusb's Linux backend
reports as LIBUSB_ERROR_IO; that is what the emulated controller does.

Several :class:`~kinect_driver.emulator.Emulator` instances given the same :class:`HostController` sit on
one controller; by default each has its own. Accounting is payload bytes per microframe (the
per-transaction protocol overhead is left out), reserved when an endpoint's first transfer is queued and
released when its last one has come back.
"""

from __future__ import annotations

import threading

__all__ = ["HIGH_SPEED_PERIODIC_BYTES", "HostController"]

HIGH_SPEED_PERIODIC_BYTES = 6000  # 80 % of a 7500-byte high-speed microframe


class HostController:
    """Periodic bandwidth of one USB 2.0 controller, in bytes per microframe."""

    def __init__(self, periodic_bytes: int = HIGH_SPEED_PERIODIC_BYTES, *, used_elsewhere: int = 0) -> None:
        """``used_elsewhere``: bytes per microframe already held by devices that are not emulated
        (a webcam, a sound card); lets one emulator show what a crowded controller does."""
        for name, value in (("periodic_bytes", periodic_bytes), ("used_elsewhere", used_elsewhere)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"HostController {name} must be an integer >= 0 bytes per microframe, got {value!r}")
        if used_elsewhere > periodic_bytes:
            raise ValueError(f"used_elsewhere ({used_elsewhere}) exceeds the controller's {periodic_bytes} bytes")
        self.periodic_bytes = periodic_bytes
        self.used_elsewhere = used_elsewhere
        self._held: dict[object, int] = {}
        self._lock = threading.Lock()

    @property
    def free(self) -> int:
        with self._lock:
            return self.periodic_bytes - self.used_elsewhere - sum(self._held.values())

    def reserve(self, owner: object, size: int) -> bool:
        """Hold ``size`` bytes per microframe for ``owner`` (idempotent); False if they are not there."""
        with self._lock:
            if owner in self._held:
                return True
            if self.used_elsewhere + sum(self._held.values()) + size > self.periodic_bytes:
                return False
            self._held[owner] = size
            return True

    def release(self, owner: object) -> None:
        with self._lock:
            self._held.pop(owner, None)

    def __repr__(self) -> str:
        return f"<HostController {self.free}/{self.periodic_bytes} B per microframe free>"
