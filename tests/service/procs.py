"""Running kinectd processes for the multi-process tests: free loopback ports, start, wait, stop, kill."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import zenoh

from kinect_service.keys import Keys
from kinect_service.worker import find_service
from kinect_service.zenoh_setup import ZenohOptions, open_client

ROOT = Path(__file__).resolve().parents[2]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Proc:
    """A kinectd subprocess whose output is kept (for the failure message)."""

    def __init__(self, *args: str) -> None:
        self.args = args
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen([sys.executable, "-m", "kinect_service.cli", *args], stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            self.lines.append(line.rstrip())

    @property
    def output(self) -> str:
        return "\n".join(self.lines[-40:])

    def interrupt(self, timeout: float = 15.0) -> int:
        """SIGINT, then wait; returns the exit status (raises if it does not end in time)."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        return self.popen.wait(timeout)

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait(10)


@contextlib.contextmanager
def processes() -> Iterator[list[Proc]]:
    """Every process started into the list is killed at the end, whatever happens."""
    started: list[Proc] = []
    try:
        yield started
    finally:
        for proc in started:
            proc.kill()


def serve(endpoint: str, device: str, *extra: str) -> Proc:
    return Proc("serve", "--device", device, "--listen", endpoint, "--status-every", "1", *extra)


def worker(endpoint: str, worker_id: str, cost_ms: float, *extra: str) -> Proc:
    return Proc("worker", "sleep", "--cost-ms", str(cost_ms), "--id", worker_id, "--connect", endpoint, *extra)


def client(endpoint: str, wait: float = 20.0) -> zenoh.Session:
    return open_client(ZenohOptions(connect=(endpoint,)), wait=wait, what="test client")


def wait_for_service(session: zenoh.Session, timeout: float = 30.0) -> Keys:
    return Keys(find_service(session, None, timeout))


def wait_for_workers(session: zenoh.Session, keys: Keys, count: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [r for r in session.liveliness().get(f"{keys.prefix}/workers/**", timeout=1.0) if r.ok is not None]
        if len(alive) >= count:
            return
        time.sleep(0.2)
    raise TimeoutError(f"{count} workers did not show up within {timeout:g} s")


class Collector:
    """Every JSON sample of a key, with its arrival time."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.samples: list[tuple[float, dict]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((time.monotonic(), json.loads(sample.payload.to_bytes())))

    def values(self, since: float = 0.0) -> list[dict]:
        with self._lock:
            return [v for t, v in self.samples if t >= since]

    def close(self) -> None:
        self._sub.undeclare()
