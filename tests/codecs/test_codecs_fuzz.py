"""Fuzzing the decoder: 10 000+ mutated, truncated and extended frames per codec → only DecodeError.

Most cases keep the container consistent — section lengths fixed up and the CRC32 recomputed after
the mutation — so they reach the codec's own parser and the inner PNG / JPEG / zstd / RVL decoders;
the rest mutate the header itself. Small frames and a fixed seed keep this fast and repeatable.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
import zstandard
from codecframes import synthetic

import depth_codecs as dc
from depth_codecs.container import CODEC_IDS, HEADER, HEADER_LEN

CASES_PER_CODEC = 10_000
FRAMES = {  # (array, units) per codec: small, with holes, in the units the codec takes
    "raw": [(synthetic("mm", 6, 8, 1), "mm"), (synthetic("disparity", 5, 7, 2), "disparity"),
            (synthetic("m", 4, 6, 3), None)],
    "png16": [(synthetic("mm", 9, 12, 4), "mm"), (synthetic("disparity", 7, 10, 5), "disparity")],
    "rvl": [(synthetic("mm", 9, 12, 6), "mm"), (synthetic("disparity", 8, 11, 7), "disparity"),
            (synthetic("ir10", 6, 9, 8), "ir10")],
    "kdz": [(synthetic("mm", 9, 12, 9), "mm"), (synthetic("disparity", 8, 11, 10), "disparity"),
            (synthetic("ir10", 6, 9, 11), "ir10")],
    "zsplit": [(synthetic("mm", 9, 12, 14), "mm"), (synthetic("disparity", 8, 11, 15), "disparity"),
               (synthetic("ir10", 6, 9, 16), "ir10")],
    "png8": [(synthetic("m", 9, 12, 12), None)],
    "jpeg8": [(synthetic("m", 16, 16, 13), None)],
}
PNG_IDS = {CODEC_IDS["png16"], CODEC_IDS["png8"]}
LENGTHS = struct.Struct("<II")  # mask length, payload length at header bytes 60..67


def _fix(head: bytearray, body: bytes, mask_len: int) -> bytes:
    """Lengths and CRC32 made consistent with ``body`` (mask + payload)."""
    LENGTHS.pack_into(head, 60, mask_len, len(body) - mask_len)
    struct.pack_into("<I", head, HEADER_LEN - 4, zlib.crc32(body))
    return bytes(head) + body


def _fix_png_crcs(body: bytearray, start: int) -> None:
    """Recompute every PNG chunk CRC that can still be found, so libpng itself parses the damage."""
    pos = start + 8
    while pos + 12 <= len(body):
        (length,) = struct.unpack_from(">I", body, pos)
        if pos + 12 + length > len(body):
            return
        struct.pack_into(">I", body, pos + 8 + length, zlib.crc32(bytes(body[pos + 4 : pos + 8 + length])))
        pos += 12 + length


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, bool]:
    """A mutated frame and whether its container is still self-consistent (lengths and CRC)."""
    head = bytearray(data[:HEADER_LEN])
    codec_id, mask_len = HEADER.unpack_from(data)[3], HEADER.unpack_from(data)[14]
    body = bytearray(data[HEADER_LEN:])
    kind = rng.integers(10)
    if codec_id == CODEC_IDS["kdz"] and kind < 3:  # damage kdz's planes inside a valid zstd frame
        plain = bytearray(zstandard.ZstdDecompressor().decompress(bytes(body[12:])))
        for _ in range(int(rng.integers(1, 4))):
            if plain:
                plain[int(rng.integers(len(plain)))] = int(rng.integers(256))
        if rng.random() < 0.2:
            plain = plain[: int(rng.integers(len(plain) + 1))]
        return _fix(head, bytes(body[:12]) + zstandard.ZstdCompressor().compress(bytes(plain)), mask_len), True
    if kind < 5:  # flip or overwrite a few bytes of the mask or payload
        for _ in range(int(rng.integers(1, 5))):
            if body:
                i = int(rng.integers(len(body)))
                body[i] = int(rng.integers(256)) if rng.random() < 0.5 else body[i] ^ (1 << int(rng.integers(8)))
        if codec_id in PNG_IDS and rng.random() < 0.7:
            _fix_png_crcs(body, mask_len + (12 if codec_id == CODEC_IDS["png16"] else 0))
        return _fix(head, bytes(body), mask_len), True
    if kind < 7:  # truncate or extend the payload
        if rng.random() < 0.6 and len(body) > mask_len:
            cut = int(rng.integers(mask_len, len(body)))
            body = body[:cut]
        else:
            body += rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
        return _fix(head, bytes(body), mask_len), True
    if kind < 8:  # splice: drop or duplicate a slice of the payload
        i, j = sorted(int(x) for x in rng.integers(mask_len, len(body) + 1, 2))
        body = body[:i] + body[j:] if rng.random() < 0.5 else body[:j] + body[i:j] + body[j:]
        return _fix(head, bytes(body), mask_len), True
    if kind < 9:  # a header field (not the fixed bytes), CRC recomputed
        i = int(rng.integers(8, HEADER_LEN - 12))
        head[i] = int(rng.integers(256))
        struct.pack_into("<I", head, HEADER_LEN - 4, zlib.crc32(body))
        return bytes(head) + bytes(body), False
    out = bytearray(data)  # raw damage anywhere, CRC left alone
    out[int(rng.integers(len(out)))] ^= 1 << int(rng.integers(8))
    cut = int(rng.integers(len(out) + 1)) if rng.random() < 0.3 else len(out)
    return bytes(out[:cut]), False


@pytest.mark.parametrize("codec", sorted(FRAMES))
def test_fuzz_only_decode_error(codec: str) -> None:
    rng = np.random.default_rng(zlib.crc32(codec.encode()))
    frames = [(dc.encode(a, codec, units=u), a) for a, u in FRAMES[codec]]
    consistent = decoded = 0
    for k in range(CASES_PER_CODEC):
        original, array = frames[k % len(frames)]
        data, ok = mutate(original, rng)
        consistent += ok
        try:
            out = dc.decode(data)
        except dc.DecodeError:
            continue
        decoded += 1  # a mutation can leave a valid frame (e.g. raw pixels): then it must be well formed
        assert out.array.ndim == 2 and out.array.dtype in (np.uint16, np.float32)
        assert out.codec == codec
    assert consistent >= 0.7 * CASES_PER_CODEC  # most cases reach the codec's own checks
    assert decoded < CASES_PER_CODEC


def test_truncation_at_every_length() -> None:
    """Every prefix of every codec's frame is refused (with the lengths and CRC left as they are)."""
    for codec, frames in FRAMES.items():
        data = dc.encode(frames[0][0], codec, units=frames[0][1])
        for cut in range(len(data)):
            with pytest.raises(dc.DecodeError):
                dc.decode(data[:cut])
