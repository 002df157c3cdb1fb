"""Pictures for people: a depth frame with its clusters, tracks and target drawn on it (BGR uint8)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .clusters import Detection

__all__ = ["colour_for", "depth_image", "draw_clusters"]

_GOLDEN = 0.618033988749895


def colour_for(key: int) -> tuple[int, int, int]:
    """A bright colour that stays the same for a track id (golden-ratio hues)."""
    hue = int(((key * _GOLDEN) % 1.0) * 180)
    hsv = np.uint8([[[hue, 200, 255]]])
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def depth_image(metres: np.ndarray, lo: float = 0.5, hi: float = 6.0) -> np.ndarray:
    """Depth colour-mapped near = warm to far = cool over [lo, hi] m, no reading black."""
    valid = np.isfinite(metres)
    scaled = np.zeros(metres.shape, np.uint8)
    scaled[valid] = np.clip((hi - metres[valid]) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    image[~valid] = 0
    return image


def draw_clusters(metres: np.ndarray, detection: Detection, ids: Sequence[int] | None = None,
                  target: int | None = None, truth_boxes: Sequence[Sequence[int]] = (),
                  caption: str = "") -> np.ndarray:
    """The depth (dimmed) with each cluster filled in its track's colour, its box and id; the target's
    box thick white; ground-truth boxes thin grey; ``caption`` on top."""
    image = (depth_image(metres).astype(np.uint16) * 2 // 5).astype(np.uint8)
    keys = list(ids) if ids is not None else [c.label for c in detection.clusters]
    lut = np.zeros((int(detection.labels.max()) + 1, 3), np.uint8)
    for cluster, key in zip(detection.clusters, keys):
        lut[cluster.label] = colour_for(key)
    painted = lut[detection.labels]
    on = painted.any(axis=2)
    image[on] = (image[on].astype(np.uint16) // 3 + painted[on].astype(np.uint16) * 2 // 3).astype(np.uint8)
    for box in truth_boxes:
        x0, y0, x1, y1 = (int(v) for v in box)
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), (170, 170, 170), 1, cv2.LINE_4)
    for cluster, key in zip(detection.clusters, keys):
        x0, y0, x1, y1 = cluster.bbox
        is_target = ids is not None and target is not None and key == target
        colour = (255, 255, 255) if is_target else colour_for(key)
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), colour, 3 if is_target else 1)
        cv2.putText(image, str(key), (x0 + 2, max(y0 + 12, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1,
                    cv2.LINE_AA)
    if caption:
        cv2.putText(image, caption, (4, image.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return image
