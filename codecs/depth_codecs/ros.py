"""ROS ``compressed_depth_image_transport`` compatibility of the ``png16`` and ``rvl`` payloads.

ROS's ``CompressedImage.data`` for compressedDepth is a 12-byte ``ConfigHeader`` (int32 format,
float depthParam[2], little-endian) followed by a PNG file, or by u32 cols, u32 rows and the RVL
words. Our ``png16`` and ``rvl`` payloads are exactly those bytes (format 0, depthParam 0, 0 —
ROS leaves them uninitialised for 16UC1 and ignores them), so :func:`compressed_depth` turns a
frame into a message body with no re-encoding. The promise holds for ``"mm"``: ROS reads other
units' payloads too but would take the numbers for millimetres.
"""

from __future__ import annotations

import struct

from .container import parse
from .errors import DecodeError

__all__ = ["CONFIG_HEADER", "check_config_header", "compressed_depth"]

CONFIG_HEADER = struct.pack("<iff", 0, 0.0, 0.0)  # compressionFormat INV_DEPTH = 0


def check_config_header(payload: memoryview, codec: str) -> None:
    if len(payload) < len(CONFIG_HEADER):
        raise DecodeError(f"{codec} payload is {len(payload)} bytes, shorter than the ROS ConfigHeader")
    if bytes(payload[: len(CONFIG_HEADER)]) != CONFIG_HEADER:
        raise DecodeError(f"{codec} payload does not start with the ROS ConfigHeader (0, 0.0, 0.0)")


def compressed_depth(data: bytes) -> tuple[str, bytes]:
    """A ``png16`` or ``rvl`` frame in mm → (``CompressedImage.format``, ``CompressedImage.data``).

    Raises:
        DecodeError: the frame is invalid, or not png16/rvl in mm.
    """
    header, _, payload = parse(data)
    if header.codec not in ("png16", "rvl") or header.units != "mm":
        raise DecodeError(f"only png16 and rvl frames in mm map onto compressedDepth, got "
                          f"{header.codec} in {header.units}")
    return f"16UC1; compressedDepth {'png' if header.codec == 'png16' else 'rvl'}", bytes(payload)
