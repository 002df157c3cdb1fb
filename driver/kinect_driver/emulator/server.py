"""An emulated Kinect in its own process: one :class:`Emulator`'s USB served on a Unix socket.

``kinectd emulate SCENE --socket PATH`` runs this; a driver in another process opens the device as
``emu+unix://PATH`` (:mod:`.client`). Every pyusb backend call goes over the link and runs on the
emulator's real backend here; isochronous transfers are mirrored: the client's ``submit`` submits a
transfer of the same shape to this emulator's ``iso_lib``, and its completion (status, per-packet
lengths and statuses, the buffer) travels back. One client at a time; when it goes away its handles
are closed (as the kernel does for a process that exits) and the next one is accepted.

The server speaks first: ``("hello", {serial, model, firmware_image, repr})``, or ``("busy", why)``
when another driver is connected. Then the client sends ``("call", id, name, args)`` (a pyusb
backend call), ``("submit", id, transfer, fields, lengths)``, ``("cancel", id, transfer)`` and
``("free", transfer)``; the server answers with ``("reply", id, result)`` and sends
``("done", transfer, status, packets, descriptors)`` with the buffer as payload when a transfer completes.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import socket
import stat
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import usb.core

from .bus import Handle, UsbDevice
from .constants import LIBUSB_ERROR_NOT_FOUND, TRANSFER_TYPE_ISOCHRONOUS
from .isolib import TransferStruct
from .link import Buffer, Link, LinkClosed, Ref

if TYPE_CHECKING:
    from .emulator import Emulator

__all__ = ["SCHEME", "EmulatorServer"]

log = logging.getLogger(__name__)

SCHEME = "emu+unix"
_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p)


class _Timeval(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_usec", ctypes.c_long)]


class EmulatorServer:
    """Serves ``emulator`` on the Unix socket ``path`` (created with mode 0600) until closed.

    ``url`` is what a driver opens. A stale socket file at ``path`` is replaced; any other file
    there is an error.
    """

    HANDOVER_S = 1.0  # how long a newcomer waits for the previous driver's connection to wind down

    def __init__(self, emulator: Emulator, path: str | os.PathLike[str]) -> None:
        self.emulator = emulator
        self.path = Path(path).absolute()
        if self.path.exists() or self.path.is_symlink():
            if not stat.S_ISSOCK(self.path.lstat().st_mode):
                raise FileExistsError(f"{self.path} exists and is not a socket")
            self.path.unlink()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            self._sock.bind(str(self.path))
        finally:
            os.umask(old)
        self._sock.listen(4)
        self._closed = threading.Event()
        self._connection: _Connection | None = None
        self._lock = threading.Lock()
        self.clients = 0  # connections accepted so far
        self._thread = threading.Thread(target=self._accept_loop, name="kinect-emulator-server", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"{SCHEME}://{self.path}"

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._connection is not None

    def __enter__(self) -> EmulatorServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _accept_loop(self) -> None:
        while not self._closed.is_set():
            try:
                sock, _ = self._sock.accept()
            except OSError:
                return  # closed
            link = Link(sock)
            with self._lock:
                current = self._connection
            if current is not None:  # a driver that just closed may still be being cleaned up after
                current.finished.wait(self.HANDOVER_S)
                with self._lock:
                    if self._connection is current and current.finished.is_set():
                        self._connection = None
            with self._lock:
                if self._closed.is_set() or self._connection is not None:
                    busy = self._connection is not None
                    connection = None
                else:
                    connection = self._connection = _Connection(self.emulator, link)
                    self.clients += 1
            if connection is None:
                if busy:  # one driver at a time, as one process holds a real Kinect's interfaces
                    with contextlib.suppress(LinkClosed):
                        link.send(("busy", f"the emulated Kinect at {self.path} is in use by another driver"))
                link.close()
                continue
            threading.Thread(target=self._serve, args=(connection,), name="kinect-emulator-client", daemon=True).start()

    def _serve(self, connection: _Connection) -> None:
        log.info("emulator client %d connected", self.clients)
        try:
            connection.run()
        finally:
            with self._lock:
                self._connection = None
            log.info("emulator client %d left", self.clients)

    def close(self, timeout: float = 5.0) -> None:
        """Stop accepting, drop the client, remove the socket file. Safe to call twice."""
        if self._closed.is_set():
            return
        self._closed.set()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        with self._lock:
            connection = self._connection
        if connection is not None:
            connection.link.close()
            connection.finished.wait(timeout)
        self._thread.join(timeout)
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


class _Mirror:
    """The server's transfer standing for one client transfer."""

    __slots__ = ("addr", "buffer", "n_alloc", "tid")

    def __init__(self, lib: Any, tid: int, n: int, length: int) -> None:
        self.tid = tid
        self.n_alloc = n
        self.addr = lib.libusb_alloc_transfer(n)
        self.buffer = ctypes.create_string_buffer(max(length, 1))


class _Connection:
    """One client: its requests, its transfers' mirrors, and the event thread that completes them."""

    def __init__(self, emulator: Emulator, link: Link) -> None:
        self.emulator = emulator
        self.backend = emulator.backend
        self.lib = emulator.backend.iso_lib
        self.link = link
        self._devices: dict[int, UsbDevice] = {}
        self._handles: dict[int, Handle] = {}
        self._mirrors: dict[int, _Mirror] = {}  # client transfer address → mirror
        self._by_addr: dict[int, _Mirror] = {}
        self._lock = threading.Lock()
        self._callback = _CALLBACK(self._completed)
        self._callback_addr = ctypes.cast(self._callback, ctypes.c_void_p).value
        self._stop = threading.Event()
        self.finished = threading.Event()  # set once the client's handles are closed and its transfers freed
        self._calls = ThreadPoolExecutor(max_workers=4, thread_name_prefix="kinect-emulator-call")

    def run(self) -> None:
        events = threading.Thread(target=self._events, name="kinect-emulator-events", daemon=True)
        events.start()
        try:
            emu = self.emulator
            firmware = getattr(self.backend, "firmware_image", None)
            self.link.send(("hello", {"serial": emu.serial, "model": emu.model, "firmware_image": firmware,
                                      "repr": repr(emu)}))
            while True:
                message, _ = self.link.recv()
                self._dispatch(message)
        except LinkClosed as err:
            log.debug("emulator client link closed: %s", err)
        except Exception:  # a request of the wrong shape: this client cannot be trusted to go on
            log.warning("dropping the emulator client after a malformed request", exc_info=True)
        finally:
            self._stop.set()
            self._calls.shutdown(wait=True)
            self._close_handles()
            self.lib.libusb_interrupt_event_handler(self.backend.ctx)
            events.join(5.0)
            with self._lock:
                for mirror in self._mirrors.values():
                    self.lib.libusb_free_transfer(mirror.addr)
                self._mirrors.clear()
                self._by_addr.clear()
            self.link.close()
            self.finished.set()

    def _dispatch(self, message: tuple) -> None:
        kind = message[0]
        if kind == "submit":
            _, rid, tid, fields, lengths = message
            self._reply(rid, ("ok", self._submit(tid, fields, lengths), {}))
        elif kind == "cancel":
            _, rid, tid = message
            with self._lock:
                mirror = self._mirrors.get(tid)
            code = LIBUSB_ERROR_NOT_FOUND if mirror is None else self.lib.libusb_cancel_transfer(mirror.addr)
            self._reply(rid, ("ok", code, {}))
        elif kind == "free":
            with self._lock:
                mirror = self._mirrors.pop(message[1], None)
                if mirror is not None:
                    self._by_addr.pop(mirror.addr, None)
            if mirror is not None:
                self.lib.libusb_free_transfer(mirror.addr)
        elif kind == "call":
            _, rid, name, args = message
            self._calls.submit(self._call, rid, name, args)
        else:
            log.warning("unknown emulator link message %r", kind)

    def _reply(self, rid: int, result: tuple) -> None:
        with contextlib.suppress(LinkClosed):
            self.link.send(("reply", rid, result))

    # -- pyusb backend calls -------------------------------------------------------------------

    def _call(self, rid: int, name: str, args: tuple) -> None:
        buffers: dict[int, Any] = {}
        try:
            if name not in _FORWARDED:
                raise NotImplementedError(f"backend call {name!r} is not served")
            real = [self._resolve(a, i, buffers) for i, a in enumerate(args)]
            value = getattr(self.backend, name)(*real)
            result = ("ok", self._export(value), {i: bytes(b) for i, b in buffers.items()})
        except usb.core.USBError as err:
            timeout = isinstance(err, usb.core.USBTimeoutError)
            result = ("usb", timeout, err.strerror, err.backend_error_code, err.errno)
        except (IndexError, ValueError, TypeError, KeyError, NotImplementedError) as err:
            result = ("error", type(err).__name__, str(err))
        except Exception as err:  # reported to the client, which raises it
            log.exception("emulator backend call %s failed", name)
            result = ("error", "RuntimeError", f"{type(err).__name__}: {err}")
        self._reply(rid, result)

    def _resolve(self, arg: Any, index: int, buffers: dict[int, Any]) -> Any:
        if isinstance(arg, Ref):
            table = self._devices if arg.kind == "device" else self._handles
            with self._lock:
                found = table.get(arg.key)
            if found is None:
                raise usb.core.USBError("No such device (it may have been disconnected)", -4, 19)
            return found
        if isinstance(arg, Buffer):
            import array

            buffers[index] = array.array("B", arg.data)
            return buffers[index]
        return arg

    def _export(self, value: Any) -> Any:
        if isinstance(value, UsbDevice):
            with self._lock:
                self._devices[id(value)] = value
            return Ref("device", id(value))
        if isinstance(value, Handle):
            with self._lock:
                self._handles[value.handle.value] = value
            return Ref("handle", value.handle.value)
        if isinstance(value, list):
            return [self._export(v) for v in value]
        return value

    def _close_handles(self) -> None:
        with self._lock:
            handles = list(self._handles.values())
        for handle in handles:
            self.backend.close_device(handle)  # releases claims, cancels its transfers; never raises

    # -- isochronous transfers -----------------------------------------------------------------

    def _submit(self, tid: int, fields: tuple[int, int, int, int, int, int], lengths: bytes) -> int:
        dev_handle, endpoint, kind, timeout, n, length = fields
        with self._lock:
            mirror = self._mirrors.get(tid)
            if mirror is None or mirror.n_alloc < n or len(mirror.buffer) < length:
                if mirror is not None:
                    self._by_addr.pop(mirror.addr, None)
                    self.lib.libusb_free_transfer(mirror.addr)
                mirror = self._mirrors[tid] = _Mirror(self.lib, tid, n, length)
                self._by_addr[mirror.addr] = mirror
        t = TransferStruct.from_address(mirror.addr)
        t.dev_handle, t.endpoint, t.type, t.timeout = dev_handle, endpoint, kind, timeout
        t.length, t.num_iso_packets = length, n
        t.buffer = ctypes.addressof(mirror.buffer)
        t.callback = self._callback_addr
        if kind == TRANSFER_TYPE_ISOCHRONOUS:
            desc = self.lib.lookup(mirror.addr).desc
            desc[:n, 0] = memoryview(lengths).cast("I")
        return self.lib.libusb_submit_transfer(mirror.addr)

    def _completed(self, addr: int) -> None:
        """Server callback (on the event thread): send the completion and the buffer back."""
        with self._lock:
            mirror = self._by_addr.get(addr)
        if mirror is None:
            return
        t = TransferStruct.from_address(addr)
        n = t.num_iso_packets
        desc = self.lib.lookup(addr).desc[:n, 1:].tobytes()
        with contextlib.suppress(LinkClosed):
            self.link.send(("done", mirror.tid, t.status, n, desc), memoryview(mirror.buffer).cast("B")[:t.length])

    def _events(self) -> None:
        tv = _Timeval(0, 100_000)
        while not self._stop.is_set():
            self.lib.libusb_handle_events_timeout_completed(self.backend.ctx, ctypes.pointer(tv), None)


#: the pyusb backend calls a client may make (IBackend's methods)
_FORWARDED = frozenset({
    "enumerate_devices", "get_parent", "get_device_descriptor", "get_configuration_descriptor",
    "get_interface_descriptor", "get_endpoint_descriptor", "open_device", "close_device", "set_configuration",
    "get_configuration", "claim_interface", "release_interface", "set_interface_altsetting",
    "is_kernel_driver_active", "detach_kernel_driver", "attach_kernel_driver", "ctrl_transfer", "bulk_write",
    "bulk_read", "intr_write", "intr_read", "iso_write", "iso_read", "clear_halt", "reset_device",
})
