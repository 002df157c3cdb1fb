"""Rendering an expensive scene in a worker process, two frames ahead of the wire.

At ``realtime`` pace a long stall of the wire thread costs packets, and a render thread in the same
process competes with the wire and the driver for the GIL. So for scenes that ask for it
(``Scene.render_ahead``) the emulator starts this worker: a spawned process with its own copy of the
scene (built from the same spec and seed, so it computes exactly the same frames) that, after
frame k of a stream is taken, renders frames k + 1 and k + 2 with the same sensor state.
The wire thread waits for a frame in ``recv`` (GIL released). Frames travel as bytes over a pipe
(0.6 MB each). If the worker is not up yet, or dies, frames are rendered in-process: what is sent never
depends on the worker.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from .depthmodel import Calibration
from .scenes import DEPTH_SHAPE, IR_SHAPE, Scene

__all__ = ["RenderWorker"]

WAIT_S = 2.0  # a frame the worker does not deliver within this is rendered in-process
AHEAD = 2     # frames requested ahead of the one just sent, per stream


def _worker_main(conn: Connection) -> None:
    """The worker process: receive the scene, then render requested frames, replying with their bytes
    and the CPU time used so far."""
    try:
        scene, calibration = pickle.loads(conn.recv_bytes())
        conn.send(("ready", time.process_time()))
        while True:
            message = conn.recv()
            if message[0] == "stop":
                return
            _, stream, k, sensor = message
            frame = scene.render(stream, k, calibration, sensor)
            conn.send(("frame", stream, k, sensor, time.process_time()))
            conn.send_bytes(np.ascontiguousarray(frame).tobytes())
    except (EOFError, OSError, KeyboardInterrupt):
        return


class RenderWorker:
    """Frames of one scene rendered ahead in a worker process, for the wire thread only."""

    def __init__(self, scene: Scene, calibration: Calibration) -> None:
        # A fresh interpreter (not fork: this process has threads; not multiprocessing's spawn: it
        # re-imports the user's __main__), talking over two pipes.
        self._lock = threading.Lock()
        self._alive = False
        self._ready = False
        self._pending: set[tuple[str, int, Any]] = set()  # requested, not yet received
        self._done: dict[tuple[str, int, Any], np.ndarray] = {}
        self._cpu = 0.0
        self._proc: subprocess.Popen[bytes] | None = None
        self._send: Connection | None = None
        self._conn: Connection | None = None
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", "from kinect_driver.emulator.renderproc import main; main()",
                 str(down_r), str(up_w)],
                pass_fds=(down_r, up_w), env=env, stdin=subprocess.DEVNULL, close_fds=True)
        except OSError:
            os.close(down_w)
            os.close(up_r)
            return
        finally:
            os.close(down_r)
            os.close(up_w)
        self._send = Connection(down_w, readable=False)
        self._conn = Connection(up_r, writable=False)
        try:
            self._send.send_bytes(pickle.dumps((scene, calibration)))
            self._alive = True
        except OSError:
            pass

    @property
    def cpu_seconds(self) -> float:
        """CPU seconds the worker process has used (as last reported)."""
        return self._cpu

    def _receive(self, timeout: float) -> bool:
        """Read one message if one comes within ``timeout``; False on timeout or a dead worker."""
        assert self._conn is not None
        try:
            if not self._conn.poll(timeout):
                return False
            message = self._conn.recv()
            if message[0] == "ready":
                self._ready = True
                self._cpu = message[1]
                return True
            _, stream, k, sensor, cpu = message
            data = self._conn.recv_bytes()
        except (EOFError, OSError):
            self._alive = False
            return False
        self._cpu = cpu
        shape = DEPTH_SHAPE if stream == "depth" else IR_SHAPE
        self._done[(stream, k, sensor)] = np.frombuffer(data, dtype=np.uint16).reshape(shape)
        self._pending.discard((stream, k, sensor))
        return True

    def _request(self, stream: str, k: int, sensor: Any) -> None:
        key = (stream, k, sensor)
        if key in self._pending or key in self._done:
            return
        assert self._send is not None
        try:
            self._send.send(("render", stream, k, sensor))
        except (OSError, ValueError):
            self._alive = False
            return
        self._pending.add(key)

    def get(self, stream: str, k: int, sensor: Any) -> np.ndarray | None:
        """Frame k of a stream, or None (render it in-process). Then asks for the next AHEAD frames,
        so that a worker delayed by a busy machine still keeps up."""
        with self._lock:
            if not self._alive:
                return None
            while self._receive(0.0):
                pass
            if not self._ready:
                return None
            key = (stream, k, sensor)
            if key not in self._done:
                # Not guessed (a stream restart, the motor moved): ask now; wrong guesses still in
                # flight arrive first and are dropped below.
                self._request(stream, k, sensor)
                deadline = time.monotonic() + WAIT_S
                while key not in self._done and self._alive and time.monotonic() < deadline:
                    self._receive(max(0.0, deadline - time.monotonic()))
            frame = self._done.pop(key, None)
            for old in [d for d in self._done if d[0] == stream and d[1] <= k]:
                del self._done[old]
            # Requests of this stream up to k that are still out will arrive and be dropped then.
            self._pending = {p for p in self._pending if p[0] != stream or p[1] > k}
            if frame is not None and self._alive:
                for ahead in range(1, AHEAD + 1):
                    self._request(stream, k + ahead, sensor)
            return frame

    def close(self) -> None:
        with self._lock:
            if self._alive and self._send is not None:
                with contextlib.suppress(OSError, ValueError):
                    self._send.send(("stop",))
            self._alive = False
            for conn in (self._send, self._conn):
                if conn is not None:
                    conn.close()
            self._send = self._conn = None
        if self._proc is not None:
            try:
                self._proc.wait(2.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(1.0)


class _Duplex:
    """The worker's end: requests come in on one pipe, replies go out on the other."""

    def __init__(self, down: Connection, up: Connection) -> None:
        self.recv, self.recv_bytes = down.recv, down.recv_bytes
        self.send, self.send_bytes = up.send, up.send_bytes


def main() -> None:
    """Entry point of the worker process (``python -c ... DOWN_FD UP_FD``)."""
    _worker_main(_Duplex(Connection(int(sys.argv[1]), writable=False),  # type: ignore[arg-type]
                         Connection(int(sys.argv[2]), readable=False)))
