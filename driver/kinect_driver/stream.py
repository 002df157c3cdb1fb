"""A running depth or IR stream: iso transfers → packets → assembler → a latest-wins queue → frames.

Assembly runs on the USB event thread, as transfers complete; unpacking runs in :meth:`FrameStream.read`,
on the reader's thread, so frames nobody reads are never unpacked. The queue between them holds packed
frames and its overflow rule is *latest wins*: when the reader falls behind, the oldest waiting frame
is dropped and counted in ``frames_overwritten``.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .assembler import AssembledFrame, FrameAssembler
from .clock import HostClockMapper, TimestampUnwrapper
from .depth import Calibration
from .errors import KinectTimeoutError, StreamClosedError
from .iso import IsoStream
from .packets import PacketStats
from .protocol import StreamMode
from .unpack import unpack10, unpack11

__all__ = ["Frame", "FrameStream", "StreamStats"]


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame as delivered to the user.

    ``data`` is H×W uint16: raw disparity (``"11bit"``, 2047 = none; ``"10bit"``, 1023 = none),
    millimetres (``"mm"``, 0 = none) or 10-bit IR. ``seq`` counts the frames the device started since
    the stream was opened (a gap means frames were dropped); ``timestamp`` is the device clock (60 MHz
    ticks) unwrapped to 64 bits; ``host_time_ns`` is ``time.time_ns()`` when the frame's last packet
    arrived. ``complete`` is False only with ``incomplete="mark"``: then ``lost_packets`` of its
    packets are missing and their pixels hold the no-reading value (0 for IR).
    """

    data: np.ndarray
    stream: str
    mode: str
    seq: int
    timestamp: int
    host_time_ns: int
    lost_packets: int
    complete: bool


@dataclass(frozen=True)
class StreamStats:
    """A snapshot of one stream's counters since it started."""

    stream: str
    mode: str
    fps: float  # frames handed to the queue over the last second
    frames_delivered: int  # returned by read()
    frames_dropped: int  # incomplete frames discarded (incomplete="drop"), plus frames of which nothing arrived
    frames_overwritten: int  # waiting frames replaced by newer ones because the reader fell behind
    frames_marked: int  # incomplete frames delivered marked (incomplete="mark")
    packets_lost: int
    invalid_magic: int
    assembler: dict[str, int]
    packets: dict[str, int]
    cpu_seconds: float  # the driver's own CPU for this stream: transfer callbacks plus unpacking in read()


@dataclass
class _Packed:
    assembled: AssembledFrame
    timestamp: int
    host_time_ns: int


class _LatestQueue:
    """Bounded hand-over from the event thread to the reader; a full queue drops its oldest frame."""

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"queue_size must be at least 1, got {maxsize}")
        self._items: deque[_Packed] = deque()
        self._maxsize = maxsize
        self._cond = threading.Condition()
        self._end: BaseException | None = None
        self.overwritten = 0

    def put(self, item: _Packed) -> None:
        with self._cond:
            if self._end is not None:
                return
            if len(self._items) >= self._maxsize:
                self._items.popleft()
                self.overwritten += 1
            self._items.append(item)
            self._cond.notify()

    def end(self, reason: BaseException) -> None:
        """No more frames: readers get what is queued, then ``reason`` is raised."""
        with self._cond:
            if self._end is None:
                self._end = reason
            self._cond.notify_all()

    def get(self, timeout: float | None) -> _Packed:
        with self._cond:
            deadline = None if timeout is None else time.monotonic() + timeout
            while not self._items:
                if self._end is not None:
                    raise self._end
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise KinectTimeoutError(f"no frame within {timeout:g} s")
                self._cond.wait(remaining)
            return self._items.popleft()


class FrameStream:
    """A started depth or IR stream. Use as a context manager; ``stop()`` is safe to call twice.

    Created by :meth:`KinectDevice.start_depth` / :meth:`KinectDevice.start_ir`.
    """

    def __init__(
        self,
        *,
        mode: StreamMode,
        output: str,
        backend: Any,
        handle: int,
        packet_size: int,
        calibration: Calibration,
        start_device: Callable[[], None],
        stop_device: Callable[[], None],
        on_stopped: Callable[[FrameStream], None],
        incomplete: str = "drop",
        queue_size: int = 4,
        iterate_timeout: float = 5.0,
        transfers: int | None = None,
        packets_per_transfer: int | None = None,
    ) -> None:
        if incomplete not in ("drop", "mark"):
            raise ValueError(f'incomplete must be "drop" or "mark", got {incomplete!r}')
        self.mode = mode
        self.output = output
        self.stream = mode.stream
        self.incomplete = incomplete
        self.iterate_timeout = iterate_timeout
        self._calibration = calibration
        self._start_device, self._stop_device, self._on_stopped = start_device, stop_device, on_stopped
        self._queue = _LatestQueue(queue_size)
        self._assembler = FrameAssembler(mode)
        self._packet_stats = PacketStats()
        self._unwrapper = TimestampUnwrapper()
        self.clock = HostClockMapper()
        self._recent: deque[int] = deque()
        self._delivered = 0
        self._dropped = 0
        self._marked = 0
        self._read_cpu = 0.0
        self._stopped = False
        self._lock = threading.Lock()
        self._iso = IsoStream(backend, handle, mode.endpoint, packet_size, self._consume, self._queue.end,
                              transfers=transfers, packets=packets_per_transfer)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> FrameStream:
        # libfreenect's order: transfers first, then the registers that start the camera's stream
        self._iso.start()
        try:
            self._start_device()
        except BaseException:
            self._iso.stop()
            raise
        return self

    def stop(self) -> None:
        """Stop the camera's stream and the transfers; readers then get :class:`StreamClosedError`.

        Never raises, also after an unplug.
        """
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        with contextlib.suppress(Exception):
            self._stop_device()
        self._iso.stop()
        self._queue.end(StreamClosedError(f"the {self.stream} stream was stopped"))
        self._on_stopped(self)

    close = stop

    def __enter__(self) -> FrameStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the event thread's side -------------------------------------------------------------------
    def _consume(self, slots: np.ndarray, lengths: np.ndarray, statuses: np.ndarray, host_ns: int) -> None:
        for frame in self._assembler.feed_transfer(slots, lengths, statuses, self._packet_stats):
            if not frame.complete and self.incomplete == "drop":
                self._dropped += 1
                continue
            timestamp = self._unwrapper.unwrap(frame.timestamp, advance=frame.complete)
            if frame.complete:
                self.clock.observe(timestamp, host_ns)
            self._recent.append(host_ns)
            self._queue.put(_Packed(frame, timestamp, host_ns))

    # --- the reader's side -------------------------------------------------------------------------
    def read(self, timeout: float | None = 1.0) -> Frame:
        """The next frame. Raises :class:`KinectTimeoutError` after ``timeout`` seconds without one,
        :class:`DeviceGoneError` after an unplug, :class:`StreamClosedError` once stopped."""
        packed = self._queue.get(timeout)
        frame = packed.assembled
        started = time.thread_time()
        data = self._unpack(frame)
        self._read_cpu += time.thread_time() - started
        if not frame.complete:
            self._marked += 1
        self._delivered += 1
        return Frame(
            data=data,
            stream=self.stream,
            mode=self.output,
            seq=frame.seq,
            timestamp=packed.timestamp,
            host_time_ns=packed.host_time_ns,
            lost_packets=frame.lost_packets,
            complete=frame.complete,
        )

    def frames(self, timeout: float | None = None) -> Iterator[Frame]:
        """Frames until the stream stops; each wait is bounded by ``timeout`` (default ``iterate_timeout``)."""
        timeout = self.iterate_timeout if timeout is None else timeout
        while True:
            try:
                yield self.read(timeout)
            except StreamClosedError:
                return

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def _unpack(self, frame: AssembledFrame) -> np.ndarray:
        mode = self.mode
        if mode.bits == 11:
            data = unpack11(frame.data)
        else:
            data = unpack10(frame.data, (mode.height, mode.width))
        if not frame.complete:
            fill = mode.no_reading if mode.no_reading is not None else 0
            flat = data.reshape(-1)
            for position in np.flatnonzero(frame.missing):
                start = int(position) * mode.payload_size
                end = min(start + mode.payload_size, mode.frame_bytes)
                flat[start * 8 // mode.bits : (end * 8 - 1) // mode.bits + 1] = fill
        if self.output == "mm":
            table = self._calibration.raw_to_mm_table
            data = table[data]
        return data

    # --- status ------------------------------------------------------------------------------------
    @property
    def stats(self) -> StreamStats:
        now = time.time_ns()
        recent = self._recent
        while recent and now - recent[0] > 1_000_000_000:
            recent.popleft()
        assembler = self._assembler.stats
        return StreamStats(
            stream=self.stream,
            mode=self.output,
            fps=float(len(recent)),
            frames_delivered=self._delivered,
            frames_dropped=self._dropped + assembler.frames_skipped,
            frames_overwritten=self._queue.overwritten,
            frames_marked=self._marked,
            packets_lost=assembler.packets_lost,
            invalid_magic=self._packet_stats.invalid_magic,
            assembler=assembler.as_dict(),
            packets=self._packet_stats.as_dict(),
            cpu_seconds=self._iso.stats.callback_cpu_s + self._read_cpu,
        )

    @property
    def transfers_in_flight(self) -> int:
        return self._iso.in_flight
