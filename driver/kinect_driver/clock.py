"""The camera's clock: 32-bit 60 MHz packet timestamps, unwrapped to 64 bits and mapped to host time.

The counter wraps every 2**32 / 60 MHz ≈ 71.6 s (``reference/kinect-v1-usb.md`` §8). Both classes are
pure: the caller feeds them observations.
"""

from __future__ import annotations

from collections import deque

from .protocol import TICKS_PER_SECOND

__all__ = ["HostClockMapper", "TimestampUnwrapper"]

_WRAP = 1 << 32
_HALF = 1 << 31


class TimestampUnwrapper:
    """Turns a sequence of 32-bit counter values into a monotonic 64-bit count.

    The first value is taken as is (so 64-bit values start below 2**32). A value less than half the
    range ahead of the last accepted one moves forward (across a wrap if need be); a value behind it
    is unwrapped relative to it without moving the state, so one damaged timestamp cannot shift every
    later frame by 2**32. Only ``advance=True`` observations (complete frames) move the state.
    """

    def __init__(self) -> None:
        self._last32: int | None = None
        self._last64 = 0

    def unwrap(self, value32: int, *, advance: bool = True) -> int:
        value32 &= 0xFFFFFFFF
        if self._last32 is None:
            if advance:
                self._last32, self._last64 = value32, value32
            return value32
        delta = (value32 - self._last32) & 0xFFFFFFFF
        if delta >= _HALF:
            return self._last64 - (_WRAP - delta)
        value64 = self._last64 + delta
        if advance:
            self._last32, self._last64 = value32, value64
        return value64


class HostClockMapper:
    """Estimates host time (ns) from device ticks online, with the device clock's drift.

    Each observation pairs a frame's device time with the host time its last packet arrived. Arrival
    is the device time plus a transport latency that is never negative and rarely small, so the
    mapping follows the lower envelope: the smallest host-minus-device offset of each window of
    ``window_s`` seconds, with a straight line fitted through the minima of the last ``windows``
    windows (its slope is the drift).
    """

    _NOMINAL = 1e9 / TICKS_PER_SECOND  # host ns per device tick if both clocks were exact

    def __init__(self, window_s: float = 2.0, windows: int = 30) -> None:
        self._window_ticks = int(window_s * TICKS_PER_SECOND)
        self._minima: deque[tuple[int, float]] = deque(maxlen=windows)  # (ticks since origin, offset ns)
        self._origin: int | None = None
        self._window_start = 0
        self._window_min: tuple[int, float] | None = None
        self._slope = 0.0  # extra host ns per tick
        self._intercept = 0.0

    @property
    def drift_ppm(self) -> float:
        """How much faster (positive) the device clock runs than the host's, in parts per million."""
        return (self._NOMINAL / (self._NOMINAL + self._slope) - 1.0) * 1e6

    def observe(self, ticks: int, host_ns: int) -> None:
        """One (device ticks, host arrival ns) pair, in order."""
        if self._origin is None:
            self._origin = ticks
            self._window_start = ticks
        x = ticks - self._origin
        offset = host_ns - x * self._NOMINAL
        if self._window_min is None or offset < self._window_min[1]:
            self._window_min = (x, offset)
        if not self._minima or ticks - self._window_start >= self._window_ticks:
            self._minima.append(self._window_min)
            self._window_min = None
            self._window_start = ticks
            self._fit()

    def _fit(self) -> None:
        xs = [p[0] for p in self._minima]
        ys = [p[1] for p in self._minima]
        if len(xs) < 3:
            self._slope, self._intercept = 0.0, min(ys)
            return
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        sxx = sum((x - mx) ** 2 for x in xs)
        self._slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0
        self._intercept = my - self._slope * mx

    def to_host_ns(self, ticks: int) -> int:
        """Host time (ns) at which the device clock read ``ticks``, by the current estimate."""
        if self._origin is None:
            raise ValueError("no observation yet")
        x = ticks - self._origin
        return round(self._intercept + x * (self._NOMINAL + self._slope))
