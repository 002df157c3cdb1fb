"""The driver's side of an emulator in another process (``emu+unix://PATH``, served by :mod:`.server`).

:class:`EmulatorClient` has what a driver needs of an :class:`Emulator`: ``backend`` (a pyusb
backend whose every call runs on the server's emulated devices), ``backend.ctx`` and
``backend.iso_lib`` (libusb's six asynchronous calls, docs/usb-seam.md §2, over the link), and the
Kinect's ``serial``. Transfers live in this process's memory, laid out as libusb's, so the driver's
own ctypes code reads them; their callbacks run on the thread that handles events, in completion order.

When the link drops (the emulator process ended), everything behaves as an unplug: transfers in
flight complete with ``LIBUSB_TRANSFER_NO_DEVICE``, calls raise pyusb's "No such device", and the
bus looks empty; the next enumeration tries the socket again, so a restarted emulator is a replug.
"""

from __future__ import annotations

import array
import contextlib
import ctypes
import errno
import itertools
import socket
import threading
import time
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import usb.backend
import usb.core

from .constants import (
    LIBUSB_ERROR_BUSY,
    LIBUSB_ERROR_INVALID_PARAM,
    LIBUSB_ERROR_NO_DEVICE,
    LIBUSB_ERROR_NOT_FOUND,
    TRANSFER_NO_DEVICE,
)
from .isolib import IDLE, QUEUED, EventContext, LibusbTable, Transfer
from .link import Buffer, Link, LinkClosed, Ref
from .server import _FORWARDED, SCHEME

__all__ = ["EmulatorClient"]

CALL_TIMEOUT_S = 10.0  # a call the server has not answered in this long (plus the call's own timeout) fails


def _no_device() -> usb.core.USBError:
    return usb.core.USBError("No such device (it may have been disconnected)", LIBUSB_ERROR_NO_DEVICE, errno.ENODEV)


class _Session:
    """One connection to the server: the link, its reader thread and the calls waiting for replies."""

    def __init__(self, path: str, on_done: Any, on_lost: Any, timeout: float) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(timeout)
        try:
            sock.connect(path)
        except OSError:
            sock.close()
            raise
        self.link = Link(sock)
        try:
            greeting, _ = self.link.recv()  # the server speaks first
        except (LinkClosed, OSError) as err:
            self.link.close()
            raise ConnectionError(f"the emulator at {path} did not greet: {err}") from err
        if greeting[0] == "busy":
            self.link.close()
            raise ConnectionRefusedError(str(greeting[1]))
        if greeting[0] != "hello" or len(greeting) != 2 or not isinstance(greeting[1], dict):
            self.link.close()
            raise ConnectionError(f"the socket at {path} is not a kinectd emulator (it sent {greeting[0]!r})")
        sock.settimeout(None)
        self.info: dict[str, Any] = greeting[1]
        self.alive = True
        self._ids = itertools.count(1)
        self._waiting: dict[int, list] = {}
        self._lock = threading.Lock()
        self._on_done, self._on_lost = on_done, on_lost
        self._cpu_at_end: float | None = None
        self._reader = threading.Thread(target=self._read, name="kinect-emulator-link", daemon=True)
        self._reader.start()

    def cpu_seconds(self) -> float:
        """CPU time of the reader thread (receiving replies and completions, copying iso data)."""
        if self._cpu_at_end is not None:
            return self._cpu_at_end
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(self._reader.ident))
        except (OSError, AttributeError, TypeError):
            return self._cpu_at_end or 0.0

    def request(self, kind: str, *fields: Any, timeout: float = CALL_TIMEOUT_S) -> tuple:
        """Send a request and wait for its reply. Raises LinkClosed (also when none comes in time)."""
        rid = next(self._ids)
        slot: list = [threading.Event(), None]
        with self._lock:
            if not self.alive:
                raise LinkClosed("the emulator link is closed")
            self._waiting[rid] = slot
        try:
            self.link.send((kind, rid, *fields))
            if not slot[0].wait(timeout):
                raise LinkClosed(f"the emulator process did not answer {kind} within {timeout:g} s")
        finally:
            with self._lock:
                self._waiting.pop(rid, None)
        if slot[1] is None:
            raise LinkClosed("the emulator link closed before the reply")
        return slot[1]

    def notify(self, *message: Any) -> None:
        with contextlib.suppress(LinkClosed):
            self.link.send(message)

    def _read(self) -> None:
        try:
            while True:
                message, payload = self.link.recv()
                if message[0] == "reply":
                    with self._lock:
                        slot = self._waiting.get(message[1])
                    if slot is not None:
                        slot[1] = message[2]
                        slot[0].set()
                elif message[0] == "done":
                    self._on_done(message, payload)
        except LinkClosed:
            pass
        finally:
            self._cpu_at_end = time.thread_time()
            with self._lock:
                self.alive = False
                waiting = list(self._waiting.values())
            for slot in waiting:
                slot[0].set()  # their reply stays None: the link is closed
            self.link.close()
            self._on_lost(self)

    def close(self) -> None:
        self.link.close()
        if self._reader is not threading.current_thread():
            self._reader.join(5.0)


class RemoteIsoLib(LibusbTable):
    """libusb's asynchronous calls, carried out by the server's emulator (usb-seam.md §2)."""

    def __init__(self, client: EmulatorClient) -> None:
        super().__init__(EventContext())
        self._client = client

    def _freed(self, addr: int) -> None:
        session = self._client._session
        if session is not None:
            session.notify("free", addr)

    def _cancel(self, t: Transfer) -> int:
        if t.state == IDLE:
            return LIBUSB_ERROR_NOT_FOUND
        session = self._client._session
        if session is None:
            return LIBUSB_ERROR_NOT_FOUND  # the link is gone: it completes (NO_DEVICE) on its own
        try:
            return int(session.request("cancel", t.addr)[1])
        except LinkClosed:
            return LIBUSB_ERROR_NOT_FOUND

    def _submit(self, addr: int) -> int:
        t = self.lookup(addr)
        if t is None:
            return LIBUSB_ERROR_INVALID_PARAM
        s = t.struct
        n = s.num_iso_packets
        if not 0 <= n <= t.n_alloc or not s.buffer or s.length < 0:
            return LIBUSB_ERROR_INVALID_PARAM
        session = self._client._session
        if session is None or not session.alive:
            return LIBUSB_ERROR_NO_DEVICE
        with self._lock:
            if t.state != IDLE:
                return LIBUSB_ERROR_BUSY
            t.state = QUEUED  # before the request: the completion may follow its reply at once
        t.n, t.length = n, s.length
        fields = (s.dev_handle or 0, s.endpoint, s.type, s.timeout, n, s.length)
        try:
            code = int(session.request("submit", addr, fields, t.desc[:n, 0].tobytes())[1])
        except LinkClosed:
            code = LIBUSB_ERROR_NO_DEVICE
        if code != 0:
            with self._lock:
                t.state = IDLE
        return code

    def done(self, message: tuple, payload: bytearray) -> None:
        """A completion from the server (on the link's reader thread)."""
        _, addr, status, n, desc = message
        t = self.lookup(addr)
        if t is None or t.state != QUEUED:
            return
        s = t.struct
        size = min(len(payload), s.length)
        if size and s.buffer:
            ctypes.memmove(s.buffer, (ctypes.c_char * size).from_buffer(payload), size)
        n = min(n, t.n_alloc)
        t.desc[:n, 1:] = np.frombuffer(desc, dtype=np.uint32, count=2 * n).reshape(n, 2)
        self.ctx.complete([(t, status)])

    def lost(self) -> None:
        """The link is gone: every transfer in flight completes as after an unplug."""
        with self._lock:
            queued = [t for t in self._transfers.values() if t.state == QUEUED]
        for t in queued:
            t.desc[: t.n, 1] = 0
            t.desc[: t.n, 2] = TRANSFER_NO_DEVICE
            self.ctx.complete([(t, TRANSFER_NO_DEVICE)])

    def _run_callback(self, t: Transfer, status: int) -> None:
        s = t.struct
        s.status = status
        s.actual_length = int(t.desc[: t.n, 1].sum())
        with self._lock:
            t.state = IDLE
        self._call_back(t)


class RemoteDevice:
    """A device on the server's bus, as pyusb's core sees it (an opaque backend device)."""

    __slots__ = ("generation", "key")

    def __init__(self, generation: int, key: int) -> None:
        self.generation, self.key = generation, key

    def __repr__(self) -> str:
        return f"<remote emulated device {self.key:#x}>"


class RemoteHandle:
    """An open handle on the server. ``handle`` is the c_void_p transfers carry (usb-seam.md §1)."""

    __slots__ = ("generation", "handle", "key")

    def __init__(self, generation: int, key: int) -> None:
        self.generation, self.key = generation, key
        self.handle = ctypes.c_void_p(key)

    def __repr__(self) -> str:
        return f"<remote emulated handle {self.key:#x}>"


class RemoteBackend(usb.backend.IBackend):
    """pyusb backend whose calls run on the server's emulated devices (one link round trip each)."""

    def __init__(self, client: EmulatorClient) -> None:
        self._client = client
        self.iso_lib = RemoteIsoLib(client)
        self.ctx = self.iso_lib.ctx
        self._objects: dict[tuple[str, int, int], Any] = {}

    def __repr__(self) -> str:
        return f"<RemoteBackend of {self._client!r}>"

    def _forward(self, name: str, *args: Any) -> Any:
        client = self._client
        session = client._session
        if session is None or not session.alive:
            if name == "enumerate_devices" and client._reconnect():
                session = client._session
            elif name == "enumerate_devices":
                return []  # the bus is empty while the emulator process is away
            elif name == "close_device":
                return None  # pyusb's dispose does not catch; the server closed it already
            else:
                raise _no_device()
        assert session is not None
        sent, buffers = [], {}
        for i, a in enumerate(args):
            if isinstance(a, (RemoteDevice, RemoteHandle)):
                if a.generation != client._generation:
                    if name == "close_device":
                        return None
                    raise _no_device()  # an object of an earlier connection: that device is gone
                sent.append(Ref("device" if isinstance(a, RemoteDevice) else "handle", a.key))
            elif isinstance(a, array.array):
                buffers[i] = a
                sent.append(Buffer(a.tobytes()))
            else:
                sent.append(a)
        timeout = CALL_TIMEOUT_S
        if name in ("ctrl_transfer", "bulk_read", "bulk_write", "intr_read", "intr_write") and args[-1]:
            timeout += args[-1] / 1000.0
        try:
            result = session.request("call", name, tuple(sent), timeout=timeout)
        except LinkClosed:
            if name == "close_device":
                return None
            raise _no_device() from None
        if result[0] == "usb":
            _, timed_out, text, code, err = result
            cls = usb.core.USBTimeoutError if timed_out else usb.core.USBError
            raise cls(text, code, err)
        if result[0] == "error":
            _, kind, text = result
            raise {"IndexError": IndexError, "ValueError": ValueError, "TypeError": TypeError,
                   "KeyError": KeyError, "NotImplementedError": NotImplementedError}.get(kind, RuntimeError)(text)
        _, value, filled = result
        for i, data in filled.items():
            if i in buffers:
                memoryview(buffers[i]).cast("B")[: len(data)] = data
        return self._import(value)

    def _import(self, value: Any) -> Any:
        if isinstance(value, Ref):
            generation = self._client._generation
            key = (value.kind, generation, value.key)
            found = self._objects.get(key)
            if found is None:
                cls = RemoteDevice if value.kind == "device" else RemoteHandle
                found = self._objects[key] = cls(generation, value.key)
            return found
        if isinstance(value, list):
            return [self._import(v) for v in value]
        return value


def _forwarder(name: str) -> Any:
    def call(self: RemoteBackend, *args: Any) -> Any:
        return self._forward(name, *args)

    call.__name__ = name
    call.__doc__ = f"``{name}`` on the server's emulated devices."
    return call


for _name in sorted(_FORWARDED):
    setattr(RemoteBackend, _name, _forwarder(_name))
del _name


class EmulatorClient:
    """An emulated Kinect served by another process (``kinectd emulate … --socket PATH``).

    ``kd.open("emu+unix:///PATH")`` and ``kinectd serve --device emu+unix:///PATH`` use one. The
    constructor does not need the server to be up: until it is, the bus is empty (a Kinect not yet
    plugged in) and ``serial`` is None.
    """

    def __init__(self, path: str, *, connect_timeout: float = 2.0) -> None:
        self.path = path
        self._connect_timeout = connect_timeout
        self._session: _Session | None = None
        self._generation = 0
        self._info: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._link_cpu = 0.0  # reader-thread CPU of earlier connections
        self.backend = RemoteBackend(self)
        self._reconnect(initial=True)

    @classmethod
    def from_url(cls, url: str) -> EmulatorClient:
        """``emu+unix:///absolute/path.sock`` (or ``emu+unix://relative/path.sock``)."""
        parts = urlsplit(url)
        if parts.scheme != SCHEME or not (parts.netloc + parts.path):
            raise ValueError(f"not an emulator socket URL: {url!r} (use {SCHEME}:///path/to/socket)")
        return cls(parts.netloc + parts.path)

    def _reconnect(self, initial: bool = False) -> bool:
        """Connect when not connected; True when a (new) connection is up. The first attempt raises
        ConnectionRefusedError when the server serves another driver (later ones see an empty bus)."""
        with self._lock:
            if self._closed:
                return False
            if self._session is not None and self._session.alive:
                return True
            try:
                session = _Session(self.path, self.backend.iso_lib.done, self._lost, self._connect_timeout)
            except ConnectionRefusedError as err:
                if initial and "in use" in str(err):
                    raise
                return False
            except OSError:
                return False
            self._generation += 1
            if self._session is not None:
                self._link_cpu += self._session.cpu_seconds()
            self._session = session
            self._info = session.info
        firmware = self._info.get("firmware_image")
        if firmware is not None:
            self.backend.firmware_image = firmware
        return True

    def _lost(self, session: _Session) -> None:
        self.backend.iso_lib.lost()

    @property
    def connected(self) -> bool:
        session = self._session
        return session is not None and session.alive

    @property
    def serial(self) -> str | None:
        """The served Kinect's serial (None before the first connection)."""
        return self._info.get("serial")

    @property
    def model(self) -> str | None:
        return self._info.get("model")

    def libusb_cpu_seconds(self) -> float:
        """CPU seconds this process spent standing in for libusb and the kernel: the iso calls on the
        driver's threads (their callbacks excluded) and the link's reader thread."""
        session = self._session
        reader = self._link_cpu + (session.cpu_seconds() if session is not None else 0.0)
        return self.backend.iso_lib.caller_cpu_seconds() + reader

    def __repr__(self) -> str:
        state = self._info.get("repr", "not connected") if self.connected else "not connected"
        return f"<EmulatorClient {self.path}: {state}>"

    def __enter__(self) -> EmulatorClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Drop the link (the server closes this client's handles). Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            session = self._session
        if session is not None:
            session.close()
