"""``kdz``: this project's fast lossless depth codec — value ranks, left deltas, 2-bit codes, zstd.

Kinect v1 depth comes from an 11-bit disparity, so a frame holds few distinct values (about
110–410 in the real frames of ``shared/data/real``) spaced unevenly in mm. kdz

1. splits off the validity mask (disparity 2047, mm 0; IR has no holes);
2. for mm, replaces every valid value by its rank among the frame's distinct values (the sorted
   values are sent, delta-coded) — this makes a millimetre frame as smooth as its disparity;
3. predicts each valid pixel's value (rank) from the previous valid pixel in raster order (RVL's predictor)
   and zigzags the difference (mod 2¹⁶);
4. writes each residual as a 2-bit code — 0, −1, +1, or "escape" — four to a byte, with the escaped
   residuals as u16 after them: most residuals are 0 or ±1, and packing four per byte lets zstd's
   entropy stage go below one bit per pixel, which a byte per residual cannot;
5. compresses mask, values, codes and escapes as one zstd frame (level 1 by default).

Every step is a numpy array operation in both directions. Chosen by measurement over the 39 real
frames as mm and as disparity (``docs/codecs.md``): predicting from the pixel above (holes filled
from above) was 9 % smaller but a third slower; one byte or one nibble per residual instead of 2-bit
codes was 30–34 % larger; RVL's nibbles + zstd was as large as PNG on mm frames and 15 % larger on
disparity; zlib instead of zstd was 6 % larger and six times slower to compress. Ranking the values
is done for mm only: on disparity it saved 3 % at twice the encode time.

Payload: u32 valid pixels, u32 distinct values, u32 escapes, then the zstd frame.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .base import Codec, Encoded, check_int
from .container import Header
from .errors import DecodeError
from .mask import packed_size, unpack_rows
from .units import DISPARITY_NONE, IR10_MAX, valid_mask
from .zstd import compress, decompress_exact

__all__ = ["Kdz"]

_COUNTS = struct.Struct("<III")
_ESCAPE = 3
_GATHER = (1 << 30) | (1 << 20) | (1 << 10) | 1
_b = np.arange(256, dtype=np.uint32)
#: byte → its four 2-bit codes as the bytes of a little-endian u32 (top bits first)
_SPREAD = ((_b >> 6) | (((_b >> 4) & 3) << 8) | (((_b >> 2) & 3) << 16) | ((_b & 3) << 24)).astype("<u4")
del _b
_RANKED = frozenset({"mm"})  # disparity and IR are dense codes already: ranks saved 3 % for 2× the time
_NONE = {"disparity": DISPARITY_NONE, "mm": 0}
_VALID_RANGE = {"disparity": (0, DISPARITY_NONE - 1), "mm": (1, 65535), "ir10": (0, IR10_MAX)}


@dataclass(frozen=True, slots=True)
class KdzParams:
    """``level``: zstd level 1..19 (default 1; on the real frames level 3 was 0.1 % smaller and 60 %
    slower to compress)."""

    level: int = 1

    def __post_init__(self) -> None:
        check_int("level", self.level, 1, 19)


def _zigzag(residual: np.ndarray) -> np.ndarray:
    """In place: int16 residual (as uint16) → zigzag (0, −1, 1, −2, … ↦ 0, 1, 2, 3, …)."""
    s = residual.view(np.int16)
    sign = s >> 15
    np.left_shift(s, 1, out=s)
    np.bitwise_xor(s, sign, out=s)
    return residual


def _unzigzag(z: np.ndarray) -> np.ndarray:
    """In place: the inverse of :func:`_zigzag`."""
    sign = (z & 1).view(np.int16)
    np.negative(sign, out=sign)
    np.right_shift(z, 1, out=z)
    np.bitwise_xor(z, sign.view(np.uint16), out=z)
    return z


class Kdz(Codec):
    """Fast lossless: see the module docstring."""

    name = "kdz"
    units = frozenset({"disparity", "mm", "ir10"})
    lossless = True
    Params = KdzParams

    def _encode(self, array: np.ndarray, units: str, params: KdzParams) -> Encoded:
        valid = valid_mask(array, units)
        values = array[valid]
        distinct = np.zeros(0, "<u2")
        if units in _RANKED and values.size:
            lo, hi = int(values.min()), int(values.max())
            present = np.zeros(hi + 1, dtype=np.uint8)
            present[values] = 1
            rank_of = np.zeros(hi + 1, dtype=np.uint16)
            np.cumsum(present[lo:], dtype=np.uint16, out=rank_of[lo:])
            rank_of -= 1
            distinct = (np.flatnonzero(present[lo:]) + lo).astype("<u2")
            values = rank_of.take(values)
        residual = np.empty_like(values)
        residual[:1] = values[:1]
        np.subtract(values[1:], values[:-1], out=residual[1:])  # wraps mod 2^16; the decoder's cumsum too
        z = _zigzag(residual)
        codes = np.minimum(z, _ESCAPE).astype(np.uint8)
        escapes = z[codes == _ESCAPE].astype("<u2")
        codes = np.concatenate((codes, np.zeros(-codes.size % 4, np.uint8)))
        # four 2-bit codes per byte, first in the top bits: one multiply gathers the four bytes of a
        # little-endian u32 into its top byte (the partial products never overlap, so no carries)
        packed = ((codes.view("<u4") * np.uint32(_GATHER)) >> np.uint32(24)).astype(np.uint8)
        deltas = np.diff(distinct, prepend=np.uint16(0)).astype("<u2")
        body = b"".join((np.packbits(valid, axis=1), deltas, packed, escapes))
        counts = _COUNTS.pack(values.size, distinct.size, escapes.size)
        return Encoded(counts + compress(body, params.level))

    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        w, h, units = header.width, header.height, header.units
        if len(payload) < _COUNTS.size:
            raise DecodeError(f"kdz payload is {len(payload)} bytes, shorter than its {_COUNTS.size}-byte counts")
        n_valid, n_distinct, n_escapes = _COUNTS.unpack_from(payload)
        ranked = units in _RANKED
        if n_valid > w * h or n_escapes > n_valid or n_distinct > min(n_valid, 65535) \
                or (ranked and (n_distinct == 0) != (n_valid == 0)) or (not ranked and n_distinct):
            raise DecodeError(f"kdz counts (valid {n_valid}, distinct {n_distinct}, escapes {n_escapes}) "
                              f"are inconsistent for {w}×{h} {units}")
        mask_bytes, n_codes = packed_size(w, h), (n_valid + 3) // 4
        size = mask_bytes + 2 * n_distinct + n_codes + 2 * n_escapes
        body = decompress_exact(payload[_COUNTS.size :], size, "kdz")
        octets = np.frombuffer(body, np.uint8)
        valid = unpack_rows(octets[:mask_bytes], w, h, "kdz mask")
        if int(np.count_nonzero(valid)) != n_valid:
            raise DecodeError(f"kdz mask has {np.count_nonzero(valid)} valid pixels, the counts say {n_valid}")
        lo, hi = _VALID_RANGE[units]
        offset = mask_bytes + 2 * n_distinct
        codes = _SPREAD.take(octets[offset : offset + n_codes]).view(np.uint8)
        if np.any(codes[n_valid:]):
            raise DecodeError("kdz: padding codes after the last pixel are not 0")
        z = codes[:n_valid].astype(np.uint16)
        escaped = z == _ESCAPE
        if int(np.count_nonzero(escaped)) != n_escapes:
            raise DecodeError(f"kdz has {np.count_nonzero(escaped)} escape codes, the counts say {n_escapes}")
        escapes = np.frombuffer(body, "<u2", n_escapes, offset + n_codes)
        if n_escapes and int(escapes.min()) < _ESCAPE:
            raise DecodeError("kdz: an escaped residual is below 3")
        z[escaped] = escapes
        values = np.cumsum(_unzigzag(z), dtype=np.uint16)
        if ranked:
            deltas = np.frombuffer(body, "<u2", n_distinct, mask_bytes)
            distinct = np.cumsum(deltas, dtype=np.int64)
            if n_distinct and (int(deltas[0]) < lo or int(deltas[1:].min(initial=1)) == 0 or int(distinct[-1]) > hi):
                raise DecodeError(f"kdz values are not increasing within {lo}..{hi} ({units})")
            if n_valid and int(values.max()) >= n_distinct:
                raise DecodeError(f"kdz: a rank reaches {int(values.max())}, past the {n_distinct} values")
            values = distinct.astype(np.uint16).take(values)
        elif n_valid and (int(values.min()) < lo or int(values.max()) > hi):
            raise DecodeError(f"kdz: a value is outside {lo}..{hi} ({units})")
        image = np.full((h, w), _NONE.get(units, 0), dtype=np.uint16)
        image[valid] = values
        return image

    def max_payload(self, width: int, height: int) -> int:
        size = packed_size(width, height) + 2 * 65535 + (width * height + 3) // 4 + 2 * width * height
        return _COUNTS.size + size + (size >> 8) + 512  # zstd's compress bound plus its frame header
