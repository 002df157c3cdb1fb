"""Ramey et al.'s 3-D cluster detection with 2-D image processing on the depth map (seed 003).

The pipeline, per frame (all whole-array numpy/OpenCV):

1. **remap** the metres to bytes, ``b = 1 + round((z − lo)·α)`` with α = 254 / (hi − lo) bytes per
   metre over the frame's valid min..max, 0 = no reading;
2. **holes** filled by directional propagation (each hole takes its row's nearest valid byte to the
   left, at the left border the nearest to the right), so Canny sees no fake 0-valued pits:
   :func:`propagate_bytes`, the same result as :func:`depth_codecs.holes.propagate` (tested equal) in
   a third of the time on bytes;
3. **Canny** whose thresholds are *depth jumps in metres*: a step of J metres between neighbours is a
   Sobel response of 4·α·J, so the byte thresholds are 4·α·``edge_low_m`` and 4·α·``edge_high_m``
   and the same physical edge is found whatever the frame's depth range (the paper keeps α × threshold
   constant for the same reason);
4. the edge image **inverted** (edges = 0) and a 3×3 **min filter** (the paper's "erosion") to
   thicken the edges and close small gaps;
5. the **minimum with the remapped image** (holes = 0), thresholded > 0: foreground is neither edge
   nor no-reading;
6. **connected components** (OpenCV's labels; their boxes, areas and centroids summed over runs,
   :func:`components`), and components below ``min_area`` dropped.

Beyond the paper (each switchable in :class:`DetectionParams`): depth-jump edges (``jump_m``),
horizontal surfaces as background (``floor_deg``), a band above the floor as background
(``floor_band_m``, :func:`floor_band`), and small components joined to a nearby cluster at their
depth (``attach_m``).

Each cluster carries its box ``[x0, y0, x1, y1]`` (x1, y1 exclusive), pixel area, pixel centroid, the
3-D centroid in metres (mean of its back-projected points; every cluster pixel has a reading by
construction) and its mask scaled to 32×32 for the tracker's shape comparison.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from typing import Any

import cv2
import numpy as np

__all__ = [
    "MASK_SIZE",
    "SOBEL_STEP_GAIN",
    "STAGES",
    "Cluster",
    "Detection",
    "DetectionParams",
    "Intrinsics",
    "components",
    "detect",
    "floor_band",
    "horizontal_surfaces",
    "mask32",
    "propagate_bytes",
]

MASK_SIZE = 32
#: a step of h between two neighbouring pixels gives a 3×3 Sobel response of 4·h (kernel rows 1, 2, 1)
SOBEL_STEP_GAIN = 4.0

# the floor of :func:`floor_band`
FLOOR_SAMPLE = 4  # it is found on every 4th row and column
FLOOR_MIN_PIXELS = 2000  # horizontal pixels (of the full image) needed to look for it
FLOOR_BIN_M = 0.02  # height bins
FLOOR_SLAB_M = 0.05  # the points within this of the lowest full bin are fitted
FLOOR_FIT_POINTS = 1000  # at most
FLOOR_BELOW_M = 0.1  # points this far below the plane are not noise: they are under it
FLOOR_UNDER_SHARE = 0.02  # more of the image than this under it, and it is no floor
ROW_SKIP_MARGIN = 1e-4  # rows whose lowest g is at least this are skipped (float error is far smaller)
STRIP_ROWS = 64  # rows per strip of :func:`horizontal_surfaces`' per-pixel arithmetic


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics of the depth image, pixels (the driver's ``Calibration.intrinsics``)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_calibration(cls, calibration: Any) -> Intrinsics:
        """From a ``kinect_driver`` Calibration, its ``intrinsics``, or the JSON dict the service answers."""
        k = calibration.get("intrinsics", calibration) if isinstance(calibration, dict) else \
            getattr(calibration, "intrinsics", calibration)
        get = k.get if isinstance(k, dict) else lambda name: getattr(k, name)
        return cls(float(get("fx")), float(get("fy")), float(get("cx")), float(get("cy")))


@dataclass(frozen=True, slots=True)
class DetectionParams:
    """Detection parameters; :meth:`from_mapping` refuses unknown keys.

    Attributes:
        edge_low_m, edge_high_m: Canny's hysteresis thresholds as depth jumps between neighbouring
            pixels, metres.
        thicken: side of the min filter that thickens the edges (odd, ≥ 1; 1 = none). The paper: 3.
        min_area: clusters with fewer pixels are dropped.
        connectivity: 4 or 8 for the connected components.
        floor_deg: beyond the paper: pixels whose surface normal is within this many degrees of the
            vertical (floors, table tops) are background, like no-reading pixels; None = off (the
            paper's pipeline exactly).
        tilt_deg: the camera's pitch (positive up) for the vertical of ``floor_deg``.
        floor_band_m: beyond the paper, with ``floor_deg``: every point less than this above the
            floor (the lowest horizontal surface, a plane fitted to it) is background too, metres;
            None = off. A foot against a cabinet's base, or the strip where a normal straddles the
            floor and a box's face, otherwise joins them into one cluster.
        merge_m: beyond the paper: components that face each other across an edge (within
            ``merge_px``) and whose depths along their shared border differ by less than this
            are one cluster (limbs cut off by a smaller depth step); None = off.
        merge_px: how close (pixels, a square window's half side) two components must come.
        merge_min_area: components smaller than this take no part in merging.
        jump_m: beyond the paper: any step between neighbouring pixels (of the hole-filled image)
            larger than this also counts as edge, metres; it closes the gaps Canny's non-maximum
            suppression leaves at T-junctions (a hand in front of another person's body), where a
            single missing edge pixel joins two people; None = off.
        attach_m: beyond the paper: a small component (``attach_min_area`` to under
            ``attach_max_area`` pixels, and under ``min_area``) joins the cluster nearest to it in
            mean depth, if within this many metres of it and if their boxes come within
            ``attach_gap_m`` (at the cluster's depth): a foot seen beside the box a person walks
            behind, a hand parted from the arm by the edges; None = off.
        attach_gap_m: how close the boxes must come, metres.
        attach_min_area, attach_max_area: the sizes of component that join, pixels. Pieces nearly
            as large as ``min_area`` stay apart: a piece that is a cluster in one frame and joins
            its neighbour in the next would change that one's shape from frame to frame.
    """

    edge_low_m: float = 0.2
    edge_high_m: float = 0.4
    thicken: int = 3
    min_area: int = 400
    connectivity: int = 4
    floor_deg: float | None = 25.0
    tilt_deg: float = 0.0
    merge_m: float | None = None
    merge_px: int = 4
    merge_min_area: int = 50
    jump_m: float | None = 0.2
    floor_band_m: float | None = 0.05
    attach_m: float | None = 0.2
    attach_gap_m: float = 0.35
    attach_min_area: int = 20
    attach_max_area: int = 200

    def __post_init__(self) -> None:
        for name in ("edge_low_m", "edge_high_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 100:
                raise ValueError(f"{name} must be a number of metres in (0, 100), got {value!r}")
        if self.edge_low_m > self.edge_high_m:
            raise ValueError(f"edge_low_m ({self.edge_low_m}) must be <= edge_high_m ({self.edge_high_m})")
        if not isinstance(self.thicken, int) or self.thicken < 1 or self.thicken % 2 == 0:
            raise ValueError(f"thicken must be an odd integer >= 1, got {self.thicken!r}")
        if not isinstance(self.min_area, int) or self.min_area < 1:
            raise ValueError(f"min_area must be an integer >= 1, got {self.min_area!r}")
        if self.connectivity not in (4, 8):
            raise ValueError(f"connectivity must be 4 or 8, got {self.connectivity!r}")
        if self.floor_deg is not None and (isinstance(self.floor_deg, bool) or not isinstance(self.floor_deg, int | float)
                                           or not 0 < self.floor_deg < 90):
            raise ValueError(f"floor_deg must be None or degrees in (0, 90), got {self.floor_deg!r}")
        if self.merge_m is not None and (isinstance(self.merge_m, bool) or not isinstance(self.merge_m, int | float)
                                         or not 0 < self.merge_m < 100):
            raise ValueError(f"merge_m must be None or metres in (0, 100), got {self.merge_m!r}")
        if not isinstance(self.merge_px, int) or not 1 <= self.merge_px <= 32:
            raise ValueError(f"merge_px must be an integer in 1..32, got {self.merge_px!r}")
        if not isinstance(self.merge_min_area, int) or self.merge_min_area < 1:
            raise ValueError(f"merge_min_area must be an integer >= 1, got {self.merge_min_area!r}")
        if self.jump_m is not None and (isinstance(self.jump_m, bool) or not isinstance(self.jump_m, int | float)
                                        or not 0 < self.jump_m < 100):
            raise ValueError(f"jump_m must be None or metres in (0, 100), got {self.jump_m!r}")
        if self.floor_band_m is not None and (isinstance(self.floor_band_m, bool) or not isinstance(self.floor_band_m, int | float)
                                              or not 0 < self.floor_band_m < 2):
            raise ValueError(f"floor_band_m must be None or metres in (0, 2), got {self.floor_band_m!r}")
        if self.attach_m is not None and (isinstance(self.attach_m, bool) or not isinstance(self.attach_m, int | float)
                                          or not 0 < self.attach_m < 100):
            raise ValueError(f"attach_m must be None or metres in (0, 100), got {self.attach_m!r}")
        if isinstance(self.attach_gap_m, bool) or not isinstance(self.attach_gap_m, int | float) \
                or not 0 <= self.attach_gap_m < 100:
            raise ValueError(f"attach_gap_m must be metres in [0, 100), got {self.attach_gap_m!r}")
        if not isinstance(self.attach_min_area, int) or self.attach_min_area < 1:
            raise ValueError(f"attach_min_area must be an integer >= 1, got {self.attach_min_area!r}")
        if not isinstance(self.attach_max_area, int) or self.attach_max_area < self.attach_min_area:
            raise ValueError(f"attach_max_area must be an integer >= attach_min_area, got {self.attach_max_area!r}")
        if isinstance(self.tilt_deg, bool) or not isinstance(self.tilt_deg, int | float) or not -90 < self.tilt_deg < 90:
            raise ValueError(f"tilt_deg must be degrees in (-90, 90), got {self.tilt_deg!r}")

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any]) -> DetectionParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ValueError(f"unknown detection parameters {unknown}; known: {sorted(known)}")
        return cls(**mapping)


@dataclass(frozen=True, slots=True)
class Cluster:
    """One connected component (with the small ones joined to it, ``attach_m``). ``label`` is its
    value in :attr:`Detection.labels`."""

    bbox: tuple[int, int, int, int]
    area: int
    centroid_px: tuple[float, float]
    centroid_m: tuple[float, float, float]
    mask32: np.ndarray = field(repr=False)
    label: int = 0


@dataclass(frozen=True, slots=True)
class Detection:
    """The clusters of one frame. ``labels`` (H×W int32) is the connected-component image: a
    cluster's pixels (those of the small components joined to it included, ``attach_m``) hold its
    ``label``; 0 is edges and no-reading pixels, and the other components too small to be clusters
    keep labels of their own.

    ``lo``, ``hi`` (metres) and ``alpha`` (bytes per metre) are the frame's remap; ``stages`` holds the
    intermediate images (remapped, filled, edges, foreground) when asked for.
    """

    clusters: list[Cluster]
    labels: np.ndarray = field(repr=False)
    lo: float
    hi: float
    alpha: float
    stages: dict[str, np.ndarray] | None = field(default=None, repr=False)


def mask32(component: np.ndarray) -> np.ndarray:
    """A component's box-cropped boolean mask scaled to 32×32 (area average, ≥ half covered).

    Never empty for a non-empty component: a thin one keeps at least its best-covered cell.
    """
    src = component.view(np.uint8) * np.uint8(255) if component.dtype == bool else component
    small = cv2.resize(src, (MASK_SIZE, MASK_SIZE), interpolation=cv2.INTER_AREA)
    out = small >= 128
    if not out.any() and small.any():
        out.flat[int(np.argmax(small))] = True
    return out


def _remap(metres: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Bytes 1..255 over the frame's valid [lo, hi], 0 = no reading; returns (bytes, lo, hi, alpha)."""
    valid = np.isfinite(metres).view(np.uint8)
    if not valid.any():
        return np.zeros(metres.shape, np.uint8), 0.0, 0.0, 0.0
    lo, hi, _, _ = cv2.minMaxLoc(metres, mask=valid)
    alpha = 254.0 / (hi - lo) if hi > lo else 0.0
    # 1 + round((z − lo)·α), saturated to 0..255; the no-reading pixels are zeroed after
    remapped = cv2.convertScaleAbs(metres, alpha=alpha, beta=1.0 - lo * alpha)
    remapped *= valid
    return remapped, float(lo), float(hi), alpha


def propagate_bytes(image: np.ndarray) -> np.ndarray:
    """Ramey's directional propagation on a uint8 image whose 0 pixels are holes.

    Each hole takes its row's nearest non-zero value to the left; holes before a row's first value
    take the nearest to the right; rows without a value stay 0. The same result as
    ``depth_codecs.holes.propagate(image, hole=0)``, computed per run of holes (about a tenth of a
    Kinect frame's pixels) rather than per pixel.
    """
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ValueError(f"expected a 2-D uint8 image, got {image.dtype} of shape {image.shape}")
    width = image.shape[1]
    flat = image.ravel()
    out = image.copy()
    holes = np.flatnonzero(flat == 0)
    if holes.size == 0:
        return out
    # a run of holes starts after a value or at a row's first column
    breaks = np.diff(holes, prepend=-2) != 1
    breaks[np.searchsorted(holes, np.flatnonzero(image[:, 0] == 0) * width)] = True
    starts = np.flatnonzero(breaks)
    ends = np.append(starts[1:], holes.size)
    first, last = holes[starts], holes[ends - 1]
    value = flat[first - 1]  # the pixel left of each run (wrong for runs at a row's start: below)
    lead = np.flatnonzero(first % width == 0)
    if lead.size:
        after = last[lead]
        value[lead] = np.where(after % width == width - 1, 0, flat[np.minimum(after + 1, flat.size - 1)])
    out.ravel()[holes] = np.repeat(value, ends - starts)
    return out


def detect(metres: np.ndarray, intrinsics: Intrinsics, params: DetectionParams | None = None, *,
           keep_stages: bool = False, timings: dict[str, float] | None = None) -> Detection:
    """The clusters of one depth frame.

    Args:
        metres: H×W float32 depth in metres, NaN (or ±inf) = no reading.
        intrinsics: for the clusters' 3-D centroids.
        params: the detection parameters (defaults: :class:`DetectionParams`).
        keep_stages: also return the intermediate images (for overlays and debugging).
        timings: if given, each stage's seconds are added to it under the keys of :data:`STAGES`
            (for ``kinectd bench perception``).

    Raises:
        ValueError: not a 2-D float array.
    """
    params = params or DetectionParams()
    if metres.ndim != 2 or metres.dtype.kind != "f":
        raise ValueError(f"metres must be a 2-D float array, got {metres.dtype} of shape {metres.shape}")
    clock = _StageClock(timings)
    metres = np.asarray(metres, dtype=np.float32)
    remapped, lo, hi, alpha = _remap(metres)
    clock.lap("remap")
    filled = propagate_bytes(remapped)
    clock.lap("holes")
    gain = SOBEL_STEP_GAIN * alpha
    edges = cv2.Canny(filled, gain * params.edge_low_m, gain * params.edge_high_m, L2gradient=True)
    if params.jump_m is not None and alpha > 0:
        edges = edges | _jumps(filled, alpha * params.jump_m)
    clock.lap("edges")
    kept = cv2.bitwise_not(edges)
    if params.thicken > 1:
        kept = cv2.erode(kept, np.ones((params.thicken, params.thicken), np.uint8))
    foreground = cv2.min(kept, remapped)  # 0 on (thick) edges and on no-reading pixels
    clock.lap("foreground")
    floor = None
    if params.floor_deg is not None:
        floor = horizontal_surfaces(metres, intrinsics, params.floor_deg, params.tilt_deg)
        clock.lap("horizontal")
        background = floor.view(np.uint8)  # 0/1, and stays a valid bool image
        if params.floor_band_m is not None:
            band = floor_band(metres, floor, intrinsics, params.floor_band_m, params.tilt_deg)
            if band is not None:
                cv2.bitwise_or(background, 1, dst=background, mask=band.view(np.uint8))
        cv2.bitwise_and(foreground, 0, dst=foreground, mask=background)
        clock.lap("floor_band")
    labels, stats, centroids, runs = _components(foreground, params.connectivity)
    if params.attach_m is not None:
        stats, centroids = _attach(labels, stats, centroids, runs, metres, intrinsics, params)
    if params.merge_m is not None:
        labels, stats, centroids = _merge(labels, stats, centroids, metres, params)
    clock.lap("components")
    keep = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= params.min_area)
    keep = keep[keep > 0]  # component 0 is the background (edges and no-reading pixels)
    clusters = [_describe(int(k), stats[k], centroids[k], labels, metres, intrinsics) for k in keep]
    clock.lap("describe")
    stages = None
    if keep_stages:
        stages = {"remapped": remapped, "filled": filled, "edges": edges, "foreground": foreground}
        if floor is not None:
            stages["floor"] = floor
    return Detection(clusters, labels, lo, hi, alpha, stages)


#: the stages :func:`detect` times, in order
STAGES = ("remap", "holes", "edges", "foreground", "horizontal", "floor_band", "components", "describe")


class _StageClock:
    """Adds each stage's seconds to a dict; does nothing without one."""

    __slots__ = ("_last", "_timings")

    def __init__(self, timings: dict[str, float] | None) -> None:
        self._timings = timings
        self._last = time.perf_counter() if timings is not None else 0.0

    def lap(self, stage: str) -> None:
        if self._timings is not None:
            now = time.perf_counter()
            self._timings[stage] = self._timings.get(stage, 0.0) + now - self._last
            self._last = now


def components(foreground: np.ndarray, connectivity: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The connected components of a uint8 image's non-zero pixels: (labels, stats, centroids) as
    ``cv2.connectedComponentsWithStats`` gives them (int32 labels, 0 = background; a label without
    pixels has a zero stats row), in about three quarters of its time.

    OpenCV's statistics pass visits every pixel. Side by side in a row, two pixels are connected in
    either connectivity, so a row's label changes exactly where foreground and background alternate;
    the statistics are summed over those runs (a few thousand a frame) instead.
    """
    labels, stats, centroids, _ = _components(foreground, connectivity)
    return labels, stats, centroids


class _Runs:
    """A label image's runs: each row's stretches of one label, in row order (flat ``start``,
    ``length``, ``label``)."""

    __slots__ = ("label", "length", "start")

    def __init__(self, start: np.ndarray, length: np.ndarray, label: np.ndarray) -> None:
        self.start, self.length, self.label = start, length, label

    def sums(self, image: np.ndarray, count: int) -> np.ndarray:
        """Each label's sum of ``image`` (same shape as the labels) over its pixels."""
        return np.bincount(self.label, weights=np.add.reduceat(image.ravel(), self.start), minlength=count)

    def relabel(self, labels: np.ndarray, new: np.ndarray) -> None:
        """Give every pixel of label k the label ``new[k]``, in place, touching only the runs that change."""
        moved = np.flatnonzero(new[self.label] != self.label)
        if moved.size == 0:
            return
        start, length = self.start[moved], self.length[moved]
        offsets = np.cumsum(length) - length  # where each run's pixels begin in the list of all moved pixels
        pixels = np.arange(int(length.sum())) + np.repeat(start - offsets, length)
        labels.ravel()[pixels] = np.repeat(new[self.label[moved]], length)


def _components(foreground: np.ndarray, connectivity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Runs]:
    count, labels = cv2.connectedComponents(foreground, connectivity=connectivity, ltype=cv2.CV_32S)
    height, width = labels.shape
    inside = cv2.compare(foreground, 0, cv2.CMP_GT)
    change = np.empty((height, width), np.uint8)
    change[:, 0] = 255
    cv2.compare(inside[:, 1:], inside[:, :-1], cv2.CMP_NE, dst=change[:, 1:])
    xy = cv2.findNonZero(change).reshape(-1, 2).astype(np.int64)  # each run's first pixel, in row order
    x0, row = xy[:, 0], xy[:, 1]
    start = row * width + x0
    length = np.diff(start, append=height * width)
    x1 = x0 + length
    label = labels[row, x0]
    area = np.bincount(label, weights=length, minlength=count)
    left, top = np.full(count, width, np.int64), np.full(count, height, np.int64)
    right, bottom = np.zeros(count, np.int64), np.zeros(count, np.int64)
    np.minimum.at(left, label, x0)
    np.maximum.at(right, label, x1)
    np.minimum.at(top, label, row)
    np.maximum.at(bottom, label, row + 1)
    stats = np.empty((count, 5), np.int32)
    stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP] = left, top
    stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT] = right - left, bottom - top
    stats[:, cv2.CC_STAT_AREA] = area
    stats[area == 0] = 0
    centroids = np.empty((count, 2))
    with np.errstate(invalid="ignore", divide="ignore"):  # a label without pixels: NaN, as OpenCV's
        centroids[:, 0] = np.bincount(label, weights=length * (x0 + x1 - 1) / 2, minlength=count) / area
        centroids[:, 1] = np.bincount(label, weights=length * row, minlength=count) / area
    return labels, stats, centroids, _Runs(start, length, label)


def _jumps(filled: np.ndarray, step: float) -> np.ndarray:
    """255 on both pixels of every horizontal or vertical neighbour pair whose bytes differ by more
    than ``step``."""
    dx = cv2.compare(cv2.absdiff(filled[:, 1:], filled[:, :-1]), step, cv2.CMP_GT)  # 255 where it jumps
    dy = cv2.compare(cv2.absdiff(filled[1:], filled[:-1]), step, cv2.CMP_GT)
    out = np.zeros(filled.shape, np.uint8)
    out[:, 1:] = dx
    out[:, :-1] |= dx
    out[1:] |= dy
    out[:-1] |= dy
    return out


def _merge(labels: np.ndarray, stats: np.ndarray, centroids: np.ndarray, metres: np.ndarray,
           params: DetectionParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join components that face each other across an edge at nearly the same depth.

    Two components are neighbours where a pixel of one has a pixel of the other within
    ``merge_px`` (a square window); along those border pixels each side's mean
    depth is taken, and the pair is joined when the two means differ by less than ``merge_m``.
    Returns the labels (a joined group carries its smallest label; the others' stats rows become
    empty) and the stats and centroids of the groups.
    """
    count = len(stats)
    if count < 3 or count > 65535:  # nothing to join, or too many for 16-bit labels
        return labels, stats, centroids
    usable = stats[:, cv2.CC_STAT_AREA] >= params.merge_min_area
    usable[0] = False
    lut = np.where(usable, np.arange(count), 0).astype(np.uint16)
    lab = lut[labels]
    kernel = np.ones((2 * params.merge_px + 1, 2 * params.merge_px + 1), np.uint8)
    high = cv2.dilate(lab, kernel)
    low = cv2.erode(np.where(lab == 0, np.uint16(65535), lab), kernel)
    inside = lab > 0
    a_parts, b_parts, z_parts = [], [], []
    for other in (high, low):
        border = inside & (other != lab) & (other != 65535)
        a_parts.append(lab[border].astype(np.int64))
        b_parts.append(other[border].astype(np.int64))
        z_parts.append(metres[border])
    a, b, z = np.concatenate(a_parts), np.concatenate(b_parts), np.concatenate(z_parts).astype(np.float64)
    if a.size == 0:
        return labels, stats, centroids
    keys, inverse = np.unique(a * 65536 + b, return_inverse=True)
    sums = np.bincount(inverse, z, minlength=keys.size)
    counts = np.bincount(inverse, minlength=keys.size)
    side = {int(k): (s / c, c) for k, s, c in zip(keys, sums, counts)}
    parent = list(range(count))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    joined = False
    for key, (za, ca) in side.items():
        i, j = divmod(key, 65536)
        if i > j:
            continue
        zb, cb = side.get(j * 65536 + i, (None, 0))
        if zb is None or min(ca, cb) < 3 or abs(za - zb) >= params.merge_m:
            continue
        ri, rj = root(i), root(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
            joined = True
    if not joined:
        return labels, stats, centroids
    roots = np.array([root(i) for i in range(count)], dtype=np.int32)
    return (roots[labels], *_regroup(stats, centroids, roots))


def _regroup(stats: np.ndarray, centroids: np.ndarray, roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stats and centroids of groups of components, each component in group ``roots[k]`` (a
    label of the group); the rows of labels no longer used become empty."""
    count = len(stats)
    area = stats[:, cv2.CC_STAT_AREA].astype(np.int64)
    x0, y0 = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    x1, y1 = x0 + stats[:, cv2.CC_STAT_WIDTH], y0 + stats[:, cv2.CC_STAT_HEIGHT]
    out = np.zeros_like(stats)
    out[:, cv2.CC_STAT_LEFT], out[:, cv2.CC_STAT_TOP] = np.iinfo(np.int32).max, np.iinfo(np.int32).max
    np.minimum.at(out[:, cv2.CC_STAT_LEFT], roots, x0)
    np.minimum.at(out[:, cv2.CC_STAT_TOP], roots, y0)
    right, bottom = np.zeros(count, np.int64), np.zeros(count, np.int64)
    np.maximum.at(right, roots, x1)
    np.maximum.at(bottom, roots, y1)
    total = np.bincount(roots, area, minlength=count)
    merged_centroids = np.zeros_like(centroids)
    for axis in (0, 1):
        merged_centroids[:, axis] = np.bincount(roots, area * np.nan_to_num(centroids[:, axis]), minlength=count) / np.maximum(total, 1)
    has = total > 0
    out[has, cv2.CC_STAT_WIDTH] = right[has] - out[has, cv2.CC_STAT_LEFT]
    out[has, cv2.CC_STAT_HEIGHT] = bottom[has] - out[has, cv2.CC_STAT_TOP]
    out[:, cv2.CC_STAT_AREA] = total
    out[~has, :] = 0
    return out, merged_centroids


def _attach(labels: np.ndarray, stats: np.ndarray, centroids: np.ndarray, runs: _Runs, metres: np.ndarray,
            intrinsics: Intrinsics, params: DetectionParams) -> tuple[np.ndarray, np.ndarray]:
    """Small components (``attach_min_area`` to ``attach_max_area``) join the cluster nearest in
    depth whose box comes within ``attach_gap_m`` of theirs (at the cluster's depth) and whose mean
    depth is within ``attach_m`` of theirs. Relabels ``labels`` in place; returns the new stats and
    centroids."""
    count = len(stats)
    area = stats[:, cv2.CC_STAT_AREA]
    big = np.flatnonzero(area >= params.min_area)
    big = big[big > 0]
    small = np.flatnonzero((area >= params.attach_min_area) & (area < min(params.min_area, params.attach_max_area)))
    small = small[small > 0]
    if big.size == 0 or small.size == 0:
        return stats, centroids
    with np.errstate(invalid="ignore"):  # the background's runs hold no-reading pixels: NaN
        z = runs.sums(metres, count) / np.maximum(area, 1)
    x0, y0 = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    x1, y1 = x0 + stats[:, cv2.CC_STAT_WIDTH], y0 + stats[:, cv2.CC_STAT_HEIGHT]
    s, b = small[:, None], big[None, :]
    gap = np.maximum(np.maximum(x0[b] - x1[s], x0[s] - x1[b]), np.maximum(y0[b] - y1[s], y0[s] - y1[b]))
    gap_m = np.maximum(gap, 0) * z[b] / intrinsics.fx
    dz = np.abs(z[s] - z[b])
    dz[(gap_m > params.attach_gap_m) | (dz > params.attach_m)] = np.inf
    best = np.argmin(dz, axis=1)
    joins = np.isfinite(dz[np.arange(small.size), best])
    if not joins.any():
        return stats, centroids
    roots = np.arange(count, dtype=np.int32)
    roots[small[joins]] = big[best[joins]]
    runs.relabel(labels, roots)
    return _regroup(stats, centroids, roots)


def horizontal_surfaces(metres: np.ndarray, intrinsics: Intrinsics, max_deg: float, tilt_deg: float = 0.0) -> np.ndarray:
    """True where the surface normal is within ``max_deg`` of the vertical (floors, tops of things).

    With P = z·((u − cx)/fx, (v − cy)/fy, 1) and fx = fy = f, the normal P_u × P_v is proportional
    to (−f z_u, −f z_v, z_u (u − cx) + z_v (v − cy) + z); z_u, z_v from 5×5 Sobel filters. The
    vertical in camera coordinates (y down) is (0, −cos t, sin t) for a pitch t. No-reading pixels
    and their neighbours (NaN gradients) are never horizontal.
    """
    h, w = metres.shape
    f = np.float32(-0.5 * (intrinsics.fx + intrinsics.fy))
    zu = cv2.Sobel(metres, cv2.CV_32F, 1, 0, ksize=5, scale=1.0 / 128.0)  # 5×5 Sobel gain for a unit slope
    zv = cv2.Sobel(metres, cv2.CV_32F, 0, 1, ksize=5, scale=1.0 / 128.0)
    du = np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)
    dv = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy))[:, None]
    t = np.radians(tilt_deg)
    up_y, up_z = np.float32(-np.cos(t)), np.float32(np.sin(t))
    cos2 = np.float32(np.cos(np.radians(max_deg)) ** 2)
    flat = np.empty((h, w), bool)
    # in strips of rows, in place into five strip buffers: a third of the time of whole-image temporaries
    rows = min(h, STRIP_ROWS)
    nx, ny, nz, along, scratch = (np.empty((rows, w), np.float32) for _ in range(5))
    with np.errstate(invalid="ignore"):
        for r0 in range(0, h, rows):
            r1 = min(h, r0 + rows)
            x, y, z, a, s = nx[:r1 - r0], ny[:r1 - r0], nz[:r1 - r0], along[:r1 - r0], scratch[:r1 - r0]
            np.multiply(zu[r0:r1], f, out=x)
            np.multiply(zv[r0:r1], f, out=y)
            np.multiply(zu[r0:r1], du, out=z)
            np.multiply(zv[r0:r1], dv[r0:r1], out=s)
            z += s
            z += metres[r0:r1]
            if tilt_deg != 0:
                np.multiply(y, up_y, out=a)
                np.multiply(z, up_z, out=s)
                a += s
                a *= a
            np.multiply(x, x, out=x)  # |n|² = nx² + ny² + nz², times cos²
            np.multiply(y, y, out=y)
            if tilt_deg == 0:
                a = y  # along the vertical: −ny, squared
            x += y
            np.multiply(z, z, out=z)
            x += z
            x *= cos2
            np.greater_equal(a, x, out=flat[r0:r1])
    # the 5×5 filters see a mirrored border: the outer two rows and columns copy their inner neighbour
    flat[:2], flat[-2:] = flat[2], flat[-3]
    flat[:, :2], flat[:, -2:] = flat[:, 2:3], flat[:, -3:-2]
    return flat


def floor_band(metres: np.ndarray, flat: np.ndarray, intrinsics: Intrinsics, band_m: float,
               tilt_deg: float = 0.0) -> np.ndarray | None:
    """True where a point lies less than ``band_m`` above the floor (or at most ``FLOOR_BELOW_M``
    below it, the sensor's noise); None when no floor is seen.

    The floor is the lowest horizontal surface (of ``flat``, heights along the vertical of
    ``tilt_deg``, in 2 cm bins) holding at least a fifth as many pixels as the fullest bin; a plane
    is fitted to its points (so the camera's true pitch does not matter within the flat test's
    tolerance), and each point's distance to it is measured. A surface with more than
    ``FLOOR_UNDER_SHARE`` of the image's points over ``FLOOR_BELOW_M`` below it is not a floor
    (a desk, with the floor out of view): None.
    """
    h, w = metres.shape
    t = np.radians(tilt_deg)
    v = ((np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy))[:, None]
    u = ((np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx))[None, :]
    s = FLOOR_SAMPLE  # the floor is found on every s-th row and column
    found = cv2.findNonZero(np.ascontiguousarray(flat[::s, ::s]).view(np.uint8))
    if found is None:
        return None
    xs, ys = found.reshape(-1, 2).T * s
    z = metres[ys, xs]
    good = np.isfinite(z)
    ys, xs, z = ys[good], xs[good], z[good]
    if z.size < FLOOR_MIN_PIXELS / (s * s):
        return None
    height = z * (v[ys, 0] * np.float32(-np.cos(t)) + np.float32(np.sin(t)))  # up, metres
    lowest = float(height.min())
    counts = np.bincount(np.minimum(((height - lowest) / FLOOR_BIN_M).astype(np.int64), 500))
    first = int(np.argmax(counts >= max(0.2 * counts.max(), FLOOR_MIN_PIXELS / (4 * s * s))))
    level = lowest + FLOOR_BIN_M * (first + 0.5)
    on = np.abs(height - level) < FLOOR_SLAB_M
    count = int(np.count_nonzero(on))
    if count < FLOOR_MIN_PIXELS / (4 * s * s):
        return None
    step = max(1, count // FLOOR_FIT_POINTS)
    zs = z[on][::step].astype(np.float64)
    points = np.stack([zs * u[0, xs[on][::step]], zs * v[ys[on][::step], 0], zs], axis=1)
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    offset = float(normal @ centre)
    if offset > 0:  # the camera (the origin) on the positive side: points above the floor are > 0
        normal, offset = -normal, -offset
    # A point's height is z·g − offset, g the plane's normal along its pixel's ray (linear in u, v),
    # and −offset the camera's height. Where g ≥ 0 the ray rises from the camera: no point on it is
    # in the band, or under the floor. So only the rows where g < 0 somewhere are computed.
    nu, nv, nz = (np.float32(c) for c in normal)
    lowest_g = np.minimum(nu * u[0, 0], nu * u[0, -1]) + nv * v[:, 0] + nz
    rows = np.flatnonzero(lowest_g < ROW_SKIP_MARGIN) if -offset > band_m else np.arange(h)
    band = np.zeros((h, w), bool)
    if rows.size == 0:
        return band
    r0, r1 = int(rows[0]), int(rows[-1]) + 1  # one run of rows: g is linear in v
    height_m = (nu * u + nv * v[r0:r1]) + nz
    height_m *= metres[r0:r1]
    height_m -= np.float32(offset)  # every point's height above the plane
    # a floor has nothing under it: with the floor out of view the lowest surface may be a desk, and
    # a band at its height would cut through the cabinet beside it and the chair under it
    grid = height_m[(-r0) % s::s, ::s]  # the rows of the full image's every s-th
    with np.errstate(invalid="ignore"):
        if np.count_nonzero(grid < -FLOOR_BELOW_M) > FLOOR_UNDER_SHARE * np.count_nonzero(np.isfinite(metres[::s, ::s])):
            return None
        np.less(height_m, band_m, out=band[r0:r1])
        band[r0:r1] &= height_m > -FLOOR_BELOW_M
        return band


def _describe(k: int, stat: np.ndarray, centroid: np.ndarray, labels: np.ndarray, metres: np.ndarray,
              intrinsics: Intrinsics) -> Cluster:
    """Box, area, pixel and 3-D centroids and mask of component ``k`` (all its pixels have a reading)."""
    x0, y0 = int(stat[cv2.CC_STAT_LEFT]), int(stat[cv2.CC_STAT_TOP])
    x1, y1 = x0 + int(stat[cv2.CC_STAT_WIDTH]), y0 + int(stat[cv2.CC_STAT_HEIGHT])
    component = cv2.compare(labels[y0:y1, x0:x1], k, cv2.CMP_EQ)  # 255 on the component
    n = float(stat[cv2.CC_STAT_AREA])
    # Σ z, Σ z·u, Σ z·v over the component from its depth's column and row sums; then the mean of
    # x = z (u − cx) / fx is (Σ z·u − cx Σ z) / (fx n), and likewise for y
    z = np.zeros(component.shape, np.float32)
    cv2.copyTo(metres[y0:y1, x0:x1], component, z)
    columns = cv2.reduce(z, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F)[0]
    rows = cv2.reduce(z, 1, cv2.REDUCE_SUM, dtype=cv2.CV_64F)[:, 0]
    sum_z = float(columns.sum())
    sum_zu = float(columns @ np.arange(x0, x1, dtype=np.float64))
    sum_zv = float(rows @ np.arange(y0, y1, dtype=np.float64))
    return Cluster(
        bbox=(x0, y0, x1, y1), area=int(n),
        centroid_px=(float(centroid[0]), float(centroid[1])),
        centroid_m=((sum_zu - intrinsics.cx * sum_z) / (intrinsics.fx * n),
                    (sum_zv - intrinsics.cy * sum_z) / (intrinsics.fy * n), sum_z / n),
        mask32=mask32(component), label=k,
    )
