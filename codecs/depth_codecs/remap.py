"""Ramey et al.'s float → byte remap: metres in [lo, hi] ↦ 1..255, 0 = no reading (NaN).

``b = 1 + round((v − lo) · 254 / (hi − lo))``, clipped to 1..255, and back
``v' = lo + (b − 1) · (hi − lo) / 254``. For a pixel inside [lo, hi] rounding moves it by at most half
a step, so ``|v' − v| ≤ (hi − lo) / 508`` metres (:func:`error_bound`), plus float32 rounding of the
result (≤ 0.5 µm below 10 m). Pixels outside [lo, hi] are clipped to the nearest end and counted.

The range comes from :class:`RemapParams`: the frame's valid min and max (the paper's choice, the
default), robust percentiles (0.1 % and 99.9 %, so a few stray far or near pixels do not stretch
the step), or ``lo``/``hi`` fixed by the caller (the same mapping on every frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ROBUST_PERCENTILES", "RemapParams", "choose_range", "error_bound", "from_bytes", "to_bytes"]

ROBUST_PERCENTILES = (0.1, 99.9)
RANGES = ("minmax", "robust")
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True, slots=True)
class RemapParams:
    """``range="minmax"`` (default) | ``"robust"``, or fixed ``lo`` and ``hi`` in metres (lo < hi)."""

    range: str | None = None
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self) -> None:
        if (self.lo is None) != (self.hi is None):
            raise ValueError("lo and hi must be given together")
        if self.lo is not None:
            if self.range is not None:
                raise ValueError("give either range or lo/hi, not both")
            for name, v in (("lo", self.lo), ("hi", self.hi)):
                if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                        or not abs(v) <= FLOAT32_MAX:
                    raise ValueError(f"{name} must be a finite number of metres (float32 range), got {v!r}")
            if not self.lo < self.hi:
                raise ValueError(f"lo must be < hi, got lo={self.lo!r}, hi={self.hi!r}")
        elif self.range is not None and self.range not in RANGES:
            raise ValueError(f"range must be one of {list(RANGES)}, got {self.range!r}")


def choose_range(metres: np.ndarray, valid: np.ndarray, params: RemapParams) -> tuple[float, float]:
    """(lo, hi) in metres for this frame; (0, 0) when it has no valid pixel and no fixed range."""
    if params.lo is not None:
        return float(params.lo), float(params.hi)
    values = metres[valid]
    if values.size == 0:
        return 0.0, 0.0
    if params.range == "robust":
        lo, hi = np.percentile(values, ROBUST_PERCENTILES)
        return float(lo), float(hi)
    return float(values.min()), float(values.max())


def to_bytes(metres: np.ndarray, valid: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, int]:
    """uint8 image (0 where not valid) and the number of valid pixels clipped into [lo, hi]."""
    v = metres.astype(np.float64)
    scale = 254.0 / (hi - lo) if hi > lo else 0.0
    with np.errstate(invalid="ignore"):
        b = np.rint((v - lo) * scale)
        np.clip(b, 0.0, 254.0, out=b)
        clipped = int(np.count_nonzero(valid & ((v < lo) | (v > hi))))
    b[~valid] = -1.0  # → byte 0
    return (b + 1.0).astype(np.uint8), clipped


def from_bytes(image: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Inverse of :func:`to_bytes`: float32 metres, NaN where the byte is 0."""
    table = (lo + (np.arange(256, dtype=np.float64) - 1.0) * ((hi - lo) / 254.0)).astype(np.float32)
    table[0] = np.nan
    return table[image]


def error_bound(lo: float, hi: float) -> float:
    """The largest error, in metres, of an in-range pixel: half a step of (hi − lo) / 254."""
    return (hi - lo) / 508.0
