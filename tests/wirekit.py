"""A test-side Kinect packetizer and fault injector, written from the reference for the assembler tests.

Independent of both the driver's parser and the emulator's packetizer: frames in, iso transfers out.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

SLOT = 1920


def pack(pixels: np.ndarray, bits: int) -> bytes:
    """MSB-first bit packing, bit by bit (slow and obviously right)."""
    flat = np.asarray(pixels, dtype=np.uint32).reshape(-1)
    shifts = np.arange(bits - 1, -1, -1, dtype=np.uint32)
    return np.packbits(((flat[:, None] >> shifts) & 1).astype(np.uint8).reshape(-1)).tobytes()


def unpack_reference(data: bytes, bits: int) -> np.ndarray:
    """Bit-by-bit unpacking reference."""
    b = np.unpackbits(np.frombuffer(data, dtype=np.uint8)).reshape(-1, bits).astype(np.uint32)
    return (b * (1 << np.arange(bits - 1, -1, -1, dtype=np.uint32))).sum(axis=1).astype(np.uint16)


def header(flag: int, seq: int, total_length: int, timestamp: int) -> bytes:
    return b"RB" + bytes([0, flag, 0x42, seq & 0xFF]) + struct.pack(">H", total_length) + struct.pack("<I", timestamp & 0xFFFFFFFF)


@dataclass
class Packet:
    data: bytes  # header + payload as on the wire
    frame: int  # index of the frame it belongs to (-1: none)
    status: int = 0


def frame_packets(packed: bytes, base: int, payload: int, seq0: int, timestamp: int, frame: int) -> list[Packet]:
    n = -(-len(packed) // payload)
    out = []
    for i in range(n):
        chunk = packed[i * payload : (i + 1) * payload]
        kind = 1 if i == 0 else 5 if i == n - 1 else 2
        out.append(Packet(header(base | kind, seq0 + i, 12 + len(chunk), timestamp) + chunk, frame))
    return out


def stream(frames: list[bytes], base: int, payload: int, *, seq0: int = 0, ts0: int = 1000,
           ticks: int = 2_000_000, idle: int = 20) -> list[Packet | None]:
    """The packets of consecutive frames, with ``idle`` empty microframes (None) after each."""
    out: list[Packet | None] = []
    seq = seq0
    for k, packed in enumerate(frames):
        pk = frame_packets(packed, base, payload, seq, ts0 + k * ticks, k)
        seq += len(pk)
        out.extend(pk)
        out.extend([None] * idle)
    return out


def transfers(packets: list[Packet | None], per_transfer: int = 16, slot: int = SLOT):
    """Iso transfers as the driver's consumer sees them: (slots, actual_lengths, statuses)."""
    for start in range(0, len(packets), per_transfer):
        chunk = packets[start : start + per_transfer]
        slots = np.zeros((per_transfer, slot), dtype=np.uint8)
        lengths = np.zeros(per_transfer, dtype=np.uint32)
        statuses = np.zeros(per_transfer, dtype=np.int32)
        for i, p in enumerate(chunk):
            if p is None:
                continue
            data = p.data[:slot]
            slots[i, : len(data)] = np.frombuffer(data, dtype=np.uint8)
            lengths[i] = len(data)
            statuses[i] = p.status
        yield slots, lengths, statuses
