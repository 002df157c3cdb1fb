"""The codec layer's exception tree.

Every error :mod:`depth_codecs` raises on purpose is a :class:`CodecError`, which is also a
:class:`ValueError`, so ``except ValueError`` catches bad input as well::

    CodecError (ValueError)
    ├── EncodeError                           encode() refused the array, its units, a parameter or meta
    ├── DecodeError                           decode() refused the bytes; the message names the field
    └── FrameFileError                        a real-frame file (PNG, TIFF, PCD, PGM) is not readable as depth

Foreign errors (zstd) are chained with ``raise … from``; OpenCV reports failure by returning None.
"""

from __future__ import annotations

__all__ = ["CodecError", "DecodeError", "EncodeError", "FrameFileError"]


class CodecError(ValueError):
    """Base of every error raised by :mod:`depth_codecs`."""


class EncodeError(CodecError):
    """The array, its units, a codec parameter or a meta field is not what the codec accepts."""


class DecodeError(CodecError):
    """The encoded frame is malformed, truncated, oversized or inconsistent (sizes are checked before
    anything is allocated for them)."""


class FrameFileError(CodecError):
    """A depth file on disk is not in the format its reader expects."""
