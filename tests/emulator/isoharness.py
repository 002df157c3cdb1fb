"""A small libusb-style iso client written for these tests, independent of the driver.

It defines its own ``struct libusb_transfer``, a CFUNCTYPE callback and an event thread, and drives
an emulator's ``iso_lib`` exactly as a C program would drive libusb.
"""

from __future__ import annotations

import ctypes
import threading
import time
from dataclasses import dataclass

import numpy as np


class IsoDesc(ctypes.Structure):
    _fields_ = [("length", ctypes.c_uint), ("actual_length", ctypes.c_uint), ("status", ctypes.c_int)]


class LibusbTransfer(ctypes.Structure):
    _fields_ = [
        ("dev_handle", ctypes.c_void_p), ("flags", ctypes.c_uint8), ("endpoint", ctypes.c_ubyte),
        ("type", ctypes.c_ubyte), ("timeout", ctypes.c_uint), ("status", ctypes.c_int),
        ("length", ctypes.c_int), ("actual_length", ctypes.c_int), ("callback", ctypes.c_void_p),
        ("user_data", ctypes.c_void_p), ("buffer", ctypes.c_void_p), ("num_iso_packets", ctypes.c_int),
        ("iso_packet_desc", IsoDesc * 0),
    ]


class Timeval(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_usec", ctypes.c_long)]


CALLBACK = ctypes.CFUNCTYPE(None, ctypes.POINTER(LibusbTransfer))


@dataclass
class Packet:
    data: bytes     # the packet (only its header in "headers" mode)
    status: int
    transfer: int   # completion order number of the transfer that carried it
    length: int     # actual length on the wire


@dataclass
class Completion:
    """One completed transfer: its status and, per packet, the actual length, status and bytes."""

    order: int
    status: int
    lengths: tuple[int, ...]
    statuses: tuple[int, ...]
    blob: bytes   # the whole buffer (packet i at i * packet_len), or 12 header bytes per packet
    headers_only: bool = False

    def packets(self, packet_len: int) -> list[Packet]:
        stride, keep = (12, 12) if self.headers_only else (packet_len, None)
        return [Packet(self.blob[i * stride:i * stride + min(n, keep or n)], st, self.order, n)
                for i, (n, st) in enumerate(zip(self.lengths, self.statuses))]


def descriptors(t: LibusbTransfer) -> ctypes.Array:
    addr = ctypes.addressof(t) + LibusbTransfer.iso_packet_desc.offset
    return (IsoDesc * t.num_iso_packets).from_address(addr)


class IsoClient:
    """Keeps ``transfers`` x ``packets`` iso transfers in flight on one endpoint and records packets."""

    def __init__(self, dev, endpoint: int, transfers: int = 16, packets: int = 16, packet_len: int = 1920,
                 resubmit: bool = True, submit: bool = True, record: bool | str = True) -> None:
        """``record``: True keeps every packet's bytes, "headers" only the first 12 bytes of each
        packet, False only counts completions."""
        self.backend = dev.backend
        self.lib = dev.backend.iso_lib
        self.ctx = dev.backend.ctx
        dev._ctx.managed_open()
        self.handle = dev._ctx.handle.handle
        self.endpoint = endpoint
        self.packet_len = packet_len
        self.resubmit = resubmit
        self.record = record
        self.counted = 0
        self.lock = threading.Lock()
        self.completed: list[Completion] = []
        self.submit_errors: list[int] = []
        self.completions = 0
        self.outstanding = 0
        self.running = True
        self._cb = CALLBACK(self._on_complete)
        self._buffers = []
        self.transfers = []
        for _ in range(transfers):
            addr = self.lib.libusb_alloc_transfer(packets)
            assert addr
            t = LibusbTransfer.from_address(addr)
            buf = ctypes.create_string_buffer(packets * packet_len)
            self._buffers.append(buf)
            t.dev_handle = self.handle.value
            t.endpoint = endpoint
            t.type = 1
            t.timeout = 0
            t.length = packets * packet_len
            t.callback = ctypes.cast(self._cb, ctypes.c_void_p).value
            t.buffer = ctypes.addressof(buf)
            t.num_iso_packets = packets
            for d in descriptors(t):
                d.length = packet_len
            self.transfers.append(addr)
        self._stop_events = False
        self._thread = threading.Thread(target=self._events, daemon=True)
        self._thread.start()
        if submit:
            self.submit_all()

    def submit_all(self) -> list[int]:
        codes = []
        for addr in self.transfers:
            code = self.lib.libusb_submit_transfer(addr)
            codes.append(code)
            if code == 0:
                with self.lock:
                    self.outstanding += 1
        return codes

    def _events(self) -> None:
        completed = ctypes.c_int(0)
        while not self._stop_events:
            tv = Timeval(0, 50_000)
            self.lib.libusb_handle_events_timeout_completed(self.ctx, ctypes.pointer(tv), ctypes.pointer(completed))

    def _on_complete(self, tp) -> None:
        # Few Python objects per transfer: a long run must not make the process's GC pause long.
        t = tp.contents
        if not self.record:  # count only: a consumer as cheap as a C driver's resubmit loop
            with self.lock:
                self.completions += 1
                self.outstanding -= 1
            self._resubmit(t)
            return
        descs = descriptors(t)
        headers = self.record == "headers"
        if headers:
            blob = b"".join(ctypes.string_at(t.buffer + i * self.packet_len, 12).ljust(12, b"\0")
                            for i in range(t.num_iso_packets))
        else:
            blob = ctypes.string_at(t.buffer, t.num_iso_packets * self.packet_len)
        record = Completion(0, t.status, tuple(d.actual_length for d in descs), tuple(d.status for d in descs),
                            blob, headers)
        with self.lock:
            self.completions += 1
            record.order = self.completions
            self.completed.append(record)
            self.outstanding -= 1
        self._resubmit(t)

    def _resubmit(self, t: LibusbTransfer) -> None:
        if t.status == 0 and self.running and self.resubmit:
            code = self.lib.libusb_submit_transfer(ctypes.addressof(t))
            with self.lock:
                if code == 0:
                    self.outstanding += 1
                else:
                    self.submit_errors.append(code)

    def wait(self, predicate, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if predicate(self):
                    return True
            time.sleep(0.002)
        with self.lock:
            return predicate(self)

    @property
    def statuses(self) -> list[int]:
        return [c.status for c in self.completed]

    @property
    def packet_count(self) -> int:
        """Non-empty packets received so far (call with the lock held, e.g. from a wait predicate)."""
        return sum(sum(1 for n in c.lengths if n) for c in self.completed)

    def all_packets(self) -> list[Packet]:
        with self.lock:
            completed = list(self.completed)
        return [p for c in completed for p in c.packets(self.packet_len)]

    def data_packets(self) -> list[Packet]:
        return [p for p in self.all_packets() if p.length]

    def stop(self, timeout: float = 5.0) -> None:
        """Cancel everything, wait for every transfer to come back, stop the event thread, free."""
        self.running = False
        for addr in self.transfers:
            self.lib.libusb_cancel_transfer(addr)
        self.wait(lambda c: c.outstanding == 0, timeout)
        self._stop_events = True
        self.lib.libusb_interrupt_event_handler(self.ctx)
        self._thread.join(timeout)
        for addr in self.transfers:
            self.lib.libusb_free_transfer(addr)

    def __enter__(self) -> IsoClient:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def header(data: bytes) -> dict:
    """Fields of a Kinect iso packet header."""
    return {"magic": data[0:2], "pad": data[2], "flag": data[3], "byte4": data[4], "seq": data[5],
            "length": (data[6] << 8) | data[7], "ts": int.from_bytes(data[8:12], "little")}


def unpack(data: bytes, bits: int, count: int) -> np.ndarray:
    """MSB-first bit-stream unpacking written for the tests (not the emulator's packer run backwards)."""
    bitstream = np.unpackbits(np.frombuffer(data, dtype=np.uint8))[: count * bits].reshape(count, bits)
    weights = 1 << np.arange(bits - 1, -1, -1, dtype=np.uint32)
    return (bitstream.astype(np.uint32) @ weights).astype(np.uint16)
