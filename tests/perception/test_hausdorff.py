"""d22 (Dubuisson and Jain's modified Hausdorff distance) on small masks, against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinect_service.perception.hausdorff import ShapeMask, d22, distance_map


def brute_d22(a: np.ndarray, b: np.ndarray) -> float:
    pa, pb = np.argwhere(a).astype(float), np.argwhere(b).astype(float)
    pair = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=2)
    return max(pair.min(axis=1).mean(), pair.min(axis=0).mean())


def mask(points: list[tuple[int, int]], shape: tuple[int, int] = (32, 32)) -> np.ndarray:
    m = np.zeros(shape, bool)
    for r, c in points:
        m[r, c] = True
    return m


def test_zero_on_identical_sets():
    rng = np.random.default_rng(1)
    for _ in range(20):
        m = rng.random((32, 32)) < 0.3
        m[5, 5] = True
        assert d22(m, m.copy()) == 0.0


def test_symmetric_and_equal_to_brute_force_on_random_sets():
    rng = np.random.default_rng(2)
    for _ in range(40):
        a = rng.random((32, 32)) < rng.uniform(0.02, 0.6)
        b = rng.random((32, 32)) < rng.uniform(0.02, 0.6)
        a[0, 0] = b[31, 31] = True
        assert d22(a, b) == pytest.approx(d22(b, a), abs=1e-9)
        assert d22(a, b) == pytest.approx(brute_d22(a, b), abs=1e-4)


def test_known_values():
    assert d22(mask([(0, 0)]), mask([(3, 4)])) == pytest.approx(5.0)  # a 3-4-5 triangle
    column = [(r, 2) for r in range(32)]
    shifted = [(r, 9) for r in range(32)]
    assert d22(mask(column), mask(shifted)) == pytest.approx(7.0)  # every point 7 px from the other line
    # a point against a pair of points: d6(A, B) = 0 (the point is in B), d6(B, A) = (0 + 4) / 2
    assert d22(mask([(10, 10)]), mask([(10, 10), (10, 14)])) == pytest.approx(2.0)
    # a square against itself shifted by one column: half of each set is 1 px from the other
    square = [(r, c) for r in range(4, 8) for c in range(4, 8)]
    moved = [(r, c + 1) for r, c in square]
    assert d22(mask(square), mask(moved)) == pytest.approx(0.25)


def test_the_distance_map_is_exact_euclidean():
    m = mask([(16, 16)])
    rows, cols = np.mgrid[0:32, 0:32]
    assert np.allclose(distance_map(m), np.hypot(rows - 16, cols - 16), atol=1e-4)


def test_empty_and_mismatched_masks_are_refused():
    with pytest.raises(ValueError, match="empty"):
        d22(np.zeros((32, 32), bool), mask([(1, 1)]))
    with pytest.raises(ValueError, match="shape"):
        ShapeMask(mask([(1, 1)])).d22(ShapeMask(mask([(1, 1)], (16, 16))))


def test_scaled_by_32_it_stays_below_the_diagonal():
    a, b = mask([(0, 0)]), mask([(31, 31)])
    assert d22(a, b) / 32 == pytest.approx(math.hypot(31, 31) / 32)
