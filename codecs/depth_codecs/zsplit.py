"""``zsplit``: the frame's high bytes, then its low bytes, as one zstd frame. Lossless, any integer units.

Made for noisy images such as the Kinect's IR speckle, where ``kdz``'s run and delta coding finds
nothing to exploit: splitting the 16-bit words into byte planes lets zstd see the nearly constant high
bytes apart from the noisy low ones. Measured on emulated IR frames (640×488, 10-bit speckle): 185 KB
in 1.1 ms, against ``kdz``'s 270 KB in 4.9 ms and zstd on the raw words' 239 KB in 2.2 ms
(``docs/codecs.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import zstd
from .base import Codec, Encoded, check_int
from .container import Header
from .errors import DecodeError
from .units import MAX_VALUE

__all__ = ["Zsplit"]


@dataclass(frozen=True, slots=True)
class ZsplitParams:
    """``level``: zstd level 1..19 (default 1)."""

    level: int = 1

    def __post_init__(self) -> None:
        check_int("level", self.level, 1, 19)


class Zsplit(Codec):
    name = "zsplit"
    units = frozenset(MAX_VALUE)  # disparity, mm, ir10
    lossless = True
    Params = ZsplitParams

    def _encode(self, array: np.ndarray, units: str, params: ZsplitParams) -> Encoded:
        words = array.reshape(-1)
        planes = np.empty((2, words.size), np.uint8)
        np.right_shift(words, 8, out=planes[0], casting="unsafe")  # high bytes
        np.copyto(planes[1], words, casting="unsafe")  # low bytes (the cast keeps the value mod 256)
        return Encoded(zstd.compress(planes, params.level))

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        pixels = header.width * header.height
        planes = np.frombuffer(zstd.decompress_exact(payload, 2 * pixels, "zsplit"), np.uint8).reshape(2, pixels)
        array = (planes[0].astype(np.uint16) << 8 | planes[1]).reshape(header.height, header.width)
        top = int(array.max())
        if top > MAX_VALUE[header.units]:
            raise DecodeError(f"zsplit: value {top} is out of range for {header.units}")
        return array

    def max_payload(self, width: int, height: int) -> int:
        return 2 * width * height + 4096  # zstd never expands incompressible data by more than a little
