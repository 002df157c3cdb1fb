"""The self-describing frame container: a 72-byte header, then the mask (if any), then the payload.

Byte layout (all little-endian; ``docs/wire-format.md`` has the full table)::

    0   4s  magic "KDC1"           fixed
    4   u16 version (1)            fixed
    6   u16 header length H (72)   fixed
    8   u8  codec id               10  u16 flags (bit 0 seq, bit 1 timestamp, bit 2 host_time_ns present)
    9   u8  units id               12  u16 width      14  u16 height
    16  u64 seq                    24  u64 device timestamp        32  i64 capture host time, ns
    40  f64 remap lo (m)           48  f64 remap hi (m)            56  u32 clipped pixels
    60  u32 mask length            64  u32 payload length
    68  u32 CRC32 of bytes H..end  (fixed: the header's last 4 bytes)

:func:`parse` checks every one of these before any codec looks at the mask or payload.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from .errors import DecodeError
from .units import MAX_SIDE, UNIT_IDS

__all__ = ["CODEC_IDS", "HEADER_LEN", "MAGIC", "VERSION", "Header", "pack", "parse"]

MAGIC = b"KDC1"
VERSION = 1
HEADER = struct.Struct("<4sHHBBHHHQQqddIIII")
HEADER_LEN = HEADER.size  # 72

#: codec name → wire id (container byte 8); ids are never reused
CODEC_IDS: dict[str, int] = {"raw": 1, "png16": 2, "rvl": 3, "png8": 4, "jpeg8": 5, "kdz": 6, "zsplit": 7}
_CODEC_NAMES = {v: k for k, v in CODEC_IDS.items()}
_UNIT_NAMES = {v: k for k, v in UNIT_IDS.items()}

FLAG_SEQ, FLAG_TIMESTAMP, FLAG_HOST_TIME = 1, 2, 4
_KNOWN_FLAGS = FLAG_SEQ | FLAG_TIMESTAMP | FLAG_HOST_TIME
FLOAT32_MAX = 3.4028234663852886e38
MAX_SECTION = 1 << 30  # no mask or payload this large is a frame of ≤ 4096×4096 pixels


@dataclass(frozen=True, slots=True)
class Header:
    """The container header's fields, as names (codec, units) and Python numbers."""

    codec: str
    units: str
    width: int
    height: int
    seq: int | None = None
    timestamp: int | None = None
    host_time_ns: int | None = None
    lo: float = 0.0
    hi: float = 0.0
    clipped: int = 0


def pack(header: Header, mask: bytes, payload: bytes) -> bytes:
    """The whole frame: header (with lengths and CRC32 filled in), mask, payload."""
    flags = ((header.seq is not None) * FLAG_SEQ | (header.timestamp is not None) * FLAG_TIMESTAMP
             | (header.host_time_ns is not None) * FLAG_HOST_TIME)
    crc = zlib.crc32(payload, zlib.crc32(mask))
    head = HEADER.pack(
        MAGIC, VERSION, HEADER_LEN, CODEC_IDS[header.codec], UNIT_IDS[header.units], flags,
        header.width, header.height, header.seq or 0, header.timestamp or 0, header.host_time_ns or 0,
        header.lo, header.hi, header.clipped, len(mask), len(payload), crc,
    )
    return b"".join((head, mask, payload))


def parse(data: bytes | bytearray | memoryview) -> tuple[Header, memoryview, memoryview]:
    """Validate the header against the bytes and return it with views of the mask and payload.

    Checks, in order: type, length, magic, version, header length, codec and units ids, flags and
    the fields they leave unset, width and height (1..4096), remap fields, section lengths against
    the data's length, and the CRC32. Codec-specific checks (units accepted, payload caps, inner
    headers) follow in the codec.

    Raises:
        DecodeError: naming the first field that is wrong.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"expected bytes, got {type(data).__name__}")
    view = memoryview(data).cast("B") if isinstance(data, memoryview) else memoryview(data)
    if len(view) < 8:
        raise DecodeError(f"frame is {len(view)} bytes: shorter than the 8 fixed bytes")
    if bytes(view[:4]) != MAGIC:
        raise DecodeError(f"bad magic {bytes(view[:4])!r}, expected {MAGIC!r}")
    version, hlen = struct.unpack_from("<HH", view, 4)
    if version != VERSION:
        raise DecodeError(f"unsupported container version {version} (this decoder reads {VERSION})")
    if hlen != HEADER_LEN:
        raise DecodeError(f"header length {hlen}, expected {HEADER_LEN} for version {VERSION}")
    if len(view) < HEADER_LEN:
        raise DecodeError(f"frame is {len(view)} bytes: truncated inside the {HEADER_LEN}-byte header")
    (_, _, _, codec_id, units_id, flags, width, height, seq, timestamp, host_time, lo, hi, clipped,
     mask_len, payload_len, crc) = HEADER.unpack_from(view, 0)
    codec = _CODEC_NAMES.get(codec_id)
    if codec is None:
        raise DecodeError(f"unknown codec id {codec_id}")
    units = _UNIT_NAMES.get(units_id)
    if units is None:
        raise DecodeError(f"unknown units id {units_id}")
    if flags & ~_KNOWN_FLAGS:
        raise DecodeError(f"unknown flag bits {flags & ~_KNOWN_FLAGS:#06x}")
    for bit, value, name in ((FLAG_SEQ, seq, "seq"), (FLAG_TIMESTAMP, timestamp, "timestamp"),
                             (FLAG_HOST_TIME, host_time, "host_time_ns")):
        if not flags & bit and value != 0:
            raise DecodeError(f"{name} is {value} but its flag says absent")
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise DecodeError(f"declared size {width}×{height} is outside 1..{MAX_SIDE} per side")
    if not (abs(lo) <= FLOAT32_MAX and abs(hi) <= FLOAT32_MAX) or lo > hi:
        raise DecodeError(f"remap range lo={lo!r}, hi={hi!r} is not lo ≤ hi within float32's range")
    if clipped > width * height:
        raise DecodeError(f"clipped count {clipped} exceeds the {width * height} pixels")
    if mask_len > MAX_SECTION or payload_len > MAX_SECTION:
        raise DecodeError(f"mask ({mask_len}) or payload ({payload_len}) length beyond {MAX_SECTION}")
    if HEADER_LEN + mask_len + payload_len != len(view):
        raise DecodeError(f"header + mask {mask_len} + payload {payload_len} = "
                          f"{HEADER_LEN + mask_len + payload_len} bytes, but the frame has {len(view)}")
    if zlib.crc32(view[HEADER_LEN:]) != crc:
        raise DecodeError("CRC32 mismatch: the mask or payload is corrupt")
    header = Header(codec, units, width, height,
                    seq if flags & FLAG_SEQ else None,
                    timestamp if flags & FLAG_TIMESTAMP else None,
                    host_time if flags & FLAG_HOST_TIME else None,
                    lo, hi, clipped)
    mask_end = HEADER_LEN + mask_len
    return header, view[HEADER_LEN:mask_end], view[mask_end:]
