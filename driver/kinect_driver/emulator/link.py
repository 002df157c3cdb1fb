"""The emulator's process link: messages over a Unix stream socket (see :mod:`.server`, :mod:`.client`).

A message is a pickled Python object (``protocol 5``) with an optional raw byte payload after it,
so that iso data is not pickled: ``<u32 object length><u32 payload length><object><payload>``.
Pickle is only safe between processes that trust each other: the server's socket is created with
mode 0600 (its owner only), as an emulator is a development tool on one machine.
"""

from __future__ import annotations

import contextlib
import pickle
import socket
import struct
import threading
from dataclasses import dataclass
from typing import Any

__all__ = ["MAX_MESSAGE", "Buffer", "Link", "LinkClosed", "Ref"]

_HEADER = struct.Struct("<II")
MAX_MESSAGE = 1 << 26  # 64 MiB: far above an iso transfer, a bound before allocating


class LinkClosed(ConnectionError):
    """The other process closed the link or went away."""


@dataclass(frozen=True)
class Ref:
    """A server object named across the link: ``kind`` "device" or "handle", ``key`` the server's
    number for it (a handle's key is its ``c_void_p`` value, which transfers carry)."""

    kind: str
    key: int


@dataclass(frozen=True)
class Buffer:
    """An argument buffer the call fills (pyusb's IN buffers): its bytes go over and come back."""

    data: bytes


class Link:
    """One end of a connected stream socket. ``send`` may be called from several threads; ``recv``
    from one thread at a time."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self._send_lock = threading.Lock()
        self._closed = False

    def send(self, message: Any, payload: bytes | bytearray | memoryview = b"") -> None:
        body = pickle.dumps(message, protocol=5)
        head = _HEADER.pack(len(body), len(payload))
        try:
            with self._send_lock:
                if payload:
                    self._sock.sendall(head + body)
                    self._sock.sendall(payload)
                else:
                    self._sock.sendall(head + body)
        except OSError as err:
            raise LinkClosed(f"the emulator link is closed ({err})") from err

    def recv(self) -> tuple[Any, bytearray]:
        """The next message and its payload (empty when it has none). Raises LinkClosed at EOF."""
        head = self._exact(_HEADER.size)
        size, payload_size = _HEADER.unpack(head)
        if size > MAX_MESSAGE or payload_size > MAX_MESSAGE:
            raise LinkClosed(f"the emulator link sent a {size}+{payload_size}-byte message, over {MAX_MESSAGE}")
        body = self._exact(size)
        try:
            message = pickle.loads(body)
        except Exception as err:  # any unpickling failure: the stream cannot be trusted any more
            raise LinkClosed(f"the emulator link sent a malformed message ({type(err).__name__}: {err})") from err
        if not isinstance(message, tuple) or not message or not isinstance(message[0], str):
            raise LinkClosed(f"the emulator link sent a malformed message ({type(message).__name__})")
        return message, self._exact(payload_size) if payload_size else bytearray()

    def _exact(self, size: int) -> bytearray:
        buffer = bytearray(size)
        view = memoryview(buffer)
        got = 0
        while got < size:
            try:
                n = self._sock.recv_into(view[got:])
            except OSError as err:
                raise LinkClosed(f"the emulator link is closed ({err})") from err
            if n == 0:
                raise LinkClosed("the emulator link was closed by the other process")
            got += n
        return buffer

    def close(self) -> None:
        """Shut the socket down (wakes a thread blocked in ``recv``). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
