"""Shared frames for the codec tests: a seeded synthetic table (edge values, all-invalid frames, odd
sizes) and the real frames of ``shared/data/real`` (mm, 11-bit disparity, metres), loaded once."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"

LOSSLESS = ("raw", "png16", "rvl", "kdz", "zsplit")
INTEGER_UNITS = ("disparity", "mm", "ir10")
NONE_VALUE = {"disparity": 2047, "mm": 0}
TOP = {"disparity": 2047, "mm": 65535, "ir10": 1023}


def synthetic(units: str, h: int, w: int, seed: int, holes: float = 0.15) -> np.ndarray:
    """A smooth ramp with noise, steps and holes, in the units' value range (uint16, or float32 m)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    base = 0.3 + 0.6 * (x / max(w, 1)) + 0.1 * (y / max(h, 1)) + (x > w // 2) * 0.2
    base = base + rng.normal(0, 0.01, (h, w))
    hole = rng.random((h, w)) < holes
    if units == "m":
        out = (base * 4.0).astype(np.float32)
        out[hole] = np.nan
        return out
    top = TOP[units]
    out = np.clip(base * (top * 0.8), 0, top - 1).astype(np.uint16)
    if units in NONE_VALUE:
        out[hole] = NONE_VALUE[units]
    return out


def edge_frames(units: str) -> list[tuple[str, np.ndarray]]:
    """Frames that exercise the corners: 1×1, single row/column, all-invalid, all-valid, extremes."""
    top = TOP.get(units)
    frames = [(f"{h}x{w}", synthetic(units, h, w, seed=h * 31 + w)) for h, w in
              ((1, 1), (1, 9), (9, 1), (13, 17), (48, 64), (5, 4096))]
    if units == "m":
        frames += [("all-nan", np.full((6, 7), np.nan, np.float32)),
                   ("constant", np.full((6, 7), 1.5, np.float32))]
        return frames
    none = NONE_VALUE.get(units, 0)
    frames += [("all-none", np.full((6, 7), none, np.uint16)),
               ("all-top", np.full((6, 7), top, np.uint16)),
               ("zeros", np.zeros((6, 7), np.uint16)),
               ("alternating", (np.indices((8, 9)).sum(0) % 2 * top).astype(np.uint16)),
               ("random-full-range", np.random.default_rng(5).integers(0, top + 1, (20, 30)).astype(np.uint16))]
    return frames


@functools.cache
def _real_mm() -> tuple[tuple[str, np.ndarray], ...]:
    from depth_codecs.io import real_frames

    return tuple((f"{f.dataset}/{f.path.name}", f.mm) for f in real_frames(REAL))


def real_mm() -> tuple[tuple[str, np.ndarray], ...]:
    """Every real frame in mm (skips the test when the data folder is absent)."""
    if not REAL.is_dir():
        pytest.skip(f"real frames not found at {REAL}")
    frames = _real_mm()
    if not frames:
        pytest.skip(f"no depth frames under {REAL}")
    return frames


@functools.cache
def _real_disparity() -> tuple[tuple[str, np.ndarray], ...]:
    from kinect_service.bench.codecs import mm_to_disparity

    return tuple((name, mm_to_disparity(mm)) for name, mm in _real_mm())


def real_disparity() -> tuple[tuple[str, np.ndarray], ...]:
    real_mm()
    return _real_disparity()


def metres(mm: np.ndarray) -> np.ndarray:
    m = mm.astype(np.float32) / np.float32(1000)
    m[mm == 0] = np.nan
    return m
