"""Dubuisson and Jain's modified Hausdorff distance d22 between two pixel sets (binary masks).

    d22(A, B) = max(d6(A, B), d6(B, A)),   d6(A, B) = (1/|A|) Σ_{a∈A} min_{b∈B} ‖a − b‖

``min_{b∈B} ‖a − b‖`` for every pixel a at once is the exact Euclidean distance transform of B's
complement (OpenCV's ``DIST_MASK_PRECISE``), so d6 is a mean of that map over A's pixels: a dot
product of A's 0/1 mask with B's map, divided by |A|. The tracker keeps each appearance's map, so
comparing a new cluster with it costs two dot products of 1 024 numbers.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["ShapeMask", "d22", "distance_map"]


def distance_map(mask: np.ndarray) -> np.ndarray:
    """Per pixel, the Euclidean distance (pixels) to the nearest pixel of ``mask`` (float32).

    Raises:
        ValueError: an empty mask (the distance to no pixel is undefined).
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        raise ValueError("the distance to an empty pixel set is undefined")
    return cv2.distanceTransform((~mask).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


class ShapeMask:
    """A mask with its pixel indices and distance map precomputed, for repeated d22 comparisons."""

    __slots__ = ("count", "distances", "mask", "ones")

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = np.ascontiguousarray(mask, dtype=bool)
        self.distances = distance_map(self.mask).ravel()
        self.ones = self.mask.ravel().astype(np.float32)  # 1 on the set's pixels: Σ over them is a dot product
        self.count = int(np.count_nonzero(self.mask))

    def d22(self, other: ShapeMask) -> float:
        """d22 to another mask of the same shape, in pixels."""
        if other.mask.shape != self.mask.shape:
            raise ValueError(f"masks differ in shape: {self.mask.shape} and {other.mask.shape}")
        return max(float(np.dot(self.ones, other.distances)) / self.count,
                   float(np.dot(other.ones, self.distances)) / other.count)


def d22(a: np.ndarray, b: np.ndarray) -> float:
    """d22 between the True pixels of two same-shaped masks, in pixels; ValueError if one is empty."""
    return ShapeMask(a).d22(ShapeMask(b))
