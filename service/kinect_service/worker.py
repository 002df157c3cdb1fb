"""The worker framework: take frames from a service by pulling, process them, publish the results.

A worker is a Zenoh client of the service (retrying until the service is there). It keeps one ``get``
outstanding on ``kinect/<dev>/work/depth``; the service answers it with the next fresh frame no other
worker took. The worker decodes it, calls a pure ``process(frame) -> dict`` (from
:mod:`kinect_service.perception`, or :class:`SleepProcessor` for the distribution tests), publishes the
result on ``kinect/<dev>/<group>`` with the frame's seq and timestamps, holds the liveliness token
``kinect/<dev>/workers/<group>/<id>``, and publishes its own status once a second. A corrupt payload
is counted and skipped, never a crash. A process that needs the device's calibration (one with
``set_calibration``, as the clusters worker's) is given ``kinect/<dev>/calibration`` before any frame.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

import depth_codecs

from .keys import ALIVE_PATTERN, Keys, serial_from_alive
from .messages import encode_json
from .zenoh_setup import ZenohOptions, open_client

__all__ = ["SleepProcessor", "Worker", "WorkerOptions", "find_service"]

log = logging.getLogger(__name__)

Process = Callable[[depth_codecs.Decoded], dict[str, Any]]


def default_worker_id() -> str:
    return f"{socket.gethostname().split('.')[0]}-{os.getpid()}"


def find_service(session: zenoh.Session, serial: str | None, timeout: float | None,
                 cancel: threading.Event | None = None) -> str:
    """The serial of the service to use: ``serial`` once its ``alive`` token shows, else the only one.

    Waits (re-asking twice a second) until one appears; raises LookupError if several do and none was
    named, or if ``timeout`` passes; ConnectionAbortedError once ``cancel`` is set.
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    logged = False
    while True:
        alive = sorted({serial_from_alive(r.ok.key_expr) for r in session.liveliness().get(ALIVE_PATTERN, timeout=1.0)
                        if r.ok is not None})
        if serial is not None and serial in alive:
            return serial
        if serial is None and len(alive) == 1:
            return alive[0]
        if serial is None and len(alive) > 1:
            raise LookupError(f"several Kinect services are running ({', '.join(alive)}): pick one with --serial")
        if deadline is not None and time.monotonic() >= deadline:
            raise LookupError(f"no Kinect service {serial or ''} appeared within {timeout:g} s".replace("  ", " "))
        if not logged:
            log.warning("waiting for a Kinect service%s", f" {serial}" if serial else "")
            logged = True
        if cancel is not None and cancel.wait(0.5):
            raise ConnectionAbortedError("stopped while waiting for a Kinect service")
        if cancel is None:
            time.sleep(0.5)


@dataclass(frozen=True)
class WorkerOptions:
    group: str
    worker_id: str = field(default_factory=default_worker_id)
    serial: str | None = None
    deadline_ms: int = 1000
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)


class SleepProcessor:
    """A fixed cost per frame: ``sleep`` (waits, frees the CPU) or ``cpu`` (spins, as real detection does)."""

    def __init__(self, cost_ms: float, kind: str = "sleep") -> None:
        if cost_ms < 0:
            raise ValueError(f"cost_ms must be >= 0, got {cost_ms}")
        if kind not in ("sleep", "cpu"):
            raise ValueError(f'kind must be "sleep" or "cpu", got {kind!r}')
        self.cost_s, self.kind = cost_ms / 1000.0, kind

    def __call__(self, frame: depth_codecs.Decoded) -> dict[str, Any]:
        if self.kind == "sleep":
            time.sleep(self.cost_s)
        else:
            end = time.thread_time() + self.cost_s
            while time.thread_time() < end:
                pass
        return {}


class _Timing:
    def __init__(self) -> None:
        self.times: deque[float] = deque(maxlen=1000)

    def add(self, ms: float) -> None:
        self.times.append(ms)

    def summary(self) -> tuple[float, float]:
        if not self.times:
            return 0.0, 0.0
        ordered = sorted(self.times)
        return sum(ordered) / len(ordered), ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


class Worker:
    """One worker process's loop. ``run()`` returns when ``stop()`` is called."""

    STATUS_PERIOD_S = 1.0

    def __init__(self, options: WorkerOptions, process: Process) -> None:
        self.options = options
        self.process = process
        self.name = f"{options.group}/{options.worker_id}"
        self.frames = 0
        self.decode_errors = 0
        self.empty_gets = 0
        self._timing = _Timing()
        self._stop = threading.Event()
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self.ready = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        self.session = open_client(self.options.zenoh, what=f"worker {self.name}")
        try:
            self.keys = Keys(find_service(self.session, self.options.serial, None))
            if not self._provide_calibration():
                return
            token = self.session.liveliness().declare_token(self.keys.worker_alive(self.options.group, self.options.worker_id))
            results = self.session.declare_publisher(self.keys.results(self.options.group),
                                                     congestion_control=zenoh.CongestionControl.BLOCK)
            status = self.session.declare_publisher(self.keys.worker_status(self.options.group, self.options.worker_id))
            log.info("worker %s serving Kinect %s", self.name, self.keys.serial)
            self.ready.set()
            selector = f"{self.keys.work_depth}?worker={self.name};deadline_ms={self.options.deadline_ms}"
            next_status = time.monotonic()
            while not self._stop.is_set():
                got = False
                asked = time.monotonic()
                for reply in self.session.get(selector, timeout=self.options.deadline_ms / 1000.0 + 1.0):
                    if reply.ok is not None:
                        got = True
                        self._handle(reply.ok.payload.to_bytes(), results)
                if not got:
                    self.empty_gets += 1  # deadline passed with no frame, or the service is away
                    if time.monotonic() - asked < 0.05:
                        self._stop.wait(0.1)  # no queryable answered at once: do not spin
                if time.monotonic() >= next_status:
                    status.put(encode_json(self.status()))
                    next_status = time.monotonic() + self.STATUS_PERIOD_S
            token.undeclare()
        finally:
            self.session.close()

    def _provide_calibration(self) -> bool:
        """A process that converts depth (it has ``set_calibration``) gets the device's calibration
        (``kinect/<dev>/calibration``) before any frame, asked for until the service has a device
        open. False if stopped first."""
        setter = getattr(self.process, "set_calibration", None)
        if setter is None:
            return True
        logged = False
        while not self._stop.is_set():
            for reply in self.session.get(self.keys.calibration, timeout=2.0):
                if reply.ok is not None:
                    setter(json.loads(reply.ok.payload.to_bytes()))
                    return True
            if not logged:
                log.warning("worker %s: waiting for the calibration of Kinect %s", self.name, self.keys.serial)
                logged = True
            self._stop.wait(0.5)
        return False

    def _handle(self, data: bytes, results: Any) -> None:
        received_ns = time.time_ns()
        try:
            frame = depth_codecs.decode(data)
        except depth_codecs.DecodeError as err:
            self.decode_errors += 1
            log.warning("worker %s: skipped a corrupt frame: %s", self.name, err)
            return
        started = time.perf_counter()
        result = self.process(frame)
        self._timing.add((time.perf_counter() - started) * 1000)
        self.frames += 1
        results.put(encode_json({
            "seq": frame.seq, "timestamp": frame.timestamp, "host_time_ns": frame.host_time_ns,
            "worker": self.name, "received_ns": received_ns, **result,
        }))

    def status(self) -> dict[str, Any]:
        mean, p99 = self._timing.summary()
        return {"frames": self.frames, "mean_ms": round(mean, 3), "p99_ms": round(p99, 3),
                "decode_errors": self.decode_errors}
