"""Acceptance on every real frame of ``shared/data/real``: lossless codecs bit-exact in every unit,
kdz's size against PNG16 level 3, png8's bound, jpeg8's NaN set and error, RVL against an independent
implementation. (kdz's speed against PNG is measured by ``kinectd bench codecs``, not here.)"""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from codecframes import LOSSLESS, metres, real_disparity, real_mm

import depth_codecs as dc
from depth_codecs.remap import error_bound


@pytest.mark.parametrize("codec", LOSSLESS)
def test_lossless_bit_exact_on_every_real_frame(codec: str) -> None:
    for units, frames in (("mm", real_mm()), ("disparity", real_disparity())):
        for name, array in frames:
            out = dc.decode(dc.encode(array, codec, units=units, meta={"seq": 1}))
            assert out.array.dtype == np.uint16, name
            assert np.array_equal(out.array, array), f"{codec} {units} {name}"
    if codec == "raw":
        for name, mm in real_mm():
            m = metres(mm)
            assert dc.decode(dc.encode(m, "raw")).array.tobytes() == m.tobytes(), name


def test_kdz_at_most_0_8_of_png16_level_3_on_real_frames() -> None:
    kdz = png = 0
    for units, frames in (("mm", real_mm()), ("disparity", real_disparity())):
        for _, array in frames:
            kdz += len(dc.encode(array, "kdz", units=units))
            png += len(cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, 3])[1])
    assert kdz <= 0.8 * png, f"kdz {kdz} B vs PNG16 L3 {png} B"


def test_png8_and_jpeg8_on_real_frames() -> None:
    for name, mm in real_mm():
        m = metres(mm)
        ok = np.isfinite(m)
        float_bytes = m.nbytes
        for codec in ("png8", "jpeg8"):
            data = dc.encode(m, codec)
            out = dc.decode(data)
            assert len(data) * 10 <= float_bytes, f"{codec} {name}: {len(data)} B"
            assert np.array_equal(np.isnan(out.array), ~ok), f"{codec} {name}: NaN set changed"
            lo, hi, clipped = out.remap
            err = np.abs(out.array[ok].astype(np.float64) - m[ok])
            if codec == "png8":
                assert clipped == 0 and err.max() <= error_bound(lo, hi) + 1e-6, name
            else:
                assert np.mean(err / m[ok]) <= 0.01, f"jpeg8 {name}: mean rel. error {np.mean(err / m[ok]):.4f}"


def test_rvl_words_match_an_independent_implementation() -> None:
    """Our rvl payload (mm) after ROS's 20-byte prefix is the word stream of PyPI's C `rvl`."""
    rvl = pytest.importorskip("rvl", reason="the independent RVL check needs PyPI's `rvl` (test extra)")
    for name, mm in real_mm():
        payload = dc.encode(mm, "rvl", units="mm")[72:]
        assert struct.unpack_from("<iffII", payload) == (0, 0.0, 0.0, 640, 480)
        theirs = rvl.compress(mm.tobytes())
        assert struct.unpack_from("<I", theirs)[0] == mm.size  # their header: u32 pixel count
        assert payload[20:] == theirs[4:], name
        decoded = np.frombuffer(rvl.decompress(struct.pack("<I", mm.size) + payload[20:]), np.uint16)
        np.testing.assert_array_equal(decoded.reshape(mm.shape), mm)
