"""Ramey et al.'s three ways to deal with no-reading pixels before 2-D image processing.

* :func:`crop_border` — cut the average thickness of the hole border off each side (fast; holes
  inside the frame stay).
* :func:`inpaint` — OpenCV inpainting of the remapped 8-bit image (smooth blends across holes).
* :func:`propagate` — each hole takes its nearest valid neighbour to the left, or at the left border
  the nearest to the right (keeps edges sharp; the paper's choice, and ``jpeg8``'s hole fill).

Holes are NaN (and ±inf) in float arrays, and ``hole`` (default 0) in integer arrays. All three are
vectorized; ``tests/codecs/test_holes.py`` checks them against plain loops.
"""

from __future__ import annotations

import cv2
import numpy as np

from .remap import RemapParams, choose_range, from_bytes, to_bytes

__all__ = ["crop_border", "hole_mask", "inpaint", "propagate"]

_INPAINT = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}


def hole_mask(array: np.ndarray, hole: int = 0) -> np.ndarray:
    """True where a pixel has no reading."""
    if array.ndim != 2:
        raise ValueError(f"expected a 2-D array, got shape {array.shape}")
    if array.dtype.kind == "f":
        return ~np.isfinite(array)
    return array == hole


def propagate(array: np.ndarray, hole: int = 0) -> np.ndarray:
    """A copy in which every hole holds its row's nearest valid value to the left (to the right for
    holes before a row's first valid pixel); rows without any valid pixel are left as they are."""
    holes = hole_mask(array, hole)
    h, w = holes.shape
    n = h * w
    index = np.arange(n, dtype=np.int64 if n > 2**31 - 1 else np.int32).reshape(h, w)
    source = np.where(holes, -1, index)  # flat index of the pixel each one copies
    np.maximum.accumulate(source, axis=1, out=source)
    lead = source < 0
    if lead.any():  # holes before the first valid pixel of their row look right instead
        right = np.where(holes, n, index)[:, ::-1]
        right = np.minimum.accumulate(right, axis=1)[:, ::-1]
        np.copyto(source, right, where=lead)
        empty = source == n
        source[empty] = index[empty]
    return np.ascontiguousarray(array).ravel().take(source)


def crop_border(array: np.ndarray, hole: int = 0) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The array without its average hole border, and (top, bottom, left, right) removed.

    The border of a side is, per row (or column), the number of holes before its first valid pixel;
    their mean over the rows (columns) that have a valid pixel, rounded, is cut. At least one row
    and column remain. Returns a view.
    """
    valid = ~hole_mask(array, hole)
    h, w = valid.shape

    def mean_lead(v: np.ndarray, axis: int) -> int:
        has = v.any(axis=axis)
        if not has.any():
            return 0
        return int(np.floor(v.argmax(axis=axis)[has].mean() + 0.5))

    left, right = mean_lead(valid, 1), mean_lead(valid[:, ::-1], 1)
    top, bottom = mean_lead(valid, 0), mean_lead(valid[::-1], 0)
    left = min(left, w - 1)
    right = min(right, w - 1 - left)
    top = min(top, h - 1)
    bottom = min(bottom, h - 1 - top)
    return array[top : h - bottom, left : w - right], (top, bottom, left, right)


def inpaint(array: np.ndarray, radius: float = 3.0, method: str = "telea") -> np.ndarray:
    """Fill holes by OpenCV inpainting (``"telea"`` or ``"ns"``) of the 8-bit image.

    uint8 input (0 = hole) is inpainted as it is. Float metres are remapped to bytes over their
    valid min..max first and the filled bytes mapped back, so filled pixels carry the remap's
    precision while valid pixels are returned unchanged.
    """
    if method not in _INPAINT:
        raise ValueError(f"method must be one of {list(_INPAINT)}, got {method!r}")
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    holes = hole_mask(array)
    if array.dtype == np.uint8:
        return cv2.inpaint(array, holes.view(np.uint8), float(radius), _INPAINT[method])
    if array.dtype.kind != "f":
        raise ValueError(f"inpaint takes uint8 (0 = hole) or float metres (NaN = hole), got {array.dtype}")
    valid = ~holes
    lo, hi = choose_range(array, valid, RemapParams())
    image, _ = to_bytes(array, valid, lo, hi)
    filled = cv2.inpaint(image, holes.view(np.uint8), float(radius), _INPAINT[method])
    out = np.array(array, dtype=np.float32)
    if valid.any():
        out[holes] = from_bytes(np.maximum(filled, 1), lo, hi)[holes]
    return out
