"""``jpeg8``: Ramey remap to bytes, baseline JPEG through OpenCV, plus a lossless validity mask.

The mask (:mod:`depth_codecs.mask`) restores the exact NaN set: decoded pixels the mask calls valid
are clamped to byte ≥ 1 so none of them turns NaN, and the rest are NaN whatever JPEG made of them.
Since the hole bytes are free, they are filled first (``fill="propagate"``, Ramey's left
propagation) so JPEG does not spend bits on, or ring around, the 0-valued holes.

Before libjpeg sees a payload, :func:`check_jpeg` walks its markers to the frame header: SOI,
well-formed segments, a baseline SOF0 with 8-bit precision, one component and the container's width
and height, and EOI as the last two bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .base import Codec, Encoded, check_int
from .container import Header
from .errors import DecodeError, EncodeError
from .holes import propagate
from .mask import decode_mask, encode_mask
from .png import metres_of
from .remap import RemapParams, choose_range, from_bytes, to_bytes

__all__ = ["FILLS", "Jpeg8", "check_jpeg"]

FILLS = ("propagate", "none")
_SOF_OTHER = {0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_STANDALONE = {0x01, *range(0xD0, 0xD8)}


def check_jpeg(data: memoryview, width: int, height: int, what: str) -> None:
    """Validate a JPEG's markers up to its SOF0 against the expected 8-bit grayscale image."""
    n = len(data)
    if n < 4 or bytes(data[:2]) != b"\xff\xd8":
        raise DecodeError(f"{what}: not a JPEG (no SOI marker)")
    if bytes(data[-2:]) != b"\xff\xd9":
        raise DecodeError(f"{what}: JPEG does not end with an EOI marker")
    pos = 2
    while True:
        if pos + 4 > n or data[pos] != 0xFF:
            raise DecodeError(f"{what}: JPEG marker expected at byte {pos}")
        marker = data[pos + 1]
        if marker in _STANDALONE or marker == 0xFF:
            pos += 1 if marker == 0xFF else 2
            continue
        (length,) = struct.unpack_from(">H", data, pos + 2)
        if length < 2 or pos + 2 + length > n:
            raise DecodeError(f"{what}: JPEG segment {marker:#04x} has a bad length {length}")
        if marker == 0xC0:
            if length != 11:
                raise DecodeError(f"{what}: JPEG SOF0 is {length} bytes, expected 11 for one component")
            precision, h, w, components = struct.unpack_from(">BHHB", data, pos + 4)
            if (precision, components) != (8, 1):
                raise DecodeError(f"{what}: JPEG is {precision}-bit with {components} components, "
                                  "expected 8-bit grayscale")
            if (w, h) != (width, height):
                raise DecodeError(f"{what}: JPEG SOF0 says {w}×{h}, the container {width}×{height}")
            return
        if marker in _SOF_OTHER:
            raise DecodeError(f"{what}: JPEG frame type {marker:#04x} is not baseline (SOF0)")
        if marker in (0xDA, 0xD9):
            raise DecodeError(f"{what}: JPEG scan or end before its frame header")
        pos += 2 + length


@dataclass(frozen=True, slots=True)
class Jpeg8Params(RemapParams):
    """The remap range, ``quality`` 1..100 (default 85, Ramey's) and ``fill`` for the hole bytes."""

    quality: int = 85
    fill: str = "propagate"

    def __post_init__(self) -> None:
        RemapParams.__post_init__(self)
        check_int("quality", self.quality, 1, 100)
        if self.fill not in FILLS:
            raise ValueError(f"fill must be one of {list(FILLS)}, got {self.fill!r}")


class Jpeg8(Codec):
    """Lossy: remap + JPEG; the NaN set is exact through the mask. Decodes to float32 metres."""

    name = "jpeg8"
    units = frozenset({"m", "mm"})
    lossless = False
    remaps = True
    has_mask = True
    Params = Jpeg8Params

    def _encode(self, array: np.ndarray, units: str, params: Any) -> Encoded:
        metres, valid = metres_of(array, units)
        lo, hi = choose_range(metres, valid, params)
        image, clipped = to_bytes(metres, valid, lo, hi)
        if params.fill == "propagate":
            image = propagate(image)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, params.quality])
        if not ok:  # pragma: no cover
            raise EncodeError(f"OpenCV could not JPEG-encode a {image.shape} image")
        return Encoded(buf.tobytes(), mask=encode_mask(valid), lo=lo, hi=hi, clipped=clipped)

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        valid = decode_mask(mask, header.width, header.height)
        check_jpeg(payload, header.width, header.height, self.name)
        image = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None or image.shape != (header.height, header.width):
            raise DecodeError(f"{self.name}: libjpeg could not decode the image data")
        out = from_bytes(np.maximum(image, 1), header.lo, header.hi)
        out[~valid] = np.nan
        return out

    def max_payload(self, width: int, height: int) -> int:
        # quality 100 on noise stays under ~1.3 bytes per pixel; headers and tables are < 1 KiB
        return 2 * width * height + 4096
