"""Scan messages (MD/MS streams, GD/GS single scans) → :class:`Scan`, decoded for a whole scan at once.

Pure code, no I/O. A scan message is (reference §1.7)::

    <echo> LF  <status 99 or 00><check> LF  <4-char timestamp><check> LF
    <64 chars><check> LF × n   <1..64 chars><check> LF   LF

The layout of a message is fixed by the request (points × characters per value), so its length and
the place of every LF are known before anything is decoded: :class:`ScanLayout` precomputes them,
and :func:`decode_scan` checks the length, the LFs, every line's check character and the character
range with a handful of numpy operations before it decodes the values — no per-value Python loop.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .errors import ChecksumError, ProtocolError
from .scip import CHAR_OFFSET, MAX_BLOCK, SensorParams, check_char, decode, decode_values

__all__ = ["Scan", "ScanGeometry", "ScanLayout", "count_bad_lines", "decode_scan", "layout_for"]


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One revolution of the scanner.

    * ``timestamp_ms``: the sensor's millisecond timer at the scan's first step, unwrapped from 24 to
      64 bits since the laser was opened (int);
    * ``angles_rad``: each point's direction (float32, rad; 0 straight ahead, positive anticlockwise
      seen from above; the centre of its cluster of steps);
    * ``ranges_m``: distances (float32, metres), NaN where the sensor gave no valid reading;
    * ``errors``: int32, ``-1`` where the range is valid, else the value the sensor sent there (an
      error code below DMIN, or a value above DMAX), so codes never pass as distances;
    * ``host_time_ns``: ``time.time_ns()`` when the scan's last byte was read (0 when decoded offline);
    * ``values``: the raw values as sent (uint32: millimetres or codes), for checking against an emulator.
    """

    timestamp_ms: int
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    errors: np.ndarray
    host_time_ns: int = 0
    values: np.ndarray | None = field(default=None, repr=False)

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of the points with a valid range."""
        return self.errors < 0

    def points_xy(self) -> np.ndarray:
        """The valid points in the laser's frame (x forward, y left; metres), shape (n, 2)."""
        ok = self.valid
        r, a = self.ranges_m[ok], self.angles_rad[ok]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

    def __len__(self) -> int:
        return int(self.ranges_m.size)


@dataclass(frozen=True)
class ScanGeometry:
    """What a scan request fixes: steps, clustering, characters per value, and so the angles."""

    first_step: int
    last_step: int
    cluster: int
    chars: int
    angles_rad: np.ndarray = field(repr=False)

    @property
    def points(self) -> int:
        return int(self.angles_rad.size)

    @classmethod
    def of(cls, params: SensorParams, first_step: int, last_step: int, cluster: int, chars: int) -> ScanGeometry:
        n = max(cluster, 1)
        points = -(-(last_step - first_step + 1) // n)
        starts = first_step + n * np.arange(points, dtype=np.float64)
        ends = np.minimum(starts + n - 1, last_step)
        angles = ((starts + ends) / 2.0 - params.afrt) * params.step_rad
        angles = angles.astype(np.float32)
        angles.setflags(write=False)
        return cls(first_step, last_step, max(cluster, 1), chars, angles)


class ScanLayout:
    """Byte positions of a scan message's body (after echo and status line) for ``points`` values of
    ``chars`` characters: total length, LF positions, check characters, line starts, payload."""

    def __init__(self, points: int, chars: int) -> None:
        payload = points * chars
        if points < 1 or chars not in (2, 3):
            raise ValueError(f"a scan has at least one value of 2 or 3 characters, got {points} × {chars}")
        self.points, self.chars, self.payload = points, chars, payload
        lines = -(-payload // MAX_BLOCK)
        sizes = np.full(lines, MAX_BLOCK, dtype=np.int64)
        sizes[-1] = payload - MAX_BLOCK * (lines - 1)
        sizes = np.concatenate([[4], sizes])                         # the timestamp line first
        starts = np.concatenate([[0], np.cumsum(sizes + 2)[:-1]])    # each line: content, check, LF
        self.length = int(starts[-1] + sizes[-1] + 2 + 1)            # + the final empty line
        self.starts = starts
        self.checks = starts + sizes                                 # index of each check character
        self.lfs = np.concatenate([self.checks + 1, [self.length - 1]])
        data = [np.arange(s, s + n) for s, n in zip(starts[1:], sizes[1:])]
        self.payload_index = np.concatenate(data)
        for a in (self.starts, self.checks, self.lfs, self.payload_index):
            a.setflags(write=False)


@functools.lru_cache(maxsize=32)
def layout_for(points: int, chars: int) -> ScanLayout:
    """The (cached) layout of a scan message with ``points`` values of ``chars`` characters."""
    return ScanLayout(points, chars)


def count_bad_lines(body: bytes) -> int:
    """How many lines of a (possibly damaged) reply body have a wrong check character (slow path)."""
    bad = 0
    for line in body.split(b"\n"):
        if len(line) >= 2 and line[-1] != check_char(line[:-1]):
            bad += 1
    return bad


def decode_scan(body: bytes, layout: ScanLayout) -> tuple[int, np.ndarray]:
    """A scan message's body (everything after the status line's LF, up to and including the final
    LF) → (24-bit timestamp, uint32 values).

    Raises:
        ChecksumError: one or more lines have a wrong check character (``bad_lines`` says how many).
        ProtocolError: the body has the wrong length (a line lost or cut), an LF out of place, or a
            character outside the encoding's range. ``bad_lines`` counts the damaged lines found too.
    """
    if len(body) != layout.length:
        raise ProtocolError(f"scan body is {len(body)} bytes, expected {layout.length} "
                            f"({layout.points} values of {layout.chars} characters)",
                            bad_lines=count_bad_lines(body))
    arr = np.frombuffer(body, dtype=np.uint8)
    if not np.all(arr[layout.lfs] == 0x0A):
        raise ProtocolError("scan body has a line break out of place", bad_lines=count_bad_lines(body))
    # Content sums of every line: a cumulative sum read at each line's start and check character.
    cum = np.concatenate([[0], np.cumsum(arr, dtype=np.int64)])
    sums = cum[layout.checks] - cum[layout.starts]
    expected = (sums & 0x3F) + CHAR_OFFSET
    bad = int(np.count_nonzero(expected != arr[layout.checks]))
    if bad:
        raise ChecksumError(f"{bad} line(s) of the scan have a wrong check character", bad_lines=bad)
    timestamp = decode(body[:4])
    values = decode_values(arr[layout.payload_index], layout.chars)
    return timestamp, values
