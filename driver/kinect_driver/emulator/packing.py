"""MSB-first bit packing of 11-bit depth and 10-bit depth/IR pixels (reference §4).

The frame is one big-endian bit stream, row-major, no row padding: 8 pixels of 11 bits make 11 bytes
and 4 pixels of 10 bits make 5 bytes. Each output byte is built from the pixels it straddles, as whole
numpy columns, so the cost is a few dozen vector operations per frame.
"""

from __future__ import annotations

import numpy as np


def pack11(pixels: np.ndarray) -> np.ndarray:
    """Pack 11-bit values (any shape, size a multiple of 8) into bytes, MSB first.

    Returns a flat uint8 array of ``size * 11 // 8`` bytes. Values above 2047 are masked to 11 bits.
    """
    flat = np.asarray(pixels).reshape(-1)
    if flat.size % 8:
        raise ValueError(f"11-bit packing needs a multiple of 8 pixels, got {flat.size}")
    p = (flat.astype(np.uint16, copy=False) & 0x7FF).reshape(-1, 8)
    p0, p1, p2, p3, p4, p5, p6, p7 = (p[:, i] for i in range(8))
    out = np.empty((p.shape[0], 11), dtype=np.uint8)
    out[:, 0] = p0 >> 3
    out[:, 1] = ((p0 & 0x07) << 5) | (p1 >> 6)
    out[:, 2] = ((p1 & 0x3F) << 2) | (p2 >> 9)
    out[:, 3] = (p2 >> 1) & 0xFF
    out[:, 4] = ((p2 & 0x01) << 7) | (p3 >> 4)
    out[:, 5] = ((p3 & 0x0F) << 4) | (p4 >> 7)
    out[:, 6] = ((p4 & 0x7F) << 1) | (p5 >> 10)
    out[:, 7] = (p5 >> 2) & 0xFF
    out[:, 8] = ((p5 & 0x03) << 6) | (p6 >> 5)
    out[:, 9] = ((p6 & 0x1F) << 3) | (p7 >> 8)
    out[:, 10] = p7 & 0xFF
    return out.reshape(-1)


def pack10(pixels: np.ndarray) -> np.ndarray:
    """Pack 10-bit values (size a multiple of 4) into bytes, MSB first: 4 pixels -> 5 bytes."""
    flat = np.asarray(pixels).reshape(-1)
    if flat.size % 4:
        raise ValueError(f"10-bit packing needs a multiple of 4 pixels, got {flat.size}")
    p = (flat.astype(np.uint16, copy=False) & 0x3FF).reshape(-1, 4)
    p0, p1, p2, p3 = (p[:, i] for i in range(4))
    out = np.empty((p.shape[0], 5), dtype=np.uint8)
    out[:, 0] = p0 >> 2
    out[:, 1] = ((p0 & 0x03) << 6) | (p1 >> 4)
    out[:, 2] = ((p1 & 0x0F) << 4) | (p2 >> 6)
    out[:, 3] = ((p2 & 0x3F) << 2) | (p3 >> 8)
    out[:, 4] = p3 & 0xFF
    return out.reshape(-1)


def unpack_bits(data: bytes | np.ndarray, bits: int, count: int) -> np.ndarray:
    """Reference unpacker (bit by bit through numpy's unpackbits): for tests of the packers only."""
    raw = np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    bitstream = np.unpackbits(raw)[: count * bits].reshape(count, bits).astype(np.uint16)
    weights = (1 << np.arange(bits - 1, -1, -1)).astype(np.uint16)
    return (bitstream * weights).sum(axis=1).astype(np.uint16)
