"""Frame -> Kinect iso packets (reference §3): the stream modes, headers and per-frame packet arrays.

A frame's packets are built as one (m, 1920) uint8 array, a row per packet: the 12-byte header, then
the payload (1748 bytes per depth packet, 1908 per video/IR packet; the last packet carries the
remainder). Rows are copied into transfer buffers a slice at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import (
    DEPTH_PAYLOAD,
    EOF,
    EP_DEPTH,
    EP_VIDEO,
    FLAG_DEPTH,
    FLAG_VIDEO,
    HEADER_BYTE4,
    HEADER_SIZE,
    ISO_MAX_PACKET,
    MOF,
    SOF,
    TICKS_PER_FRAME,
)
from .packing import pack10, pack11

ROW = ISO_MAX_PACKET


@dataclass(frozen=True)
class StreamMode:
    """One emulated stream mode: which endpoint, how pixels pack, how a frame splits into packets."""

    name: str
    stream: str
    endpoint: int
    flag_base: int
    shape: tuple[int, int]
    bits: int
    payload: int

    @property
    def frame_bytes(self) -> int:
        return self.shape[0] * self.shape[1] * self.bits // 8

    @property
    def packets(self) -> int:
        return -(-self.frame_bytes // self.payload)

    @property
    def last_payload(self) -> int:
        return self.frame_bytes - (self.packets - 1) * self.payload


MODES = {
    "11bit": StreamMode("11bit", "depth", EP_DEPTH, FLAG_DEPTH, (480, 640), 11, DEPTH_PAYLOAD),
    "10bit": StreamMode("10bit", "depth", EP_DEPTH, FLAG_DEPTH, (480, 640), 10, DEPTH_PAYLOAD),
    "ir": StreamMode("ir", "ir", EP_VIDEO, FLAG_VIDEO, (488, 640), 10, 1908),
}

# Device time of frame k of a stream: T0 + k * 2 000 000 ticks (60 MHz, 30 fps), the same at any
# pace. The T0s put the 32-bit wrap early in every stream so that drivers' unwrapping is exercised:
# depth wraps between frames 149 and 150 (5.0 s), IR between frames 99 and 100 (3.3 s). The odd
# offsets keep the wrap away from an exact zero.
T0 = {"depth": 2**32 - 150 * TICKS_PER_FRAME + 123_457, "ir": 2**32 - 100 * TICKS_PER_FRAME + 654_321}


def timestamp(stream: str, k: int) -> int:
    """64-bit device timestamp of frame k of a stream."""
    return T0[stream] + k * TICKS_PER_FRAME


def frame_index(stream: str, ts: int) -> int | None:
    """Inverse of :func:`timestamp`; None for a value that is no frame's timestamp."""
    k, rest = divmod(ts - T0[stream], TICKS_PER_FRAME)
    return k if rest == 0 and k >= 0 else None


class Packetizer:
    """Builds the base packets (before any wire fault) of frames of one mode."""

    def __init__(self, mode: StreamMode) -> None:
        self.mode = mode
        m = mode.packets
        lengths = np.full(m, HEADER_SIZE + mode.payload, dtype=np.int64)
        lengths[-1] = HEADER_SIZE + mode.last_payload
        self.lengths = lengths
        self.lengths.setflags(write=False)
        header = np.zeros((m, HEADER_SIZE), dtype=np.uint8)
        header[:, 0], header[:, 1] = ord("R"), ord("B")
        header[:, 3] = mode.flag_base | MOF
        header[0, 3] = mode.flag_base | SOF
        header[-1, 3] = mode.flag_base | EOF
        header[:, 4] = HEADER_BYTE4
        header[:, 6] = lengths >> 8          # total length incl. header, big-endian
        header[:, 7] = lengths & 0xFF
        self._header = header
        self._arange = np.arange(m, dtype=np.int64)

    def pack(self, raw: np.ndarray) -> np.ndarray:
        """Pack a raw frame (uint16, mode's shape) into the mode's wire bytes."""
        if raw.shape != self.mode.shape:
            raise ValueError(f"{self.mode.name} frame must be {self.mode.shape}, got {raw.shape}")
        return pack11(raw) if self.mode.bits == 11 else pack10(raw)

    def build(self, raw: np.ndarray, seq0: int, ts: int) -> np.ndarray:
        """The (m, 1920) packet rows of one frame whose first packet has sequence number ``seq0``."""
        mode = self.mode
        packed = self.pack(raw)
        m, p = mode.packets, mode.payload
        rows = np.zeros((m, ROW), dtype=np.uint8)
        rows[:, :HEADER_SIZE] = self._header
        rows[:, 5] = (seq0 + self._arange) & 0xFF
        rows[:, 8:12] = np.frombuffer((ts & 0xFFFFFFFF).to_bytes(4, "little"), dtype=np.uint8)
        rows[:m - 1, HEADER_SIZE:HEADER_SIZE + p] = packed[:(m - 1) * p].reshape(m - 1, p)
        rows[m - 1, HEADER_SIZE:HEADER_SIZE + mode.last_payload] = packed[(m - 1) * p:]
        return rows
