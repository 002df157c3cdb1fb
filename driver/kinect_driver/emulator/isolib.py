"""The six libusb asynchronous calls the driver streams through (docs/usb-seam.md §2), in Python.

Transfers live in ctypes memory laid out as libusb's ``struct libusb_transfer`` (iso packet
descriptors at byte 60 on x86_64), so the driver's own ctypes definitions read and write them as they
would real libusb ones. Completed transfers are queued by the wire thread; their callbacks run on
whichever thread calls ``libusb_handle_events_timeout_completed``, in completion order, with no lock
held, so a callback may resubmit.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from .constants import (
    LIBUSB_ERROR_BUSY,
    LIBUSB_ERROR_INVALID_PARAM,
    LIBUSB_ERROR_IO,
    LIBUSB_ERROR_NOT_FOUND,
    TRANSFER_TYPE_ISOCHRONOUS,
)
from .controller import HostController


class IsoPacketDescriptor(ctypes.Structure):
    """``struct libusb_iso_packet_descriptor``."""

    _fields_ = [("length", ctypes.c_uint), ("actual_length", ctypes.c_uint), ("status", ctypes.c_int)]


class TransferStruct(ctypes.Structure):
    """``struct libusb_transfer`` with its flexible array of iso packet descriptors."""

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


_DESC_OFFSET = TransferStruct.iso_packet_desc.offset
_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p)

IDLE, QUEUED, FILLING = 0, 1, 2


class Transfer:
    """Bookkeeping of one allocated transfer (the C memory plus what the emulator knows of it)."""

    __slots__ = (
        "_buf_cache",
        "addr",
        "cancel_status",
        "credit",
        "desc",
        "earliest_mf",
        "endpoint",
        "frames",
        "handle",
        "length",
        "lengths",
        "memory",
        "n",
        "n_alloc",
        "state",
        "struct",
        "uniform",
        "wire",
    )

    def __init__(self, iso_packets: int) -> None:
        size = _DESC_OFFSET + ctypes.sizeof(IsoPacketDescriptor) * iso_packets
        self.memory = ctypes.create_string_buffer(max(size, ctypes.sizeof(TransferStruct)))
        self.addr = ctypes.addressof(self.memory)
        self.struct = TransferStruct.from_address(self.addr)
        self.n_alloc = iso_packets
        # Columns: length, actual_length, status (the status column is written as uint32 bit patterns).
        self.desc = np.frombuffer(self.memory, dtype=np.uint32, count=3 * iso_packets,
                                  offset=_DESC_OFFSET).reshape(iso_packets, 3)
        self.state = IDLE
        self.frames: list = []  # history records of the frames whose packets this transfer carries
        self.cancel_status: int | None = None
        self.earliest_mf = 0
        self.credit = 0
        self.n = 0
        self.endpoint = 0
        self.handle: Any = None
        self.wire: Any = None
        self.lengths = np.zeros(0, dtype=np.int64)
        self.length = 0
        self.uniform = 0
        self._buf_cache: tuple[int, int, np.ndarray] | None = None

    def buffer_view(self) -> np.ndarray:
        """The driver's buffer as a writable uint8 array (cached per address and length)."""
        addr, length = self.struct.buffer or 0, self.length
        cache = self._buf_cache
        if cache is None or cache[0] != addr or cache[1] != length:
            array = np.ctypeslib.as_array((ctypes.c_ubyte * length).from_address(addr))
            cache = (addr, length, array)
            self._buf_cache = cache
        return cache[2]


def as_address(value: Any) -> int:
    """An int address from what a caller may pass for a pointer: int, c_void_p, ctypes pointer, byref."""
    if value is None:
        return 0
    if isinstance(value, int):
        return value
    if isinstance(value, ctypes.c_void_p):
        return value.value or 0
    if hasattr(value, "contents"):
        return ctypes.addressof(value.contents)
    if hasattr(value, "_obj"):  # ctypes.byref(...)
        return ctypes.addressof(value._obj)
    if isinstance(value, ctypes.Structure):
        return ctypes.addressof(value)
    return int(value)


def _deref(value: Any) -> Any:
    if value is None:
        return None
    if hasattr(value, "contents"):
        return value.contents
    if hasattr(value, "_obj"):
        return value._obj
    return value


class EventContext:
    """The ``ctx`` handed to the driver: the completion queue its event thread drains."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._completed: deque[tuple[Transfer, int]] = deque()
        self._interrupted = False

    def complete(self, transfers: list[tuple[Transfer, int]]) -> None:
        """Queue finished transfers (with their final status) and wake the event thread."""
        with self._cond:
            self._completed.extend(transfers)
            self._cond.notify_all()

    def interrupt(self) -> None:
        with self._cond:
            self._interrupted = True
            self._cond.notify_all()

    def take(self, timeout: float) -> list[tuple[Transfer, int]]:
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._cond:
            while not self._completed and not self._interrupted:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
            self._interrupted = False
            items = list(self._completed)
            self._completed.clear()
        return items

    def __repr__(self) -> str:
        return f"<emulated libusb context at {id(self):#x}>"


class CallerClock:
    """Thread CPU seconds a libusb stand-in spends on its callers' threads: the calls it is asked to
    clock, less the callbacks it runs from them (those are the caller's own work)."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def clocked(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any) -> Any:
            t0 = time.thread_time()
            try:
                return fn(*args)
            finally:
                self.seconds += time.thread_time() - t0  # under the GIL
        call.__name__ = fn.__name__
        return call

    def outside(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn`` (a callback) without counting it."""
        t0 = time.thread_time()
        try:
            return fn(*args)
        finally:
            self.seconds -= time.thread_time() - t0


def handle_events(ctx: EventContext, event_lock: threading.RLock, tv: Any, completed: Any,
                  run_callback: Callable[[Transfer, int], None]) -> int:
    """``libusb_handle_events_timeout_completed`` over ``ctx``: 0 at once if ``*completed`` is set,
    else wait up to ``tv`` for completions and run their callbacks on this thread, in order."""
    flag = _deref(completed)
    if flag is not None and getattr(flag, "value", flag):
        return 0
    timeval = _deref(tv)
    timeout = 60.0 if timeval is None else timeval.tv_sec + timeval.tv_usec / 1e6
    # As libusb's event lock: one thread handles a context's events at a time, so callbacks run in
    # completion order even with several event threads.
    deadline = time.monotonic() + max(timeout, 0.0)
    if not event_lock.acquire(timeout=max(timeout, 0.0)):
        return 0
    try:
        for transfer, status in ctx.take(deadline - time.monotonic()):
            run_callback(transfer, status)
    finally:
        event_lock.release()
    return 0


# resolve(transfer) -> (0, wire, max packet size) or (libusb error, None, 0); sets transfer.handle.
Resolver = Callable[[Transfer], tuple[int, Any, int]]


class LibusbTable:
    """libusb's six asynchronous calls as plain functions named and behaving as libusb's
    (usb-seam.md §2), over transfers laid out as libusb's in this process's memory. Entries are plain
    functions, so a caller may set ``argtypes``/``restype`` on them as on a CDLL without effect.
    Callbacks run on the thread that handles events, in completion order. A subclass says what
    submitting (``_submit``), cancelling (``_cancel``), freeing (``_freed``) and completing
    (``_run_callback``) mean."""

    def __init__(self, ctx: EventContext) -> None:
        self.ctx = ctx
        self._transfers: dict[int, Transfer] = {}
        self._lock = threading.Lock()
        self._callbacks: dict[int, Any] = {}
        self._event_lock = threading.RLock()
        self.clock = CallerClock()
        clocked = self.clock.clocked

        def libusb_alloc_transfer(iso_packets: int) -> int:
            if not isinstance(iso_packets, int) or iso_packets < 0:
                return 0
            transfer = Transfer(iso_packets)
            with self._lock:
                self._transfers[transfer.addr] = transfer
            return transfer.addr

        def libusb_free_transfer(transfer: Any) -> None:
            addr = as_address(transfer)
            with self._lock:
                found = self._transfers.pop(addr, None)
            if found is not None:
                self._freed(addr)

        @clocked
        def libusb_submit_transfer(transfer: Any) -> int:
            return self._submit(as_address(transfer))

        def libusb_cancel_transfer(transfer: Any) -> int:
            t = self.lookup(as_address(transfer))
            return LIBUSB_ERROR_NOT_FOUND if t is None else self._cancel(t)

        @clocked
        def libusb_handle_events_timeout_completed(ctx: Any, tv: Any, completed: Any) -> int:
            return handle_events(self.ctx, self._event_lock, tv, completed, self._run_callback)

        def libusb_interrupt_event_handler(ctx: Any) -> None:
            self.ctx.interrupt()

        self.libusb_alloc_transfer = libusb_alloc_transfer
        self.libusb_free_transfer = libusb_free_transfer
        self.libusb_submit_transfer = libusb_submit_transfer
        self.libusb_cancel_transfer = libusb_cancel_transfer
        self.libusb_handle_events_timeout_completed = libusb_handle_events_timeout_completed
        self.libusb_interrupt_event_handler = libusb_interrupt_event_handler

    def caller_cpu_seconds(self) -> float:
        """Thread CPU seconds this stand-in for libusb used on its callers' threads (submitting, event
        handling), the callbacks it ran excluded: on a real Kinect that work is libusb's and the kernel's."""
        return self.clock.seconds

    def lookup(self, addr: int) -> Transfer | None:
        with self._lock:
            return self._transfers.get(addr)

    def _submit(self, addr: int) -> int:
        raise NotImplementedError

    def _cancel(self, t: Transfer) -> int:
        raise NotImplementedError

    def _freed(self, addr: int) -> None:
        """A transfer was freed (nothing to do by default)."""

    def _run_callback(self, t: Transfer, status: int) -> None:
        raise NotImplementedError

    def _call_back(self, t: Transfer) -> None:
        """Run the transfer's callback, if it has one; its time is the driver's own work."""
        address = t.struct.callback
        if not address:
            return
        fn = self._callbacks.get(address)
        if fn is None:
            fn = self._callbacks[address] = _CALLBACK(address)
        self.clock.outside(fn, t.addr)


class IsoLib(LibusbTable):
    """The ``iso_lib`` table of the in-process emulator's backend.

    ``resolve(transfer)`` (given by the backend) checks the handle and endpoint of a transfer being
    submitted and returns ``(0, wire, max packet size)`` or ``(libusb error, None, 0)``.
    """

    def __init__(self, ctx: EventContext, resolve: Resolver, controller: HostController | None = None) -> None:
        super().__init__(ctx)
        self._resolve = resolve
        self.controller = controller if controller is not None else HostController()
        self._in_flight: dict[int, int] = {}  # endpoint -> transfers queued (its bandwidth is held while > 0)

    def _cancel(self, t: Transfer) -> int:
        return LIBUSB_ERROR_NOT_FOUND if t.wire is None else t.wire.cancel(t)

    def _submit(self, addr: int) -> int:
        t = self.lookup(addr)
        if t is None:
            return LIBUSB_ERROR_INVALID_PARAM
        if t.state != IDLE:
            return LIBUSB_ERROR_BUSY
        s = t.struct
        n = s.num_iso_packets
        if s.type != TRANSFER_TYPE_ISOCHRONOUS or not 0 < n <= t.n_alloc or not s.buffer or s.length < 0:
            return LIBUSB_ERROR_INVALID_PARAM
        lengths = t.desc[:n, 0].astype(np.int64)
        if int(lengths.sum()) > s.length:
            return LIBUSB_ERROR_INVALID_PARAM
        t.n, t.endpoint, t.length, t.lengths = n, s.endpoint, s.length, lengths
        t.uniform = int(lengths[0]) if bool((lengths == lengths[0]).all()) else 0
        code, wire, max_packet = self._resolve(t)
        if code:
            return code
        if int(lengths.max()) > max_packet:
            return LIBUSB_ERROR_INVALID_PARAM
        with self._lock:
            # as EHCI: the URB that would overcommit the periodic schedule is refused (-ENOSPC),
            # which libusb's Linux backend reports as LIBUSB_ERROR_IO
            if not self._in_flight.get(t.endpoint) and not self.controller.reserve((id(self), t.endpoint), max_packet):
                return LIBUSB_ERROR_IO
            self._in_flight[t.endpoint] = self._in_flight.get(t.endpoint, 0) + 1
        t.wire = wire
        code = wire.enqueue(t)
        if code:
            self._returned(t.endpoint)
        return code

    def _returned(self, endpoint: int) -> None:
        with self._lock:
            left = self._in_flight.get(endpoint, 0) - 1
            self._in_flight[endpoint] = max(left, 0)
            if left <= 0:
                self.controller.release((id(self), endpoint))

    def _run_callback(self, t: Transfer, status: int) -> None:
        s = t.struct
        s.status = status
        n = t.n
        if status != 0:
            t.desc[:n, 1] = 0
            t.desc[:n, 2] = status
        s.actual_length = int(t.desc[:n, 1].sum())
        t.state = IDLE
        t.cancel_status = None
        self._returned(t.endpoint)
        self._call_back(t)


__all__ = ["FILLING", "IDLE", "QUEUED", "CallerClock", "EventContext", "IsoLib", "IsoPacketDescriptor", "LibusbTable",
           "Transfer", "TransferStruct", "as_address", "handle_events"]
