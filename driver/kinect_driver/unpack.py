"""Unpacking of the camera's packed pixels: 11-bit depth and 10-bit depth/IR, vectorized with numpy.

The camera sends each frame as one big-endian bit stream: pixel 0 is the most significant 11 (or 10)
bits, then pixel 1, row-major with no row padding (``reference/kinect-v1-usb.md`` §4). Eight 11-bit
pixels fill 11 bytes and four 10-bit pixels 5 bytes, so each pixel's bits sit at a fixed offset
inside its group: every pixel is read with one strided big-endian 16- or 32-bit load, a shift and a
mask, for all groups at once.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unpack10", "unpack11"]


def _unpack(data: bytes | bytearray | memoryview | np.ndarray, bits: int, shape: tuple[int, int]) -> np.ndarray:
    height, width = shape
    if height <= 0 or width <= 0:
        raise ValueError(f"shape must be positive, got {shape}")
    pixels = height * width
    group_pixels = 8 if bits == 11 else 4  # pixels per whole number of bytes
    group_bytes = group_pixels * bits // 8
    if pixels % group_pixels:
        raise ValueError(f"{pixels} pixels are not a whole number of {group_pixels}-pixel groups")
    expected = pixels * bits // 8
    raw = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    if raw.dtype != np.uint8:
        raise TypeError(f"packed data must be bytes or a uint8 array, got {raw.dtype}")
    if raw.size != expected:
        raise ValueError(f"{bits}-bit {width}x{height} needs {expected} packed bytes, got {raw.size}")
    groups = pixels // group_pixels
    mask = (1 << bits) - 1
    out = np.empty((groups, group_pixels), dtype=np.uint16)
    for j in range(group_pixels):
        first_bit = bits * j
        byte, offset = divmod(first_bit, 8)
        if offset + bits <= 16:
            word = np.ndarray((groups,), dtype=">u2", buffer=raw, offset=byte, strides=(group_bytes,))
            np.bitwise_and(word >> (16 - bits - offset), mask, out=out[:, j], casting="unsafe")
        else:
            word = np.ndarray((groups,), dtype=">u4", buffer=raw, offset=byte, strides=(group_bytes,))
            np.bitwise_and(word >> (32 - bits - offset), mask, out=out[:, j], casting="unsafe")
    return out.reshape(height, width)


def unpack11(data: bytes | bytearray | memoryview | np.ndarray) -> np.ndarray:
    """One 640x480 frame of packed 11-bit depth (422 400 bytes) → ``(480, 640)`` uint16 raw disparity.

    Raw values are 0..2046, 2047 meaning no reading. Raises ValueError for any other length.
    """
    return _unpack(data, 11, (480, 640))


def unpack10(data: bytes | bytearray | memoryview | np.ndarray, shape: tuple[int, int] = (488, 640)) -> np.ndarray:
    """Packed 10-bit pixels (IR 640x488 by default, or 10-bit depth with ``(480, 640)``) → uint16 ``shape``."""
    return _unpack(data, 10, shape)
