"""``raw``: the pixels as they are, little-endian (uint16, or float32 for metres); any units."""

from __future__ import annotations

import numpy as np

from .base import Codec, Encoded
from .container import Header
from .errors import DecodeError
from .units import MAX_VALUE, UNITS

__all__ = ["Raw"]


class Raw(Codec):
    """Bit-exact, no compression: the baseline every ratio is measured against."""

    name = "raw"
    units = frozenset(UNITS)
    lossless = True

    def _encode(self, array: np.ndarray, units: str, params: object) -> Encoded:
        return Encoded(array.tobytes())

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        dtype = np.dtype("<f4" if header.units == "m" else "<u2")
        size = header.width * header.height * dtype.itemsize
        if len(payload) != size:
            raise DecodeError(f"raw payload is {len(payload)} bytes, expected {size} for "
                              f"{header.width}×{header.height} {header.units}")
        array = np.frombuffer(payload, dtype).reshape(header.height, header.width).copy()
        if header.units in ("disparity", "ir10") and int(array.max()) > MAX_VALUE[header.units]:
            raise DecodeError(f"raw: value {int(array.max())} is out of range for {header.units}")
        return array

    def max_payload(self, width: int, height: int) -> int:
        return 4 * width * height
