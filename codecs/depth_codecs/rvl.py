"""``rvl``: Wilson's run-length + variable-length delta code (ISS 2017), as ROS compressedDepth writes it.

The image is read in raster order as pairs (a run of zeros, a run of non-zeros) followed by each
non-zero pixel's zigzag delta from the previous non-zero pixel. Every integer is written in 4-bit
nibbles (3 value bits, low first; bit 3 = more follows), eight nibbles per 32-bit word with the first
in the most significant position, words little-endian, the last word zero-padded. The payload is
ROS's ``data``: ConfigHeader, u32 cols, u32 rows, words.

Encoding is vectorized end to end. Decoding turns nibbles into integers vectorized, then walks the
(zeros, non-zeros) run headers — a loop over runs, not pixels — and places the deltas vectorized.
"""

from __future__ import annotations

import struct

import numpy as np

from .base import Codec, Encoded
from .container import Header
from .errors import DecodeError
from .ros import CONFIG_HEADER, check_config_header
from .units import MAX_VALUE, from_zero_none, to_zero_none

__all__ = ["Rvl", "rvl_decode", "rvl_encode"]

_PREFIX = len(CONFIG_HEADER) + 8
_MAX_NIBBLES = 8  # a run length ≤ 4096² needs 8 nibbles; a zigzag delta ≤ 131071 needs 6
_THRESHOLDS = 8 ** np.arange(1, _MAX_NIBBLES + 1, dtype=np.int64)


def rvl_encode(flat: np.ndarray) -> bytes:
    """RVL words of a 1-D uint16 array (raster order)."""
    v = flat.astype(np.int64)
    nz = v != 0
    bounds = np.concatenate(([0], np.flatnonzero(nz[1:] != nz[:-1]) + 1, [v.size]))
    lengths = np.diff(bounds)
    if nz[0]:
        lengths = np.concatenate(([0], lengths))  # every pair starts with a (maybe empty) zero run
    if lengths.size % 2:
        lengths = np.concatenate((lengths, [0]))  # trailing zeros: a pair with no non-zeros
    zeros, nonzeros = lengths[0::2], lengths[1::2]
    pairs = zeros.size
    values = v[nz]
    delta = np.diff(values, prepend=0)
    zigzag = (delta << 1) ^ (delta >> 63)
    stream = np.empty(2 * pairs + values.size, dtype=np.int64)
    head = 2 * np.arange(pairs) + np.concatenate(([0], np.cumsum(nonzeros)[:-1]))
    stream[head] = zeros
    stream[head + 1] = nonzeros
    stream[2 * (np.repeat(np.arange(pairs), nonzeros) + 1) + np.arange(values.size)] = zigzag
    return _vle_pack(stream)


def _vle_pack(stream: np.ndarray) -> bytes:
    count = np.ones(stream.size, dtype=np.int64)
    big = np.flatnonzero(stream >= 8)  # few values need more than one nibble: handle those apart
    count[big] = np.searchsorted(_THRESHOLDS, stream[big], side="right") + 1
    starts = np.cumsum(count) - count
    total = int(starts[-1] + count[-1]) if stream.size else 0
    nibbles = np.zeros(total + (-total) % 8, dtype=np.uint8)
    nibbles[starts] = (stream & 7) | ((count > 1) << 3)
    for j in range(1, int(count.max(initial=1))):
        sel = big[count[big] > j]
        nibbles[starts[sel] + j] = ((stream[sel] >> (3 * j)) & 7) | ((count[sel] > j + 1) << 3)
    octets = (nibbles[0::2] << 4) | nibbles[1::2]
    return octets.reshape(-1, 4)[:, ::-1].tobytes()  # first nibble in each word's top bits, LE words


def _vle_unpack(words: memoryview) -> tuple[np.ndarray, int]:
    """The integers of a nibble stream and how many nibbles each prefix of them used."""
    octets = np.frombuffer(words, np.uint8).reshape(-1, 4)[:, ::-1].ravel()
    nibbles = np.empty(octets.size * 2, dtype=np.uint8)
    nibbles[0::2] = octets >> 4
    nibbles[1::2] = octets & 15
    ends = np.flatnonzero(nibbles < 8)
    if ends.size == 0:
        raise DecodeError("rvl: no complete value in the nibble stream")
    starts = np.concatenate(([0], ends[:-1] + 1))
    lengths = ends - starts + 1
    if int(lengths.max()) > _MAX_NIBBLES:
        raise DecodeError(f"rvl: a value runs over {_MAX_NIBBLES} nibbles")
    values = (nibbles[starts] & 7).astype(np.int64)
    long = np.flatnonzero(lengths > 1)  # few values span several nibbles: add their higher digits
    for k in range(1, int(lengths.max())):
        long = long[lengths[long] > k]
        values[long] |= (nibbles[starts[long] + k] & 7).astype(np.int64) << (3 * k)
    return values, nibbles.size - int(ends[-1]) - 1


def rvl_decode(words: memoryview, pixels: int) -> np.ndarray:
    """Inverse of :func:`rvl_encode` for an image of ``pixels`` pixels; strict about the structure."""
    if len(words) % 4 or not words:
        raise DecodeError(f"rvl: {len(words)} bytes of words is not a positive multiple of 4")
    values, _ = _vle_unpack(words)
    heads: list[int] = []
    runs: list[int] = []
    i, pixel, n = 0, 0, values.size
    while pixel < pixels:
        if i + 2 > n:
            raise DecodeError(f"rvl: stream ends after {pixel} of {pixels} pixels")
        zeros, nonzeros = int(values[i]), int(values[i + 1])
        if pixel + zeros + nonzeros > pixels or (zeros == 0 and nonzeros == 0):
            raise DecodeError(f"rvl: run ({zeros}, {nonzeros}) at pixel {pixel} does not fit {pixels} pixels")
        heads.append(i)
        runs += (zeros, nonzeros)
        i += 2 + nonzeros
        pixel += zeros + nonzeros
    if i > n:
        raise DecodeError("rvl: stream ends inside a run of deltas")
    # what follows the last run can only be the zero padding of the last word
    if np.any(values[i:]) or (n - i) > 7:
        raise DecodeError("rvl: data after the last run")
    is_delta = np.ones(i, dtype=bool)
    head = np.asarray(heads)
    is_delta[head] = False
    is_delta[head + 1] = False
    z = values[:i][is_delta]
    pixels_nz = np.cumsum((z >> 1) ^ -(z & 1))
    if pixels_nz.size and (int(pixels_nz.min()) <= 0 or int(pixels_nz.max()) > 0xFFFF):
        raise DecodeError("rvl: a non-zero run decodes to a value outside 1..65535")
    nonzero = np.repeat(np.tile([False, True], len(heads)), runs)
    out = np.zeros(pixels, dtype=np.uint16)
    out[nonzero] = pixels_nz
    return out


class Rvl(Codec):
    """Lossless RVL; the payload is ROS compressedDepth's rvl ``data``."""

    name = "rvl"
    units = frozenset({"disparity", "mm", "ir10"})
    lossless = True

    def _encode(self, array: np.ndarray, units: str, params: object) -> Encoded:
        h, w = array.shape
        words = rvl_encode(to_zero_none(array, units).ravel())
        return Encoded(CONFIG_HEADER + struct.pack("<II", w, h) + words)

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        check_config_header(payload, self.name)
        if len(payload) < _PREFIX:
            raise DecodeError(f"rvl payload is {len(payload)} bytes, shorter than its {_PREFIX}-byte prefix")
        cols, rows = struct.unpack_from("<II", payload, len(CONFIG_HEADER))
        if (cols, rows) != (header.width, header.height):
            raise DecodeError(f"rvl says {cols}×{rows}, the container {header.width}×{header.height}")
        image = rvl_decode(payload[_PREFIX:], cols * rows).reshape(rows, cols)
        top = MAX_VALUE[header.units] + (header.units == "disparity")
        if int(image.max()) > top:
            raise DecodeError(f"rvl: value {int(image.max())} is out of range for {header.units}")
        return from_zero_none(image, header.units)

    def max_payload(self, width: int, height: int) -> int:
        # worst case: alternating single zeros and non-zeros, 2 header nibbles + 6 per delta
        return _PREFIX + 4 * ((8 * width * height + 16) // 8 + 1)
