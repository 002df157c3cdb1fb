"""The clusters result payload (fixed by DESIGN.md) and its parsing, for the tracker's side.

``{"clusters": [{"bbox": [x0, y0, x1, y1], "area": n, "centroid_px": [u, v], "centroid_m": [x, y, z],
"mask32": base64}]}`` — boxes in pixels with x1, y1 exclusive; ``mask32`` the 32×32 mask inside the
box, ``np.packbits`` row-major, MSB first (128 bytes), base64. The worker framework adds ``v``,
``seq``, ``timestamp``, ``host_time_ns`` and ``worker``.
"""

from __future__ import annotations

import base64
import binascii
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .clusters import MASK_SIZE, Cluster

__all__ = [
    "Observation", "PayloadError", "cluster_json", "clusters_json", "decode_mask32", "encode_mask32", "parse_clusters",
]

MASK_BYTES = MASK_SIZE * MASK_SIZE // 8
#: clusters per result at most (a 640×480 frame holds far fewer of ``min_area`` pixels each); more is
#: refused rather than tracked, so one bad result cannot stall the tracker
MAX_CLUSTERS = 4096


class PayloadError(ValueError):
    """A clusters payload that does not follow the fixed format; the message names the field."""


@dataclass(frozen=True, slots=True)
class Observation:
    """One cluster as the tracker sees it: what the clusters JSON carries, parsed and checked."""

    bbox: tuple[int, int, int, int]
    area: int
    centroid_px: tuple[float, float]
    centroid_m: tuple[float, float, float]
    mask: np.ndarray = field(repr=False)  # 32×32 bool

    @classmethod
    def from_cluster(cls, cluster: Cluster) -> Observation:
        return cls(cluster.bbox, cluster.area, cluster.centroid_px, cluster.centroid_m, cluster.mask32)


def encode_mask32(mask: np.ndarray) -> str:
    if mask.shape != (MASK_SIZE, MASK_SIZE):
        raise ValueError(f"mask32 must be {MASK_SIZE}×{MASK_SIZE}, got {mask.shape}")
    return base64.b64encode(np.packbits(mask.astype(bool), axis=None, bitorder="big").tobytes()).decode("ascii")


def decode_mask32(text: str) -> np.ndarray:
    """The 32×32 bool mask of a ``mask32`` string; PayloadError if it is not 128 base64 bytes."""
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, TypeError, ValueError) as err:
        raise PayloadError(f"mask32 is not base64: {err}") from err
    if len(raw) != MASK_BYTES:
        raise PayloadError(f"mask32 must hold {MASK_BYTES} bytes, got {len(raw)}")
    bits = np.unpackbits(np.frombuffer(raw, np.uint8), bitorder="big")
    return bits.reshape(MASK_SIZE, MASK_SIZE).astype(bool)


def cluster_json(cluster: Cluster) -> dict[str, Any]:
    """One cluster as its JSON object (pixels to 0.01 px, metres to 0.1 mm)."""
    return {
        "bbox": list(cluster.bbox),
        "area": cluster.area,
        "centroid_px": [round(cluster.centroid_px[0], 2), round(cluster.centroid_px[1], 2)],
        "centroid_m": [round(c, 4) for c in cluster.centroid_m],
        "mask32": encode_mask32(cluster.mask32),
    }


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a malformed value may be huge)."""
    if isinstance(value, list | tuple | dict | str | bytes) and len(value) > limit:
        return f"{type(value).__name__} of {len(value)} items"
    try:
        text = repr(value)
    except ValueError:  # an int of more digits than Python converts to text
        return f"a {type(value).__name__} too large to show"
    return text if len(text) <= limit else text[:limit] + "…"


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond float range
        return False


def _numbers(value: Any, n: int, name: str, integer: bool = False) -> list[float]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise PayloadError(f"{name} must be a list of {n} numbers, got {_short(value)}")
    kinds = int if integer else int | float
    for v in value:
        if isinstance(v, bool) or not isinstance(v, kinds) or not _finite(v):
            raise PayloadError(f"{name} must hold finite {'integers' if integer else 'numbers'}, got {_short(value)}")
    return list(value)


def parse_clusters(payload: Mapping[str, Any]) -> list[Observation]:
    """The observations of a clusters result (the dict of its JSON).

    Raises:
        PayloadError: a missing or malformed field, named in the message (``clusters[i].field``).
    """
    if not isinstance(payload, Mapping):
        raise PayloadError(f"a clusters result must be a JSON object, got {type(payload).__name__}")
    items = payload.get("clusters")
    if not isinstance(items, list):
        raise PayloadError(f"clusters must be a list, got {type(items).__name__}")
    if len(items) > MAX_CLUSTERS:
        raise PayloadError(f"clusters holds {len(items)} clusters, more than {MAX_CLUSTERS}")
    return [_observation(item, f"clusters[{i}]") for i, item in enumerate(items)]


def _observation(item: Any, where: str) -> Observation:
    if not isinstance(item, Mapping):
        raise PayloadError(f"{where} must be an object")
    missing = [k for k in ("bbox", "area", "centroid_px", "centroid_m", "mask32") if k not in item]
    if missing:
        raise PayloadError(f"{where} lacks {', '.join(missing)}")
    x0, y0, x1, y1 = (int(v) for v in _numbers(item["bbox"], 4, f"{where}.bbox", integer=True))
    if not (0 <= x0 < x1 and 0 <= y0 < y1):
        raise PayloadError(f"{where}.bbox must have 0 <= x0 < x1 and 0 <= y0 < y1, got {item['bbox']!r}")
    area = item["area"]
    if isinstance(area, bool) or not isinstance(area, int) or area < 1:
        raise PayloadError(f"{where}.area must be a positive integer, got {_short(area)}")
    u, v = (float(c) for c in _numbers(item["centroid_px"], 2, f"{where}.centroid_px"))
    x, y, z = (float(c) for c in _numbers(item["centroid_m"], 3, f"{where}.centroid_m"))
    mask_text = item["mask32"]
    if not isinstance(mask_text, str):
        raise PayloadError(f"{where}.mask32 must be a string")
    try:
        mask = decode_mask32(mask_text)
    except PayloadError as err:
        raise PayloadError(f"{where}.{err}") from err
    if not mask.any():
        raise PayloadError(f"{where}.mask32 is empty")
    return Observation((x0, y0, x1, y1), area, (u, v), (x, y, z), mask)


def clusters_json(clusters: Iterable[Cluster]) -> dict[str, Any]:
    """The result dict a clusters worker publishes (the framework adds seq and timestamps)."""
    return {"clusters": [cluster_json(c) for c in clusters]}

