"""Pull-based work distribution: workers park requests, each new frame answers the longest-waiting one.

Zenoh has no consumer groups, and broadcasting every frame to N workers costs N× the robot's Wi-Fi, so
each worker keeps one ``get`` outstanding on ``kinect/<dev>/work/depth`` (parameters
``worker=<group>/<id>;deadline_ms=N``). The service parks those queries here. A frame goes to exactly
one of them — the one that has waited longest — and a frame nobody asked for is not queued anywhere.
Fast and slow workers then share frames in proportion to their speed, and an overloaded pool drops
frames instead of building a backlog. Parked queries whose deadline passed, or whose worker's
liveliness token went away, are dropped (the worker's ``get`` then ends empty and it asks again).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ParkedQuery", "WorkQueue", "parse_work_parameters"]

DEFAULT_DEADLINE_MS = 1000
MAX_DEADLINE_MS = 60_000
#: a worker keeps one request outstanding; a second one replaces (drops) its older request
PER_WORKER = 2


@dataclass
class ParkedQuery:
    query: Any  # zenoh.Query, or anything with reply()/drop() in tests
    worker: str  # "<group>/<id>"
    arrived: float  # time.monotonic()
    deadline: float
    seq: int = field(default=0)  # arrival order, for stable longest-waiting-first


def parse_work_parameters(parameters: Any) -> tuple[str, int]:
    """(worker, deadline_ms) from a work query's parameters; a missing worker is ``"anonymous"``."""
    worker = parameters.get("worker") if parameters is not None else None
    deadline = parameters.get("deadline_ms") if parameters is not None else None
    try:
        deadline_ms = int(deadline) if deadline is not None else DEFAULT_DEADLINE_MS
    except ValueError:
        deadline_ms = DEFAULT_DEADLINE_MS
    return (worker or "anonymous"), max(1, min(deadline_ms, MAX_DEADLINE_MS))


class WorkQueue:
    """The parked work requests of one stream. Thread-safe.

    Overflow rule: at most :data:`PER_WORKER` requests per worker; a newer one drops the oldest of
    that worker. ``clock`` is injectable for tests.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._parked: deque[ParkedQuery] = deque()
        self._lock = threading.Lock()
        self._counter = 0
        self.expired = 0  # dropped because their deadline passed
        self.orphaned = 0  # dropped because their worker left
        self.answered = 0

    def park(self, query: Any, worker: str, deadline_ms: int) -> None:
        now = self._clock()
        with self._lock:
            self._counter += 1
            mine = [p for p in self._parked if p.worker == worker]
            while len(mine) >= PER_WORKER:
                old = mine.pop(0)
                self._parked.remove(old)
                self._finish(old)
            self._parked.append(ParkedQuery(query, worker, now, now + deadline_ms / 1000.0, self._counter))

    def take(self) -> ParkedQuery | None:
        """The longest-waiting request that is still valid (expired ones are dropped on the way)."""
        now = self._clock()
        with self._lock:
            while self._parked:
                parked = self._parked.popleft()
                if parked.deadline <= now:
                    self.expired += 1
                    self._finish(parked)
                    continue
                self.answered += 1
                return parked
        return None

    def purge(self) -> None:
        """Drop the requests whose deadline passed (called regularly, so workers re-ask in time)."""
        now = self._clock()
        with self._lock:
            keep = deque()
            for parked in self._parked:
                if parked.deadline <= now:
                    self.expired += 1
                    self._finish(parked)
                else:
                    keep.append(parked)
            self._parked = keep

    def forget(self, worker: str) -> int:
        """Drop every request of a worker whose liveliness token is gone."""
        with self._lock:
            gone = [p for p in self._parked if p.worker == worker]
            for parked in gone:
                self._parked.remove(parked)
                self.orphaned += 1
                self._finish(parked)
        return len(gone)

    def waiting(self) -> int:
        with self._lock:
            return len(self._parked)

    def clear(self) -> None:
        with self._lock:
            parked, self._parked = self._parked, deque()
        for p in parked:
            self._finish(p)

    @staticmethod
    def _finish(parked: ParkedQuery) -> None:
        with contextlib.suppress(Exception):
            parked.query.drop()
