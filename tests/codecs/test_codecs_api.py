"""The public API: round trips over the frame table, units, meta, parameters and every refusal."""

from __future__ import annotations

import re

import numpy as np
import pytest
from codecframes import INTEGER_UNITS, LOSSLESS, edge_frames, synthetic

import depth_codecs as dc
from depth_codecs.units import from_zero_none, to_zero_none

CASES = [(codec, units, name, frame) for codec in LOSSLESS for units in INTEGER_UNITS
         for name, frame in edge_frames(units)]


def test_codec_names_are_the_fixed_ones() -> None:
    assert dc.codecs() == ["jpeg8", "kdz", "png16", "png8", "raw", "rvl", "zsplit"]
    assert issubclass(dc.DecodeError, dc.CodecError) and issubclass(dc.DecodeError, ValueError)
    assert issubclass(dc.EncodeError, ValueError)


@pytest.mark.parametrize(("codec", "units", "name", "frame"), CASES,
                         ids=[f"{c}-{u}-{n}" for c, u, n, _ in CASES])
def test_lossless_round_trip_bit_exact(codec: str, units: str, name: str, frame: np.ndarray) -> None:
    out = dc.decode(dc.encode(frame, codec, units=units))
    assert out.codec == codec and out.units == units and out.remap is None
    assert out.array.dtype == np.uint16 and out.array.shape == frame.shape
    np.testing.assert_array_equal(out.array, frame)


@pytest.mark.parametrize("name_frame", edge_frames("m"), ids=lambda nf: nf[0])
def test_raw_metres_bit_exact(name_frame: tuple[str, np.ndarray]) -> None:
    frame = name_frame[1]
    out = dc.decode(dc.encode(frame, "raw"))
    assert out.units == "m" and out.array.dtype == np.float32
    assert out.array.tobytes() == frame.tobytes()


def test_float64_metres_become_float32() -> None:
    frame = synthetic("m", 5, 6, 1).astype(np.float64)
    out = dc.decode(dc.encode(frame, "raw"))
    np.testing.assert_array_equal(out.array, frame.astype(np.float32))


def test_non_contiguous_input() -> None:
    frame = synthetic("mm", 20, 30, 2)[::2, ::3]
    for codec in LOSSLESS:
        np.testing.assert_array_equal(dc.decode(dc.encode(frame, codec, units="mm")).array, frame)


def test_disparity_maps_bijectively_to_zero_none() -> None:
    d = np.arange(2048, dtype=np.uint16).reshape(32, 64)
    z = to_zero_none(d, "disparity")
    assert z[d == 2047].tolist() == [0] and np.array_equal(z[d < 2047], d[d < 2047] + 1)
    assert len(np.unique(z)) == 2048
    np.testing.assert_array_equal(from_zero_none(z, "disparity"), d)
    mm = np.arange(100, dtype=np.uint16).reshape(10, 10)
    assert to_zero_none(mm, "mm") is mm


def test_ir_zero_is_a_value_not_a_hole() -> None:
    ir = np.zeros((4, 5), np.uint16)
    ir[1, 2] = 1023
    for codec in LOSSLESS:
        np.testing.assert_array_equal(dc.decode(dc.encode(ir, codec, units="ir10")).array, ir)


def test_meta_round_trip_and_absence() -> None:
    frame = synthetic("mm", 4, 4, 3)
    meta = {"seq": 2**64 - 1, "timestamp": 123456789012, "host_time_ns": -5}
    out = dc.decode(dc.encode(frame, "kdz", units="mm", meta=meta))
    assert (out.seq, out.timestamp, out.host_time_ns) == (2**64 - 1, 123456789012, -5)
    out = dc.decode(dc.encode(frame, "kdz", units="mm", meta={"seq": 0, "timestamp": None}))
    assert (out.seq, out.timestamp, out.host_time_ns) == (0, None, None)
    out = dc.decode(dc.encode(frame, "kdz", units="mm"))
    assert (out.seq, out.timestamp, out.host_time_ns) == (None, None, None)


def test_remap_codecs_decode_to_metres_with_remap_tuple() -> None:
    mm = synthetic("mm", 30, 40, 4)
    for codec in ("png8", "jpeg8"):
        out = dc.decode(dc.encode(mm, codec, units="mm"))
        assert out.units == "m" and out.array.dtype == np.float32
        lo, hi, clipped = out.remap
        valid = mm > 0
        assert lo == pytest.approx(mm[valid].min() / 1000) and hi == pytest.approx(mm[valid].max() / 1000)
        assert clipped == 0
        assert np.array_equal(np.isnan(out.array), ~valid)


def test_codec_info() -> None:
    info = dc.codec_info("jpeg8")
    assert info["params"]["quality"] == 85 and info["mask"] and not info["lossless"]
    assert dc.codec_info("kdz")["units"] == ["disparity", "ir10", "mm"]


REFUSALS = [
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "zip", units="mm"), "unknown codec 'zip'"),
    (lambda: dc.encode(np.zeros((4, 4), np.int32), "raw", units="mm"), "need a uint16 array, got int32"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint8), "raw", units="mm"), "need a uint16 array, got uint8"),
    (lambda: dc.encode(np.zeros((4, 4), np.float16), "raw"), "float32 or float64"),
    (lambda: dc.encode(np.zeros((4, 4), bool), "raw", units="mm"), "uint16 or float"),
    (lambda: dc.encode([[1, 2]], "raw", units="mm"), "numpy array"),
    (lambda: dc.encode(np.zeros((2, 4, 4), np.uint16), "raw", units="mm"), "2-D"),
    (lambda: dc.encode(np.zeros((0, 4), np.uint16), "raw", units="mm"), "1..4096"),
    (lambda: dc.encode(np.zeros((1, 4097), np.uint16), "raw", units="mm"), "1..4096"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "raw"), "units are required"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "raw", units="cm"), "units must be one of"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "raw", units="m"), "'m' needs a float array"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "raw", units="mm"), "float arrays are metres"),
    (lambda: dc.encode(np.full((4, 4), 2048, np.uint16), "kdz", units="disparity"), "0..2047, got a value 2048"),
    (lambda: dc.encode(np.full((4, 4), 1024, np.uint16), "kdz", units="ir10"), "0..1023"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "kdz"), "accepts units"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "png8", units="disparity"), "accepts units"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", level=0), "level must be an integer 1..19"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "png16", units="mm", level=10), "level must be an integer 0..9"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "png16", units="mm", level=True), "level must be an integer"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "rvl", units="mm", level=1), "has no parameter 'level'; it takes none"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", qualty=3), "no parameter 'qualty'"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "jpeg8", quality=0), "quality must be an integer 1..100"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "jpeg8", fill="blur"), "fill must be one of"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "png8", range="mean"), "range must be one of"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "png8", lo=1.0), "lo and hi must be given together"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "png8", lo=2.0, hi=1.0), "lo must be < hi"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "png8", lo=float("nan"), hi=1.0), "finite"),
    (lambda: dc.encode(np.zeros((4, 4), np.float32), "png8", range="robust", lo=0.5, hi=1.0), "either range or lo/hi"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", meta={"frame": 1}), "unknown meta field"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", meta={"seq": -1}), "seq must be an integer"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", meta={"seq": True}), "seq must be an integer"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", meta={"timestamp": 2**64}), "timestamp"),
    (lambda: dc.encode(np.zeros((4, 4), np.uint16), "kdz", units="mm", meta=[1]), "meta must be a mapping"),
]


@pytest.mark.parametrize(("call", "message"), REFUSALS, ids=[m for _, m in REFUSALS])
def test_encode_refuses_with_a_clear_value_error(call, message: str) -> None:
    with pytest.raises(dc.EncodeError, match=re.escape(message)) as info:
        call()
    assert isinstance(info.value, ValueError)


def test_package_imports_neither_driver_nor_service_nor_zenoh() -> None:
    import subprocess
    import sys

    code = ("import sys, depth_codecs, depth_codecs.io, depth_codecs.holes, depth_codecs.ros; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('kinect_driver', 'kinect_service', 'zenoh')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
