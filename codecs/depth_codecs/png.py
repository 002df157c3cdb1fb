"""PNG codecs through OpenCV: ``png16`` (lossless 16-bit) and ``png8`` (Ramey remap, 8-bit).

Before libpng sees a payload, :func:`check_png` walks its chunks: signature, IHDR first with the
container's width and height, the expected bit depth, grayscale, not interlaced; then only IDAT
chunks and a final empty IEND, every chunk's CRC correct and the chunks covering the payload
exactly. So the only allocation libpng can make is the frame the container declared.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .base import Codec, Encoded, check_int
from .container import Header
from .errors import DecodeError, EncodeError
from .remap import RemapParams, choose_range, from_bytes, to_bytes
from .ros import CONFIG_HEADER, check_config_header
from .units import MAX_VALUE, from_zero_none, to_zero_none, valid_mask

__all__ = ["Png8", "Png16", "check_png", "decode_png", "encode_png"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def encode_png(image: np.ndarray, level: int) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, level])
    if not ok:  # pragma: no cover - OpenCV fails only on unsupported arrays, which we never pass
        raise EncodeError(f"OpenCV could not PNG-encode a {image.dtype} {image.shape} image")
    return buf.tobytes()


def check_png(data: memoryview, width: int, height: int, bit_depth: int, what: str) -> None:
    """Validate a PNG's chunk structure and IHDR against the expected image (see the module doc)."""
    if bytes(data[:8]) != PNG_SIGNATURE:
        raise DecodeError(f"{what}: not a PNG (bad signature)")
    pos, n, seen_idat, index = 8, len(data), False, 0
    while True:
        if pos + 12 > n:
            raise DecodeError(f"{what}: PNG truncated at byte {pos} (no IEND)")
        length, kind = struct.unpack_from(">I4s", data, pos)
        if length > n - pos - 12:
            raise DecodeError(f"{what}: PNG chunk {kind!r} declares {length} bytes past the end")
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack_from(">I", data, pos + 8 + length)
        if zlib.crc32(body, zlib.crc32(kind)) != crc:
            raise DecodeError(f"{what}: PNG chunk {kind!r} has a bad CRC")
        if index == 0:
            if kind != b"IHDR" or length != 13:
                raise DecodeError(f"{what}: PNG does not start with a 13-byte IHDR")
            w, h, depth, color, compression, filt, interlace = struct.unpack(">IIBBBBB", body)
            if (w, h) != (width, height):
                raise DecodeError(f"{what}: PNG IHDR says {w}×{h}, the container {width}×{height}")
            if (depth, color, compression, filt, interlace) != (bit_depth, 0, 0, 0, 0):
                raise DecodeError(f"{what}: PNG IHDR is depth {depth} color type {color} interlace "
                                  f"{interlace}; expected {bit_depth}-bit grayscale, not interlaced")
        elif kind == b"IDAT":
            seen_idat = True
        elif kind == b"IEND":
            if length or not seen_idat or pos + 12 != n:
                raise DecodeError(f"{what}: PNG IEND misplaced, non-empty, or not at the end")
            return
        else:
            raise DecodeError(f"{what}: unexpected PNG chunk {kind!r}")
        pos += 12 + length
        index += 1


def png_cap(filtered: int) -> int:
    """The largest PNG of ``filtered`` bytes of scanlines (a filter byte per row included): zlib's
    compressBound, 12 bytes per IDAT chunk of at least 1 KiB, signature, IHDR, IEND."""
    deflated = filtered + (filtered >> 12) + (filtered >> 14) + (filtered >> 25) + 13
    return deflated + 12 * (deflated // 1024 + 1) + 64


def decode_png(data: memoryview, width: int, height: int, dtype: type, what: str) -> np.ndarray:
    check_png(data, width, height, 8 * np.dtype(dtype).itemsize, what)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.shape != (height, width) or image.dtype != dtype:
        raise DecodeError(f"{what}: libpng could not decode the image data")
    return image


@dataclass(frozen=True, slots=True)
class Png16Params:
    """``level``: zlib level 0..9 (default 3, ROS 2 compressedDepth's default)."""

    level: int = 3

    def __post_init__(self) -> None:
        check_int("level", self.level, 0, 9)


class Png16(Codec):
    """Lossless 16-bit grayscale PNG; the payload is ROS compressedDepth's png ``data``."""

    name = "png16"
    units = frozenset({"disparity", "mm", "ir10"})
    lossless = True
    Params = Png16Params

    def _encode(self, array: np.ndarray, units: str, params: Png16Params) -> Encoded:
        return Encoded(CONFIG_HEADER + encode_png(to_zero_none(array, units), params.level))

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        check_config_header(payload, self.name)
        image = decode_png(payload[len(CONFIG_HEADER):], header.width, header.height, np.uint16, self.name)
        top = MAX_VALUE[header.units] + (header.units == "disparity")
        if int(image.max()) > top:
            raise DecodeError(f"{self.name}: value {int(image.max())} is out of range for {header.units}")
        return from_zero_none(image, header.units)

    def max_payload(self, width: int, height: int) -> int:
        return len(CONFIG_HEADER) + png_cap(height * (2 * width + 1))


def metres_of(array: np.ndarray, units: str) -> tuple[np.ndarray, np.ndarray]:
    """(metres as float32 or float64, valid mask) for the remap codecs' accepted units."""
    valid = valid_mask(array, units)
    if units == "mm":
        return array * 0.001, valid
    return array, valid


@dataclass(frozen=True, slots=True)
class Png8Params(RemapParams):
    """The remap range (:class:`~depth_codecs.remap.RemapParams`) and ``level`` 0..9 (default 3)."""

    level: int = 3

    def __post_init__(self) -> None:
        RemapParams.__post_init__(self)
        check_int("level", self.level, 0, 9)


class Png8(Codec):
    """Ramey remap to bytes (0 = NaN), then 8-bit PNG; decodes to float32 metres."""

    name = "png8"
    units = frozenset({"m", "mm"})
    lossless = False
    remaps = True
    Params = Png8Params

    def _encode(self, array: np.ndarray, units: str, params: Any) -> Encoded:
        metres, valid = metres_of(array, units)
        lo, hi = choose_range(metres, valid, params)
        image, clipped = to_bytes(metres, valid, lo, hi)
        return Encoded(encode_png(image, params.level), lo=lo, hi=hi, clipped=clipped)

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        image = decode_png(payload, header.width, header.height, np.uint8, self.name)
        return from_bytes(image, header.lo, header.hi)

    def max_payload(self, width: int, height: int) -> int:
        return png_cap(height * (width + 1))
