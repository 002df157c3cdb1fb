"""Scene-independent statistics of depth frames (uint16 mm, 0 = no reading), for comparing the emulator
with real Kinect frames. Every function takes only millimetre images, so real and rendered frames are
measured by the same code.

* :func:`shadow_holes`: at near-vertical occluding edges, the hole between the far surface (left)
  and the near one (right), against the geometric shadow width f·b·(1/z_near - 1/z_far).
* :func:`edge_hole_rates`: how often such edges have a hole, on the shadow side and on the other.
* :func:`quantisation`: gaps between consecutive distinct depth values, as mm per m² of depth
  (the step of a disparity code grows as z²).
* :func:`plane_noise`: σ of the residual of a plane fitted to small fully valid patches, in mm.
* :func:`noise_correlation`: correlation of those residuals at a horizontal lag.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["FB_PX_M", "binned", "edge_hole_rates", "noise_correlation", "plane_noise", "quantisation",
           "shadow_holes", "vertical_edges"]

FB_PX_M = 580.0 * 0.075  # nominal focal length (px) x projector baseline (m) of a Kinect v1


def vertical_edges(mm: np.ndarray, max_gap: int = 40, ratio: float = 1.15, dv: int = 3, dx: int = 2,
                   tol: float = 0.05) -> np.ndarray:
    """Depth edges along rows, kept only where they are near-vertical.

    An edge is a pair of valid pixels in a row, separated by at most ``max_gap`` holes, whose depths
    differ by more than ``ratio``; it counts when ``dv`` rows above and below, ``dx`` pixels further
    out, both sides hold the same surfaces (within ``tol``), which drops the stair-steps of
    near-horizontal edges. Returns rows of (gap, z_left, z_right) in mm.
    """
    h, w = mm.shape
    z = mm.astype(np.float64)
    out = []
    for r in range(dv, h - dv):
        idx = np.flatnonzero(mm[r])
        if len(idx) < 2:
            continue
        i, j = idx[:-1], idx[1:]
        gap = j - i - 1
        z0, z1 = z[r, i], z[r, j]
        keep = (gap <= max_gap) & (np.maximum(z0, z1) > ratio * np.minimum(z0, z1)) & (i >= dx) & (j + dx < w)
        i, j, gap, z0, z1 = i[keep], j[keep], gap[keep], z0[keep], z1[keep]
        same = np.ones(len(i), dtype=bool)
        for rr in (r - dv, r + dv):
            same &= (np.abs(z[rr, i - dx] - z0) < tol * z0) & (np.abs(z[rr, j + dx] - z1) < tol * z1)
        out.append(np.stack([gap[same], z0[same], z1[same]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _geometry(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    gap, z0, z1 = edges.T
    near = np.minimum(z0, z1)
    far = np.maximum(z0, z1)
    geo = FB_PX_M * 1000.0 * (1.0 / near - 1.0 / far)
    shadow_side = z1 < z0  # the near surface on the right: its shadow falls left, between the two
    return gap, near, geo, shadow_side


def shadow_holes(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(geometric shadow width px, hole width px, near depth mm) of shadow-side edges with a hole."""
    gap, near, geo, side = _geometry(edges)
    keep = side & (gap > 0)
    return geo[keep], gap[keep], near[keep]


def edge_hole_rates(edges: np.ndarray, min_geo: float) -> tuple[float, int, float, int]:
    """(share of shadow-side edges with a hole, count, share of other-side edges with a hole, count),
    over edges whose geometric shadow width is at least ``min_geo`` px."""
    gap, _, geo, side = _geometry(edges)
    big = geo >= min_geo
    a, b = big & side, big & ~side
    return (float(np.mean(gap[a] > 0)) if a.any() else float("nan"), int(a.sum()),
            float(np.mean(gap[b] > 0)) if b.any() else float("nan"), int(b.sum()))


def quantisation(mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(depth mm, gap / z[m]²) for consecutive distinct depth values of a frame; gaps that skip a
    code (more than 1.6x the local median) are dropped."""
    values = np.unique(mm[mm > 0]).astype(np.float64)
    if len(values) < 3:
        return np.zeros(0), np.zeros(0)
    gaps = np.diff(values)
    mid = (values[1:] + values[:-1]) / 2.0
    per_m2 = gaps / (mid / 1000.0) ** 2
    local = np.array([np.median(per_m2[max(0, i - 4):i + 5]) for i in range(len(per_m2))])
    keep = per_m2 < 1.6 * local
    return mid[keep], per_m2[keep]


def _patches(mm: np.ndarray, size: int, max_rel_range: float) -> tuple[np.ndarray, np.ndarray]:
    h, w = mm.shape
    ph, pw = h // size, w // size
    t = mm[:ph * size, :pw * size].reshape(ph, size, pw, size).transpose(0, 2, 1, 3).reshape(-1, size * size)
    t = t[(t > 0).all(axis=1)].astype(np.float64)
    if not len(t):
        return t, np.zeros(0)
    med = np.median(t, axis=1)
    keep = (t.max(axis=1) - t.min(axis=1)) < max_rel_range * med
    return t[keep], med[keep]


def _residuals(t: np.ndarray, size: int) -> np.ndarray:
    # A plane in 3-D is a plane in inverse depth over (u, v): no intrinsics needed.
    vv, uu = np.mgrid[0:size, 0:size]
    design = np.stack([uu.ravel(), vv.ravel(), np.ones(size * size)], axis=1)
    inv = 1.0 / t
    fit = (inv @ np.linalg.pinv(design).T) @ design.T
    return (inv - fit) * np.median(t, axis=1, keepdims=True) ** 2  # back to mm


def plane_noise(mm: np.ndarray, size: int = 12, max_rel_range: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """(patch depth mm, residual σ mm) of ``size``² patches with every pixel valid and a depth range
    under ``max_rel_range``, after fitting a plane."""
    t, med = _patches(mm, size, max_rel_range)
    if not len(t):
        return med, med
    res = _residuals(t, size)
    return med, np.sqrt((res ** 2).sum(axis=1) / (size * size - 3))


def noise_correlation(frames: Iterable[np.ndarray], lag: int, size: int = 24,
                      max_rel_range: float = 0.08) -> tuple[float, int]:
    """Correlation of plane-fit residuals at a horizontal ``lag`` (px), pooled over the patches of all
    frames (sum of lagged products over sum of squares), and the number of patches."""
    num = den = 0.0
    count = 0
    for mm in frames:
        t, _ = _patches(mm, size, max_rel_range)
        if not len(t):
            continue
        res = _residuals(t, size).reshape(-1, size, size)
        num += float((res[:, :, lag:] * res[:, :, :-lag]).sum())
        den += float((res[:, :, lag:] ** 2).sum() + (res[:, :, :-lag] ** 2).sum()) / 2.0
        count += len(res)
    return (num / den if den > 0 else float("nan")), count


def binned(x: np.ndarray, y: np.ndarray, edges: Sequence[float], min_count: int) -> list[tuple[float, float, float, int]]:
    """Median of y in bins of x: (lo, hi, median or NaN, count)."""
    out = []
    for lo, hi in itertools.pairwise(edges):
        sel = (x >= lo) & (x < hi)
        n = int(sel.sum())
        out.append((lo, hi, float(np.median(y[sel])) if n >= min_count else float("nan"), n))
    return out


def pooled(frames: Iterable[np.ndarray], fn, *args) -> tuple[np.ndarray, ...]:  # type: ignore[no-untyped-def]
    """Concatenate a per-frame statistic's arrays over frames."""
    parts = [fn(f, *args) for f in frames]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(len(parts[0])))
