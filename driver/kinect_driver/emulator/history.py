"""What the emulator sent: one record per frame the device started, for tests to compare against."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

HISTORY_FRAMES = 20_000


@dataclass(frozen=True, slots=True)
class SentFrame:
    """A frame the emulated device started sending.

    Attributes:
        timestamp: 64-bit device timestamp (exactly the driver's ``Frame.timestamp``).
        seq: frame index k since that stream was started.
        faulted: a wire fault touched one of its packets, moved a packet in or out, or a packet was
            lost because no transfer was queued, or the stream stopped or the device went away
            before the frame was complete.
        epoch: plug epoch (0 at creation, +1 per replug).
        sensor: the :class:`~kinect_driver.emulator.scenes.SensorState` (motor tilt, robot pose) the
            frame was rendered from; pass it to ``frame_for(..., sensor=...)`` to recompute the frame.
    """

    timestamp: int
    seq: int
    faulted: bool
    epoch: int
    sensor: Any = None


class FrameRecord:
    """Mutable counterpart of :class:`SentFrame` while the wire thread may still mark it faulted."""

    __slots__ = ("epoch", "faulted", "k", "mode", "sensor", "stream", "timestamp")

    def __init__(self, stream: str, mode: str, k: int, timestamp: int, epoch: int, faulted: bool,
                 sensor: Any = None) -> None:
        self.stream, self.mode, self.k, self.timestamp = stream, mode, k, timestamp
        self.epoch, self.faulted, self.sensor = epoch, faulted, sensor

    def frozen(self) -> SentFrame:
        return SentFrame(self.timestamp, self.k, self.faulted, self.epoch, self.sensor)


class History:
    """Bounded per-stream record of started frames, indexed by timestamp (latest wins)."""

    def __init__(self, maxlen: int = HISTORY_FRAMES) -> None:
        self._lock = threading.Lock()
        self._frames: dict[str, deque[FrameRecord]] = {"depth": deque(), "ir": deque()}
        self._by_ts: dict[str, dict[int, FrameRecord]] = {"depth": {}, "ir": {}}
        self._maxlen = maxlen

    def add(self, record: FrameRecord) -> None:
        with self._lock:
            frames = self._frames[record.stream]
            frames.append(record)
            self._by_ts[record.stream][record.timestamp] = record
            if len(frames) > self._maxlen:
                old = frames.popleft()
                index = self._by_ts[record.stream]
                if index.get(old.timestamp) is old:
                    del index[old.timestamp]

    def list(self, stream: str) -> list[SentFrame]:
        with self._lock:
            return [r.frozen() for r in self._frames[_check_stream(stream)]]

    def find(self, stream: str, timestamp: int) -> FrameRecord | None:
        with self._lock:
            return self._by_ts[_check_stream(stream)].get(timestamp)


def _check_stream(stream: str) -> str:
    if stream not in ("depth", "ir"):
        raise ValueError(f"unknown stream {stream!r}; expected 'depth' or 'ir'")
    return stream
