"""Isochronous streaming on libusb's asynchronous API, through ctypes, on pyusb's context and handle.

pyusb submits one isochronous transfer per ``read()`` and throws away the per-packet lengths, which
loses data at the Kinect's rates (``reference/usb-transport.md`` §2). This module keeps several
transfers in flight per endpoint as libfreenect does (16 transfers on Linux, 32 packets each), resubmits each from its
completion callback, and hands every completed transfer — all its packets with their actual lengths
and statuses, in order — to a consumer, on one event thread per libusb context.

ctypes pitfalls handled here: exceptions raised in a callback are swallowed by ctypes, so they are
caught, stored and re-raised on the reader's side; the callback object, every transfer and every
buffer stay referenced while submitted; a transfer that never came back is never freed.

The six libusb calls come from ``backend.iso_lib`` when the backend provides one (the emulator) and
otherwise from a private ``ctypes.CDLL`` of the library pyusb loaded (``docs/usb-seam.md``).
"""

from __future__ import annotations

import ctypes
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import DeviceGoneError, KinectError, TransferError, UsbBandwidthError

__all__ = [
    "IsoPacketDescriptor",
    "IsoStream",
    "Timeval",
    "Transfer",
    "default_transfer_counts",
    "load_async_lib",
]

# libusb.h constants
TRANSFER_TYPE_ISOCHRONOUS = 1
TRANSFER_COMPLETED, TRANSFER_ERROR, TRANSFER_TIMED_OUT, TRANSFER_CANCELLED = 0, 1, 2, 3
TRANSFER_STALL, TRANSFER_NO_DEVICE, TRANSFER_OVERFLOW = 4, 5, 6
ERROR_IO, ERROR_NO_DEVICE, ERROR_NOT_FOUND, ERROR_INTERRUPTED, ERROR_NO_MEM = -1, -4, -5, -10, -11
_STATUS_NAMES = {0: "completed", 1: "error", 2: "timed out", 3: "cancelled", 4: "stall", 5: "no device", 6: "overflow"}


class IsoPacketDescriptor(ctypes.Structure):
    """``struct libusb_iso_packet_descriptor``."""

    _fields_ = [("length", ctypes.c_uint), ("actual_length", ctypes.c_uint), ("status", ctypes.c_int)]


class Transfer(ctypes.Structure):
    """``struct libusb_transfer`` (the iso descriptors follow it as a flexible array)."""

    _fields_ = [
        ("dev_handle", ctypes.c_void_p),
        ("flags", ctypes.c_uint8),
        ("endpoint", ctypes.c_ubyte),
        ("type", ctypes.c_ubyte),
        ("timeout", ctypes.c_uint),
        ("status", ctypes.c_int),
        ("length", ctypes.c_int),
        ("actual_length", ctypes.c_int),
        ("callback", ctypes.c_void_p),
        ("user_data", ctypes.c_void_p),
        ("buffer", ctypes.c_void_p),
        ("num_iso_packets", ctypes.c_int),
        ("iso_packet_desc", IsoPacketDescriptor * 0),
    ]


class Timeval(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_usec", ctypes.c_long)]


TRANSFER_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_DESC_OFFSET = Transfer.iso_packet_desc.offset

_libs: dict[str, ctypes.CDLL] = {}
_libs_lock = threading.Lock()


def load_async_lib(backend: Any) -> Any:
    """The asynchronous call table for a pyusb backend (see module docstring)."""
    table = getattr(backend, "iso_lib", None)
    if table is not None:
        return table
    lib = getattr(backend, "lib", None)
    name = getattr(lib, "_name", None)
    if not name:
        raise TransferError("this pyusb backend offers no libusb library for isochronous streaming")
    with _libs_lock:
        cdll = _libs.get(name)
        if cdll is None:
            cdll = ctypes.CDLL(name)  # a private CDLL object: pyusb's prototypes stay untouched
            cdll.libusb_alloc_transfer.argtypes = [ctypes.c_int]
            cdll.libusb_alloc_transfer.restype = ctypes.c_void_p
            cdll.libusb_free_transfer.argtypes = [ctypes.c_void_p]
            cdll.libusb_free_transfer.restype = None
            cdll.libusb_submit_transfer.argtypes = [ctypes.c_void_p]
            cdll.libusb_submit_transfer.restype = ctypes.c_int
            cdll.libusb_cancel_transfer.argtypes = [ctypes.c_void_p]
            cdll.libusb_cancel_transfer.restype = ctypes.c_int
            cdll.libusb_handle_events_timeout_completed.argtypes = [
                ctypes.c_void_p,
                ctypes.POINTER(Timeval),
                ctypes.POINTER(ctypes.c_int),
            ]
            cdll.libusb_handle_events_timeout_completed.restype = ctypes.c_int
            cdll.libusb_interrupt_event_handler.argtypes = [ctypes.c_void_p]  # libusb >= 1.0.21
            cdll.libusb_interrupt_event_handler.restype = None
            _libs[name] = cdll
    return cdll


def default_transfer_counts(platform: str = sys.platform) -> tuple[int, int]:
    """(transfers, packets per transfer) kept in flight.

    libfreenect's choices for Windows (8 × 32) and macOS (4 × 128). On Linux libfreenect keeps 16 × 16
    (32 ms of microframes); a Python process stalls its event thread for longer now and then (garbage
    collection, a thread holding the GIL through a long C call), and in 10-second real-time runs with
    the emulator 16 × 16 lost packets in 3 of 27 runs and 16 × 32 (64 ms) in 1 of 21, so
    Linux gets 16 × 32 — still within libfreenect's limits (≤ 1000 packets, a multiple of 8).
    """
    if platform.startswith("win"):
        return 8, 32
    if platform == "darwin":
        return 4, 128
    return 16, 32


def _ctx_key(ctx: Any) -> Any:
    value = getattr(ctx, "value", None)
    return ("ptr", value) if value is not None else ("obj", id(ctx))


class _EventLoop:
    """One thread calling ``handle_events_timeout_completed`` for a libusb context, while streams use it."""

    POLL_S = 0.1

    def __init__(self, lib: Any, ctx: Any, key: Any) -> None:
        self._lib, self._ctx, self._key = lib, ctx, key
        self._users = 0
        self._thread: threading.Thread | None = None
        self._stop = False
        self._completed = ctypes.c_int(0)
        self.error: str | None = None

    def acquire(self) -> None:
        self._users += 1
        if self._thread is None:
            self._stop = False
            self._completed.value = 0
            self._thread = threading.Thread(target=self._run, name="kinect-usb-events", daemon=True)
            self._thread.start()

    def release(self, timeout: float = 2.0) -> None:
        self._users -= 1
        if self._users > 0 or self._thread is None:
            return
        thread, self._thread = self._thread, None
        self._stop = True
        self._completed.value = 1
        self._lib.libusb_interrupt_event_handler(self._ctx)
        thread.join(timeout)

    def _run(self) -> None:
        tv = Timeval(0, int(self.POLL_S * 1e6))
        tv_ptr, completed_ptr = ctypes.pointer(tv), ctypes.pointer(self._completed)
        while not self._stop:
            rc = self._lib.libusb_handle_events_timeout_completed(self._ctx, tv_ptr, completed_ptr)
            if rc < 0 and rc != ERROR_INTERRUPTED:
                self.error = f"libusb_handle_events failed with {rc}"
                time.sleep(self.POLL_S)


_loops: dict[Any, _EventLoop] = {}
_loops_lock = threading.Lock()


def _acquire_loop(lib: Any, ctx: Any) -> _EventLoop:
    key = (id(lib), _ctx_key(ctx))
    with _loops_lock:
        loop = _loops.get(key)
        if loop is None:
            loop = _loops[key] = _EventLoop(lib, ctx, key)
        loop.acquire()
        return loop


def _release_loop(loop: _EventLoop) -> None:
    with _loops_lock:
        loop.release()


@dataclass
class IsoStats:
    transfers_completed: int = 0
    transfer_errors: int = 0  # completed with a status other than COMPLETED, then resubmitted
    resubmit_failures: int = 0
    callback_cpu_s: float = 0.0  # thread CPU spent in this stream's completion callbacks


class _Slot:
    __slots__ = ("address", "buffer", "desc", "in_flight", "slots", "transfer")

    def __init__(self, address: int, transfer: Transfer, buffer: np.ndarray, packets: int, size: int) -> None:
        self.address = address
        self.transfer = transfer
        self.buffer = buffer
        self.slots = buffer.reshape(packets, size)
        descriptors = (ctypes.c_uint32 * (3 * packets)).from_address(address + _DESC_OFFSET)
        self.desc = np.ctypeslib.as_array(descriptors).reshape(packets, 3)
        self.in_flight = False


#: consumer(slots (n, size) uint8, actual_lengths (n,), statuses (n,), host_time_ns) — runs on the event thread
Consumer = Callable[[np.ndarray, np.ndarray, np.ndarray, int], None]


def _submit_error(rc: int, endpoint: int, packet_size: int, *, first: bool) -> KinectError:
    """The typed error of a failed first submission of a stream's transfers."""
    if rc == ERROR_NO_DEVICE:
        return DeviceGoneError(f"the Kinect is gone: submitting on endpoint {endpoint:#04x} failed")
    if first and rc in (ERROR_IO, ERROR_NO_MEM):
        # usbfs turns EHCI's -ENOSPC (periodic schedule full) into LIBUSB_ERROR_IO, and the kernel
        # running out of schedule memory into LIBUSB_ERROR_NO_MEM. (xHCI reserves bandwidth earlier, when
        # the configuration is set; there a controller that is full leaves the device unconfigured.)
        return UsbBandwidthError(
            f"the USB host controller refused {packet_size} bytes per microframe of isochronous bandwidth for "
            f"endpoint {endpoint:#04x} (libusb error {rc}): another Kinect or camera on the same controller "
            "is probably using it. Plug this Kinect into a port of another USB controller (`lsusb -t` shows "
            "which ports share one), or stream fewer streams.", code=rc)
    return TransferError(f"submitting an isochronous transfer on endpoint {endpoint:#04x} failed ({rc})", code=rc)


class IsoStream:
    """Isochronous IN transfers kept in flight on one endpoint, feeding a consumer in packet order.

    ``on_end(error)`` is called (on the event thread) once the stream can deliver nothing more: after an
    unplug (:class:`DeviceGoneError`), a consumer exception, or when every transfer failed to resubmit.
    """

    def __init__(
        self,
        backend: Any,
        handle: int,
        endpoint: int,
        packet_size: int,
        consumer: Consumer,
        on_end: Callable[[BaseException], None],
        *,
        transfers: int | None = None,
        packets: int | None = None,
    ) -> None:
        default_transfers, default_packets = default_transfer_counts()
        self.transfers = default_transfers if transfers is None else transfers
        self.packets = default_packets if packets is None else packets
        # libfreenect's rule (usb_libusb10.h): packets x transfers <= 1000, packets a multiple of 8
        if self.transfers < 2 or self.packets < 8 or self.packets % 8 or self.transfers * self.packets > 1000:
            raise ValueError(
                f"transfers x packets_per_transfer = {self.transfers} x {self.packets}: need at least 2 transfers, "
                "packets a multiple of 8, and at most 1000 packets in flight"
            )
        if packet_size <= 0:
            raise ValueError(f"endpoint {endpoint:#04x} has no isochronous bandwidth (max packet size {packet_size})")
        self._lib = load_async_lib(backend)
        self._ctx = backend.ctx
        self._handle = handle
        self.endpoint = endpoint
        self.packet_size = packet_size
        self._consumer = consumer
        self._on_end = on_end
        self._callback = TRANSFER_CALLBACK(self._complete)  # referenced for the stream's whole life
        self._callback_address = ctypes.cast(self._callback, ctypes.c_void_p).value
        self._slots: dict[int, _Slot] = {}
        self._lock = threading.Lock()
        self._returned = threading.Condition(self._lock)
        self._stopping = False
        self._end_reason: BaseException | None = None  # why the stream cannot go on
        self._broken = False  # the consumer raised: deliver nothing more
        self._ended = False  # readers were told
        self._loop: _EventLoop | None = None
        self.stats = IsoStats()
        self.error: BaseException | None = None

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Allocate, fill and submit every transfer; the event thread starts with the first stream."""
        self._loop = _acquire_loop(self._lib, self._ctx)
        try:
            for _ in range(self.transfers):
                self._slots_add()
            with self._lock:
                for index, slot in enumerate(self._slots.values()):
                    rc = self._lib.libusb_submit_transfer(slot.address)
                    if rc != 0:
                        raise _submit_error(rc, self.endpoint, self.packet_size, first=index == 0)
                    slot.in_flight = True
        except BaseException:
            self.stop()
            raise

    def _slots_add(self) -> None:
        address = self._lib.libusb_alloc_transfer(self.packets)
        if not address:
            raise TransferError("libusb_alloc_transfer failed (out of memory)")
        transfer = Transfer.from_address(address)
        buffer = np.zeros(self.packets * self.packet_size, dtype=np.uint8)
        slot = _Slot(address, transfer, buffer, self.packets, self.packet_size)
        self._slots[address] = slot  # before any use: free() below finds it on failure
        transfer.dev_handle = self._handle
        transfer.flags = 0
        transfer.endpoint = self.endpoint
        transfer.type = TRANSFER_TYPE_ISOCHRONOUS
        transfer.timeout = 0
        transfer.length = buffer.size
        transfer.callback = self._callback_address
        transfer.user_data = None
        transfer.buffer = buffer.ctypes.data
        transfer.num_iso_packets = self.packets
        slot.desc[:, 0] = self.packet_size

    def stop(self, timeout: float = 2.0) -> None:
        """Cancel every transfer, wait until all came back, free them. Safe to call twice and after an unplug.

        A transfer still out after ``timeout`` seconds is leaked rather than freed under libusb.
        """
        with self._lock:
            self._stopping = True
            in_flight = [s.address for s in self._slots.values() if s.in_flight]
        for address in in_flight:
            self._lib.libusb_cancel_transfer(address)  # NOT_FOUND if it completed meanwhile: fine
        deadline = time.monotonic() + timeout
        with self._lock:
            while any(s.in_flight for s in self._slots.values()):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._returned.wait(min(remaining, 0.05))
            for address in [a for a, s in self._slots.items() if not s.in_flight]:
                self._lib.libusb_free_transfer(address)
                del self._slots[address]
        if self._loop is not None:
            loop, self._loop = self._loop, None
            _release_loop(loop)

    @property
    def in_flight(self) -> int:
        with self._lock:
            return sum(s.in_flight for s in self._slots.values())

    # --- the callback, on the event thread ---------------------------------------------------------
    def _complete(self, address: int) -> None:
        started = time.thread_time()
        try:
            self._handle_completion(address)
        except BaseException as err:
            with self._lock:
                slot = self._slots.get(address)
                if slot is not None:
                    slot.in_flight = False
                self._returned.notify_all()
            self._end(err, at_once=True)  # the consumer is broken: nothing more can be delivered
        finally:
            self.stats.callback_cpu_s += time.thread_time() - started

    def _handle_completion(self, address: int) -> None:
        slot = self._slots[address]
        status = slot.transfer.status
        if status == TRANSFER_COMPLETED:
            self.stats.transfers_completed += 1
            # also after an unplug was seen: transfers the device completed before it carry real data
            if not self._stopping and not self._broken:
                host_ns = time.time_ns()
                self._consumer(slot.slots, slot.desc[:, 1].copy(), slot.desc[:, 2].copy(), host_ns)
        elif status in (TRANSFER_NO_DEVICE, TRANSFER_CANCELLED):
            with self._lock:
                slot.in_flight = False
                stopping = self._stopping
                self._returned.notify_all()
            if status == TRANSFER_NO_DEVICE or not stopping:
                # an unrequested CANCELLED is how macOS reports an unplug (libfreenect's comment)
                self._end(DeviceGoneError(f"the Kinect is gone: endpoint {self.endpoint:#04x} reported no device"))
            else:
                self._end_if_drained()
            return
        else:
            self.stats.transfer_errors += 1  # libfreenect: resubmit; macOS produces random errors
        with self._lock:
            if self._stopping or self._end_reason is not None:
                slot.in_flight = False
                self._returned.notify_all()
                rc = None
            else:
                rc = self._lib.libusb_submit_transfer(address)
                if rc != 0:
                    slot.in_flight = False
                    self.stats.resubmit_failures += 1
                    self._returned.notify_all()
        if rc is None:
            self._end_if_drained()
        elif rc == ERROR_NO_DEVICE:
            self._end(DeviceGoneError(f"the Kinect is gone: resubmitting on endpoint {self.endpoint:#04x} failed"))
        elif rc != 0 and not self.in_flight:
            self._end(TransferError(f"every transfer on endpoint {self.endpoint:#04x} failed to resubmit", code=rc))

    def _end(self, error: BaseException, *, at_once: bool = False) -> None:
        """The stream cannot go on. Readers hear of it once every transfer is back, so the data of
        transfers the device completed before an unplug is still delivered first."""
        with self._lock:
            if self._end_reason is None:
                self._end_reason = error
            if at_once:
                self._broken = True
        self._end_if_drained(force=at_once)

    def _end_if_drained(self, force: bool = False) -> None:
        with self._lock:
            if self._end_reason is None or self._ended:
                return
            if not force and any(s.in_flight for s in self._slots.values()):
                return
            self._ended = True
            self.error = error = self._end_reason
        self._on_end(error)


def status_name(status: int) -> str:
    return _STATUS_NAMES.get(status, str(status))
