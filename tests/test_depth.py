"""Raw → mm from the zero-plane parameters, intrinsics, points, and the reply parsers' checks."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from kinect_driver.depth import (
    DEFAULT_CALIBRATION,
    Calibration,
    depth_to_points,
    parse_const_shift,
    parse_fixed_params,
    parse_padding,
    parse_registration,
    raw_to_mm,
)
from kinect_driver.errors import ProtocolError

from .golden import RAW_TO_MM


@pytest.mark.parametrize(("raw", "mm"), RAW_TO_MM)
def test_table_matches_the_reference_illustration(raw, mm):
    cal = Calibration(dcmos_emitter_dist=7.5, reference_distance=120, reference_pixel_size=0.1052, const_shift=200)
    assert abs(int(cal.raw_to_mm_table[raw]) - mm) <= 1


def test_table_is_monotonic_where_valid_and_zero_beyond():
    table = DEFAULT_CALIBRATION.raw_to_mm_table
    valid = table > 0
    assert table[2047] == 0
    assert np.all(np.diff(table[valid].astype(int)) >= 0)  # below ~1 m one raw step is under 1 mm
    assert table[valid][-1] > 9000 and table[valid][0] < 400
    assert table.max() <= 10_000
    first_invalid = np.flatnonzero(~valid[400:])[0] + 400
    assert not valid[first_invalid:].any()  # past the pole nothing is valid


def test_raw_to_mm_takes_uint16_only():
    assert raw_to_mm(np.array([[2047, 800]], dtype=np.uint16)).tolist() == [[0, DEFAULT_CALIBRATION.raw_to_mm_table[800]]]
    with pytest.raises(TypeError):
        raw_to_mm(np.array([800], dtype=np.int64))


def test_points_follow_the_pinhole_model():
    k = DEFAULT_CALIBRATION.intrinsics
    assert k.fx == pytest.approx(120 / (2 * 0.1052))
    depth = np.zeros((480, 640), dtype=np.uint16)
    depth[240, 320] = 2000
    depth[100, 600] = 1000
    pts = depth_to_points(depth)
    assert pts[240, 320].tolist() == [0.0, 0.0, 2.0]
    assert pts[100, 600, 0] == pytest.approx((600 - 320) / k.fx * 1.0)
    assert pts[100, 600, 1] == pytest.approx((100 - 240) / k.fy * 1.0)
    assert np.isnan(pts[0, 0]).all()
    with pytest.raises(ValueError):
        depth_to_points(depth[:10])


def test_calibration_is_json_and_round_trips():
    cal = Calibration(const_shift=210, registration={"ax": 5}, source="device")
    text = json.dumps(cal.to_dict())
    back = Calibration.from_dict(json.loads(text))
    assert back == cal
    with pytest.raises(ValueError, match="unknown calibration keys"):
        Calibration.from_dict({**cal.to_dict(), "typo": 1})


def _fixed(size: int, floats=(7.5, 2.3, 120.0, 0.1052)) -> bytes:
    payload = bytearray(size)
    struct.pack_into("<4f", payload, 94, *floats)
    return bytes(payload)


def test_reply_parsers_check_sizes_and_values():
    assert parse_fixed_params(_fixed(322), 322)["reference_distance"] == 120.0
    with pytest.raises(ProtocolError, match="expected 334"):
        parse_fixed_params(_fixed(322), 334)
    with pytest.raises(ProtocolError, match="implausible"):
        parse_fixed_params(_fixed(322, (7.5, 2.3, float("nan"), 0.1)), 322)
    assert parse_padding(b"\x00\x00" + struct.pack("<3H", 1, 2, 3)) == (1, 2, 3)
    assert parse_const_shift(b"\x00\x00\xc8\x00") == 200
    reg = parse_registration(b"\x00\x00" + struct.pack("<29i", *range(29)))
    assert reg["dx_center"] == 0 and reg["dydydy_start"] == 28
    with pytest.raises(ProtocolError):
        parse_registration(b"\x00" * 10)
