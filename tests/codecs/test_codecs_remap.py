"""Ramey's remap (png8, jpeg8): the error bound, ranges, clipping, NaN handling."""

from __future__ import annotations

import numpy as np
import pytest
from codecframes import synthetic

import depth_codecs as dc
from depth_codecs.remap import RemapParams, choose_range, error_bound, from_bytes, to_bytes


def test_bound_holds_on_every_in_range_pixel() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = rng.uniform(0.4, 10.0, (30, 40)).astype(np.float32)
        m[rng.random(m.shape) < 0.1] = np.nan
        out = dc.decode(dc.encode(m, "png8"))
        lo, hi, clipped = out.remap
        assert clipped == 0
        ok = np.isfinite(m)
        assert np.max(np.abs(out.array[ok] - m[ok])) <= error_bound(lo, hi) + 1e-6
        assert np.array_equal(np.isnan(out.array), ~ok)


def test_bytes_cover_1_to_255_and_0_is_nan() -> None:
    m = np.linspace(1.0, 3.0, 255 * 4, dtype=np.float32).reshape(4, 255)
    m[0, 0] = np.nan
    b, clipped = to_bytes(m, np.isfinite(m), 1.0, 3.0)
    assert b[0, 0] == 0 and b[np.isfinite(m)].min() == 1 and b.max() == 255 and clipped == 0
    back = from_bytes(b, 1.0, 3.0)
    assert np.isnan(back[0, 0]) and back[-1, -1] == pytest.approx(3.0)


def test_fixed_range_clips_and_counts_and_is_stable() -> None:
    m = np.array([[0.5, 1.0, 2.0, 4.0, np.nan]], np.float32)
    out = dc.decode(dc.encode(m, "png8", lo=1.0, hi=3.0))
    assert out.remap == (1.0, 3.0, 2)
    np.testing.assert_allclose(out.array[0, :4], [1.0, 1.0, 2.0, 3.0], atol=2 / 508 + 1e-6)
    assert np.isnan(out.array[0, 4])
    other = dc.decode(dc.encode(m * 1.1, "png8", lo=1.0, hi=3.0))
    assert other.remap[:2] == (1.0, 3.0)


def test_robust_range_ignores_outliers() -> None:
    m = np.full((100, 100), 2.0, np.float32) + np.linspace(0, 0.5, 100, dtype=np.float32)
    m[0, :5] = 9.5  # 5 stray far pixels of 10 000: beyond the 99.9th percentile
    lo, hi = choose_range(m, np.isfinite(m), RemapParams(range="robust"))
    assert hi < 3.0 and lo >= 2.0
    out = dc.decode(dc.encode(m, "png8", range="robust"))
    assert out.remap[2] >= 5
    assert not np.isnan(out.array).any()  # clipped, not lost


def test_constant_all_nan_and_inf_frames() -> None:
    const = np.full((5, 6), 1.25, np.float32)
    out = dc.decode(dc.encode(const, "png8"))
    assert out.remap == (1.25, 1.25, 0) and np.all(out.array == np.float32(1.25))
    nan = np.full((5, 6), np.nan, np.float32)
    for codec in ("png8", "jpeg8"):
        out = dc.decode(dc.encode(nan, codec))
        assert np.isnan(out.array).all() and out.remap == (0.0, 0.0, 0)
    inf = const.copy()
    inf[0, 0], inf[0, 1] = np.inf, -np.inf  # ROS REP 117: ±inf = too far / too near: no reading here
    out = dc.decode(dc.encode(inf, "png8"))
    assert np.isnan(out.array[0, :2]).all() and not np.isnan(out.array[1:]).any()


def test_jpeg8_nan_set_exact_and_no_valid_pixel_turns_nan() -> None:
    rng = np.random.default_rng(3)
    for fill in ("propagate", "none"):
        for k in range(10):
            m = synthetic("m", 40, 50, seed=k, holes=0.3)
            m[rng.random(m.shape) < 0.05] = 0.31  # valid pixels at the very bottom of the range
            out = dc.decode(dc.encode(m, "jpeg8", quality=10, fill=fill))
            assert np.array_equal(np.isnan(out.array), np.isnan(m))


def test_jpeg8_quality_trades_size_for_error() -> None:
    m = synthetic("m", 120, 160, 1)
    sizes, errors = [], []
    for q in (30, 85, 100):
        data = dc.encode(m, "jpeg8", quality=q)
        out = dc.decode(data).array
        ok = np.isfinite(m)
        sizes.append(len(data))
        errors.append(float(np.mean(np.abs(out[ok] - m[ok]))))
    assert sizes == sorted(sizes) and errors == sorted(errors, reverse=True)


def test_mm_input_is_metres_over_1000() -> None:
    mm = synthetic("mm", 20, 30, 2)
    a = dc.decode(dc.encode(mm, "png8", units="mm")).array
    m = mm.astype(np.float32) / 1000
    m[mm == 0] = np.nan
    b = dc.decode(dc.encode(m, "png8")).array
    np.testing.assert_allclose(a, b, atol=1e-6, equal_nan=True)
