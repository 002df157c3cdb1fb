"""Putting results from several workers back in frame order, within a bounded window.

Workers finish frames out of order (a slow worker's frame k arrives after a fast one's k+1). A
stateful stage — the tracker — needs them in seq order. :class:`ReorderWindow` holds results until the
next expected seq arrives, but never more than ``window`` results nor longer than ``max_wait_s``: then
it moves on past the missing seq (frames no worker processed leave gaps for good). A result older than
the last one released is late: dropped and counted. Pure code; the clock is injectable.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from typing import Any

__all__ = ["ReorderWindow"]


class ReorderWindow:
    def __init__(self, window: int = 8, max_wait_s: float = 0.25, clock: Callable[[], float] = time.monotonic) -> None:
        if window < 1 or max_wait_s <= 0:
            raise ValueError("window must be >= 1 and max_wait_s > 0")
        self.window, self.max_wait_s, self._clock = window, max_wait_s, clock
        self._heap: list[tuple[int, float, int, Any]] = []  # (seq, arrived, tie, item)
        self._next: int | None = None  # the seq released next, once known
        self._tie = 0
        self.late = 0  # arrived after a newer seq was released: dropped
        self.duplicates = 0
        self.skipped = 0  # seqs given up on

    def push(self, seq: int, item: Any) -> list[Any]:
        """Add a result; returns whatever can now be released, in seq order."""
        if self._next is not None and seq < self._next:
            self.late += 1
            return []
        if any(s == seq for s, *_ in self._heap):
            self.duplicates += 1
            return []
        self._tie += 1
        heapq.heappush(self._heap, (seq, self._clock(), self._tie, item))
        return self.due()

    def due(self) -> list[Any]:
        """Release what is in order, plus what waited too long or overflows the window."""
        out = []
        now = self._clock()
        while self._heap:
            seq, _arrived, _, item = self._heap[0]
            in_order = self._next is not None and seq == self._next
            overdue = now - min(a for _, a, _, _ in self._heap) >= self.max_wait_s
            if not (in_order or overdue or len(self._heap) > self.window or (self._next is None and len(self._heap) > 1)):
                break
            heapq.heappop(self._heap)
            if self._next is not None and seq > self._next:
                self.skipped += seq - self._next
            self._next = seq + 1
            out.append(item)
        return out

    def __len__(self) -> int:
        return len(self._heap)
