"""The lossless validity mask of ``jpeg8``: one bit per pixel (rows padded to bytes), then zstd.

Measured in ``shared/reference/depth-codecs.md`` §5.4: ``np.packbits`` + zstd is as small as a 1-bit
PNG and about ten times faster (~3 KB, < 0.1 ms for a VGA frame).
"""

from __future__ import annotations

import numpy as np

from .errors import DecodeError
from .zstd import compress, decompress_exact

__all__ = ["MASK_LEVEL", "decode_mask", "encode_mask", "packed_size", "unpack_rows"]

MASK_LEVEL = 3


def packed_size(width: int, height: int) -> int:
    return height * ((width + 7) // 8)


def encode_mask(valid: np.ndarray) -> bytes:
    """H×W bool → zstd frame of the row-packed bits (MSB first)."""
    return compress(np.packbits(valid, axis=1).tobytes(), MASK_LEVEL)


def unpack_rows(packed: np.ndarray, width: int, height: int, what: str) -> np.ndarray:
    """Row-packed bits → H×W bool; the padding bits of every row must be 0."""
    rows = packed.reshape(height, -1)
    if width % 8 and np.any(rows[:, -1] & np.uint8((1 << (8 - width % 8)) - 1)):
        raise DecodeError(f"{what}: padding bits past the last column are set")
    return np.unpackbits(rows, axis=1, count=width).view(bool)


def decode_mask(data: bytes | memoryview, width: int, height: int) -> np.ndarray:
    """Inverse of :func:`encode_mask` (the zstd frame must declare exactly the packed size)."""
    packed = decompress_exact(data, packed_size(width, height), "mask")
    return unpack_rows(np.frombuffer(packed, np.uint8), width, height, "mask")
