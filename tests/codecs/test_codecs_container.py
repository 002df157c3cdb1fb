"""The container's fixed bytes and every refusal of the hardened decoder, field by field."""

from __future__ import annotations

import struct
import tracemalloc
import zlib

import cv2
import numpy as np
import pytest
import zstandard
from codecframes import synthetic

import depth_codecs as dc
from depth_codecs.container import HEADER, HEADER_LEN
from depth_codecs.ros import CONFIG_HEADER, compressed_depth

FIELDS = ("magic", "version", "hlen", "codec", "units", "flags", "width", "height", "seq", "timestamp",
          "host_time", "lo", "hi", "clipped", "mask_len", "payload_len", "crc")


def frame(codec: str = "kdz", units: str = "mm", h: int = 12, w: int = 16, **kw) -> bytes:
    array = synthetic("m" if codec in ("png8", "jpeg8") else units, h, w, seed=7)
    return dc.encode(array, codec, units=None if array.dtype.kind == "f" else units, **kw)


def fields(data: bytes) -> dict:
    return dict(zip(FIELDS, HEADER.unpack_from(data, 0)))


def rebuild(data: bytes, *, crc: bool = True, body: bytes | None = None, **changes) -> bytes:
    """The frame with header fields changed (and the body replaced), CRC32 recomputed by default."""
    f = fields(data)
    rest = data[HEADER_LEN:] if body is None else body
    f.update(changes)
    if body is not None and "payload_len" not in changes:
        f["payload_len"] = len(body) - f["mask_len"]
    if crc:
        f["crc"] = zlib.crc32(rest)
    return HEADER.pack(*f.values()) + rest


def with_payload(data: bytes, payload: bytes) -> bytes:
    f = fields(data)
    mask = data[HEADER_LEN : HEADER_LEN + f["mask_len"]]
    return rebuild(data, body=mask + payload)


def payload_of(data: bytes) -> bytes:
    return data[HEADER_LEN + fields(data)["mask_len"] :]


def test_fixed_bytes() -> None:
    data = frame(meta={"seq": 9})
    assert data[:4] == b"KDC1"
    assert struct.unpack_from("<HH", data, 4) == (1, HEADER_LEN) and HEADER_LEN == 72
    assert struct.unpack_from("<I", data, HEADER_LEN - 4)[0] == zlib.crc32(data[HEADER_LEN:])
    f = fields(data)
    assert (f["width"], f["height"], f["seq"], f["flags"]) == (16, 12, 9, 1)
    assert f["mask_len"] == 0 and f["payload_len"] == len(data) - HEADER_LEN


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda d: d[:5], "shorter than the 8 fixed bytes"),
    (lambda d: b"KDC2" + d[4:], "bad magic"),
    (lambda d: rebuild(d, version=2), "unsupported container version 2"),
    (lambda d: rebuild(d, hlen=80), "header length 80"),
    (lambda d: d[:40], "truncated inside the 72-byte header"),
    (lambda d: rebuild(d, codec=99), "unknown codec id 99"),
    (lambda d: rebuild(d, units=0), "unknown units id 0"),
    (lambda d: rebuild(d, flags=8), "unknown flag bits"),
    (lambda d: rebuild(d, seq=5), "seq is 5 but its flag says absent"),
    (lambda d: rebuild(d, width=0), "outside 1..4096"),
    (lambda d: rebuild(d, width=4097, height=4097), "declared size 4097×4097"),
    (lambda d: rebuild(d, lo=float("nan")), "remap range"),
    (lambda d: rebuild(d, lo=2.0, hi=1.0), "remap range"),
    (lambda d: rebuild(d, clipped=10**6), "clipped count"),
    (lambda d: rebuild(d, payload_len=2**31), "beyond"),
    (lambda d: rebuild(d, payload_len=fields(d)["payload_len"] + 1), "but the frame has"),
    (lambda d: d + b"\0", "but the frame has"),
    (lambda d: rebuild(d, crc=False, body=d[HEADER_LEN:-1] + bytes([d[-1] ^ 1])), "CRC32 mismatch"),
    (lambda d: rebuild(d, lo=0.5, hi=1.0), "has no remap"),
    (lambda d: rebuild(d, units=3), "does not carry units 'm'"),
    (lambda d: rebuild(d, mask_len=1, body=b"\0" + d[HEADER_LEN:]), "has no mask"),
])
def test_container_refusals(mutate, message: str) -> None:
    with pytest.raises(dc.DecodeError, match=message):
        dc.decode(mutate(frame()))


def test_not_bytes() -> None:
    with pytest.raises(dc.DecodeError, match="expected bytes"):
        dc.decode("KDC1")  # type: ignore[arg-type]


def test_memoryview_and_bytearray_inputs() -> None:
    data = frame()
    for buf in (bytearray(data), memoryview(data), memoryview(bytearray(data))):
        np.testing.assert_array_equal(dc.decode(buf).array, dc.decode(data).array)


def test_remap_codec_with_units_mm_in_header_refused() -> None:
    with pytest.raises(dc.DecodeError, match="does not carry units 'mm'"):
        dc.decode(rebuild(frame("png8"), units=2))


def test_jpeg8_needs_its_mask() -> None:
    data = frame("jpeg8")
    f = fields(data)
    with pytest.raises(dc.DecodeError, match="needs mask"):
        dc.decode(rebuild(data, mask_len=0, body=payload_of(data)))
    assert f["mask_len"] > 0


def test_payload_over_the_codec_cap_refused() -> None:
    data = frame("raw")
    with pytest.raises(dc.DecodeError, match="raw payload is"):
        dc.decode(with_payload(data, payload_of(data) + b"\0\0"))
    with pytest.raises(dc.DecodeError, match="over the"):
        dc.decode(with_payload(frame("png16"), bytes(100_000)))


# --- inner headers, checked against the container before anything allocates -------------------------
def png_with_ihdr(width: int, height: int, depth: int = 16) -> bytes:
    png = cv2.imencode(".png", np.zeros((12, 16), np.uint16 if depth == 16 else np.uint8))[1].tobytes()
    body = struct.pack(">IIBBBBB", width, height, depth, 0, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + body + struct.pack(">I", zlib.crc32(b"IHDR" + body))
    return png[:8] + chunk + png[8 + 25 :]


def test_png_ihdr_must_match_the_container() -> None:
    data = frame("png16")
    with pytest.raises(dc.DecodeError, match="PNG IHDR says 100000×100000, the container 16×12"):
        dc.decode(with_payload(data, CONFIG_HEADER + png_with_ihdr(100_000, 100_000)))
    with pytest.raises(dc.DecodeError, match="expected 16-bit grayscale"):
        dc.decode(with_payload(data, CONFIG_HEADER + png_with_ihdr(16, 12, depth=8)))
    np.testing.assert_array_equal(  # the same surgery with the right IHDR decodes
        dc.decode(with_payload(data, CONFIG_HEADER + png_with_ihdr(16, 12))).array, np.zeros((12, 16)))


@pytest.mark.parametrize(("edit", "message"), [
    (lambda p: p[:8] + p[33:], "does not start with a 13-byte IHDR"),
    (lambda p: p[:-12], "no IEND"),
    (lambda p: p[:-12] + struct.pack(">I", 0) + b"tEXt" + struct.pack(">I", zlib.crc32(b"tEXt")) + p[-12:],
     "unexpected PNG chunk"),
    (lambda p: p[:40] + bytes([p[40] ^ 0xFF]) + p[41:], "bad CRC"),
    (lambda p: b"GIF89a" + p[6:], "bad signature"),
    (lambda p: p + b"\0", "PNG"),
])
def test_png_structure_refusals(edit, message: str) -> None:
    data = frame("png16")
    png = payload_of(data)[len(CONFIG_HEADER):]
    with pytest.raises(dc.DecodeError, match=message):
        dc.decode(with_payload(data, CONFIG_HEADER + edit(png)))


def test_ros_config_header_checked() -> None:
    data = frame("png16")
    with pytest.raises(dc.DecodeError, match="ROS ConfigHeader"):
        dc.decode(with_payload(data, struct.pack("<iff", 1, 0, 0) + payload_of(data)[12:]))


def test_jpeg_sof_must_match_the_container() -> None:
    data = frame("jpeg8")
    jpeg = payload_of(data)
    sof = jpeg.index(b"\xff\xc0")
    other = jpeg[: sof + 5] + struct.pack(">HH", 4000, 4000) + jpeg[sof + 9 :]  # SOF0 height, width
    with pytest.raises(dc.DecodeError, match="JPEG SOF0 says 4000×4000, the container 16×12"):
        dc.decode(with_payload(data, other))
    colour = cv2.imencode(".jpg", np.zeros((12, 16, 3), np.uint8))[1].tobytes()
    with pytest.raises(dc.DecodeError, match="one component"):
        dc.decode(with_payload(data, colour))
    progressive = cv2.imencode(".jpg", np.zeros((12, 16), np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes()
    with pytest.raises(dc.DecodeError, match="not baseline"):
        dc.decode(with_payload(data, progressive))
    with pytest.raises(dc.DecodeError, match="EOI"):
        dc.decode(with_payload(data, payload_of(data)[:-2]))
    with pytest.raises(dc.DecodeError, match="no SOI"):
        dc.decode(with_payload(data, b"\0" + payload_of(data)))


def test_zstd_content_size_checked_before_allocation() -> None:
    """A kdz payload whose zstd frame declares 1 TB, and a jpeg8 mask declaring 1 GB, are refused
    from their headers: the decoder allocates nothing near that (measured with tracemalloc)."""
    data = frame("kdz")
    counts = payload_of(data)[:12]
    huge = zstandard.ZstdCompressor(write_content_size=True).compress(b"")
    # forge a frame header that declares 2^40 bytes: single-segment flag, 8-byte content size
    forged = huge[:4] + bytes([0xE0]) + struct.pack("<Q", 2**40) + huge[-3:]
    tracemalloc.start()
    try:
        with pytest.raises(dc.DecodeError, match=r"declares 1099511627776 bytes|not a zstd frame"):
            dc.decode(with_payload(data, counts + forged))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20
    jpeg = frame("jpeg8")
    f = fields(jpeg)
    big_mask = zstandard.ZstdCompressor().compress(bytes(1 << 20))
    body = big_mask + jpeg[HEADER_LEN + f["mask_len"] :]
    with pytest.raises(dc.DecodeError, match=r"mask: zstd frame declares 1048576 bytes, expected 24"):
        dc.decode(rebuild(jpeg, mask_len=len(big_mask), body=body))


def test_kdz_inconsistent_counts() -> None:
    data = frame("kdz")
    p = payload_of(data)
    for counts, message in (((10**6, 1, 0), "inconsistent"), ((5, 0, 0), "inconsistent"),
                            ((5, 6, 0), "inconsistent"), ((5, 2, 6), "inconsistent")):
        with pytest.raises(dc.DecodeError, match=message):
            dc.decode(with_payload(data, struct.pack("<III", *counts) + p[12:]))
    n_valid, n_distinct, n_esc = struct.unpack_from("<III", p)
    with pytest.raises(dc.DecodeError, match="declares"):
        dc.decode(with_payload(data, struct.pack("<III", n_valid, n_distinct + 1, n_esc) + p[12:]))


def test_rvl_size_mismatch() -> None:
    data = frame("rvl")
    p = payload_of(data)
    with pytest.raises(dc.DecodeError, match="rvl says 17×12"):
        dc.decode(with_payload(data, p[:12] + struct.pack("<II", 17, 12) + p[20:]))
    with pytest.raises(dc.DecodeError, match="rvl"):
        dc.decode(with_payload(data, p[:20] + p[20:-4]))


def test_ros_compressed_depth() -> None:
    mm = synthetic("mm", 12, 16, 8)
    fmt, body = compressed_depth(dc.encode(mm, "png16", units="mm"))
    assert fmt == "16UC1; compressedDepth png"
    # what ROS's decoder does: skip the 12-byte ConfigHeader, imdecode the PNG
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(body[12:], np.uint8), cv2.IMREAD_UNCHANGED), mm)
    fmt, body = compressed_depth(dc.encode(mm, "rvl", units="mm"))
    assert fmt == "16UC1; compressedDepth rvl" and struct.unpack_from("<II", body, 12) == (16, 12)
    with pytest.raises(dc.DecodeError, match="only png16 and rvl frames in mm"):
        compressed_depth(dc.encode(mm, "kdz", units="mm"))
