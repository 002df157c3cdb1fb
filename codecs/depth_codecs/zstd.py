"""zstd with the decoder's guard rails: the frame's declared content size must be the size the
container implies, exactly one frame, no trailing bytes, and a bounded window."""

from __future__ import annotations

import threading

import numpy as np
import zstandard

from .errors import DecodeError

__all__ = ["compress", "decompress_exact"]

_MAX_WINDOW = 1 << 25  # 32 MiB: more than a 4096×4096×2 frame needs
_local = threading.local()  # zstandard's (de)compressor objects must not be shared between threads


def _compressor(level: int) -> zstandard.ZstdCompressor:
    cache = _local.__dict__.setdefault("compressors", {})
    compressor = cache.get(level)
    if compressor is None:
        compressor = cache[level] = zstandard.ZstdCompressor(level=level, write_content_size=True)
    return compressor


def _decompressor() -> zstandard.ZstdDecompressor:
    dctx = getattr(_local, "decompressor", None)
    if dctx is None:
        dctx = _local.decompressor = zstandard.ZstdDecompressor(max_window_size=_MAX_WINDOW)
    return dctx


def compress(data: bytes | np.ndarray, level: int) -> bytes:
    """One zstd frame that records its content size (the decoder checks it before decompressing)."""
    return _compressor(level).compress(data)


def decompress_exact(data: bytes | memoryview, size: int, what: str) -> bytes:
    """Decompress a single zstd frame that must hold exactly ``size`` bytes.

    Raises:
        DecodeError: the frame header is unreadable, declares another size (checked before any
            output is allocated), or the data is corrupt or followed by extra bytes.
    """
    try:
        declared = zstandard.frame_content_size(data)
    except zstandard.ZstdError as err:
        raise DecodeError(f"{what}: not a zstd frame ({err})") from err
    if declared != size:
        shown = "no size" if declared < 0 else f"{declared} bytes"
        raise DecodeError(f"{what}: zstd frame declares {shown}, expected {size} bytes")
    try:
        out = _decompressor().decompress(data, max_output_size=size, allow_extra_data=False)
    except zstandard.ZstdError as err:
        raise DecodeError(f"{what}: corrupt zstd data ({err})") from err
    if len(out) != size:
        raise DecodeError(f"{what}: zstd data gave {len(out)} bytes, expected {size}")
    return out
