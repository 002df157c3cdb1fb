"""Ramey's three hole treatments, vectorized, against plain-loop references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from codecframes import metres, real_mm, synthetic

from depth_codecs.holes import crop_border, inpaint, propagate


def propagate_loop(a: np.ndarray, hole: int = 0) -> np.ndarray:
    out = a.copy()
    is_hole = (lambda v: not math.isfinite(v)) if a.dtype.kind == "f" else (lambda v: v == hole)
    for y in range(a.shape[0]):
        row = a[y].tolist()
        for x in range(len(row)):
            if not is_hole(row[x]):
                continue
            left = next((row[i] for i in range(x - 1, -1, -1) if not is_hole(row[i])), None)
            if left is None:
                left = next((row[i] for i in range(x + 1, len(row)) if not is_hole(row[i])), None)
            if left is not None:
                out[y, x] = left
    return out


def crop_loop(a: np.ndarray, hole: int = 0) -> tuple[int, int, int, int]:
    valid = np.isfinite(a) if a.dtype.kind == "f" else a != hole
    h, w = valid.shape

    def lead(lines: list[list[bool]]) -> int:
        counts = [line.index(True) for line in lines if True in line]
        return math.floor(sum(counts) / len(counts) + 0.5) if counts else 0

    rows = valid.tolist()
    cols = valid.T.tolist()
    left, right = lead(rows), lead([r[::-1] for r in rows])
    top, bottom = lead(cols), lead([c[::-1] for c in cols])
    left = min(left, w - 1)
    right = min(right, w - 1 - left)
    top = min(top, h - 1)
    bottom = min(bottom, h - 1 - top)
    return top, bottom, left, right


FRAMES = [synthetic("m", h, w, seed, holes) for h, w, seed, holes in
          ((1, 1, 0, 0.5), (3, 9, 1, 0.5), (17, 23, 2, 0.3), (40, 30, 3, 0.9), (8, 8, 4, 1.0), (8, 8, 5, 0.0))]


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f"{f.shape}")
def test_propagate_matches_loop(frame: np.ndarray) -> None:
    np.testing.assert_array_equal(propagate(frame), propagate_loop(frame))
    mm = np.nan_to_num(frame * 1000, nan=0).astype(np.uint16)
    np.testing.assert_array_equal(propagate(mm), propagate_loop(mm))
    u8 = np.nan_to_num(frame * 50, nan=0).astype(np.uint8)
    np.testing.assert_array_equal(propagate(u8), propagate_loop(u8))
    d = np.where(np.isnan(frame), 2047, np.nan_to_num(frame * 200)).astype(np.uint16)
    np.testing.assert_array_equal(propagate(d, hole=2047), propagate_loop(d, hole=2047))


def test_propagate_left_then_right() -> None:
    a = np.array([[0, 0, 3, 0, 5, 0], [0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 2]], np.uint16)
    np.testing.assert_array_equal(propagate(a), [[3, 3, 3, 3, 5, 5], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 2]])


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f"{f.shape}")
def test_crop_border_matches_loop(frame: np.ndarray) -> None:
    cropped, sides = crop_border(frame)
    assert sides == crop_loop(frame)
    top, bottom, left, right = sides
    np.testing.assert_array_equal(cropped, frame[top : frame.shape[0] - bottom, left : frame.shape[1] - right])
    assert cropped.size > 0


def test_crop_border_removes_a_band() -> None:
    a = np.ones((10, 20), np.float32)
    a[:, :4] = np.nan
    a[:2, :] = np.nan
    a[5, 8:14] = np.nan  # interior holes stay
    cropped, sides = crop_border(a)
    assert sides == (2, 0, 4, 0)
    assert cropped.shape == (8, 16) and np.isnan(cropped).sum() == 6


def test_inpaint_fills_holes_and_keeps_valid_pixels() -> None:
    m = synthetic("m", 60, 80, 7, holes=0.1)
    out = inpaint(m)
    ok = np.isfinite(m)
    assert not np.isnan(out).any()
    np.testing.assert_array_equal(out[ok], m[ok])
    lo, hi = np.nanmin(m), np.nanmax(m)
    assert out[~ok].min() >= lo - 1e-6 and out[~ok].max() <= hi + 1e-6
    u8 = np.nan_to_num((m - lo) / (hi - lo) * 254 + 1, nan=0).astype(np.uint8)
    filled = inpaint(u8, method="ns")
    assert (filled > 0).all() and np.array_equal(filled[u8 > 0], u8[u8 > 0])
    with pytest.raises(ValueError, match="method"):
        inpaint(m, method="blur")
    with pytest.raises(ValueError, match="uint8"):
        inpaint(np.zeros((3, 3), np.uint16))


def test_holes_on_a_real_frame() -> None:
    name, mm = real_mm()[0]
    m = metres(mm)
    np.testing.assert_array_equal(propagate(m[:40]), propagate_loop(m[:40]))
    assert crop_border(m)[1] == crop_loop(m)
    assert not np.isnan(inpaint(m)).any()
