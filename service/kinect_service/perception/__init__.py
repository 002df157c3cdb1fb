"""Perception on depth arrays: Ramey et al.'s cluster detection and tracking (pure numpy/OpenCV, no Zenoh).

* :mod:`.clusters` — detection: remap to bytes, hole propagation, Canny with thresholds in metres,
  thickened edges, connected components; each cluster's box, area, centroids and 32×32 mask;
* :mod:`.payload` — the ``kinect/<dev>/clusters`` JSON and its parsing (what the tracker is fed);
* :mod:`.hausdorff` — the modified Hausdorff distance d22;
* :mod:`.tracking` — objects, the rough and accurate comparators, age weighting, target selection;
* :mod:`.frames` — decoded frames in any depth units → metres.

:func:`clusters_process` is what ``kinectd worker clusters`` runs per frame.
"""

from __future__ import annotations

from typing import Any

import depth_codecs
from kinect_driver.depth import Calibration

from .clusters import Cluster, Detection, DetectionParams, Intrinsics, detect
from .frames import DepthConverter, calibration_from_json
from .payload import Observation, PayloadError, clusters_json, parse_clusters
from .tracking import FrameTracks, SelectionError, Tracker, TrackingParams

__all__ = [
    "Cluster",
    "ClustersProcess",
    "Detection",
    "DetectionParams",
    "FrameTracks",
    "Intrinsics",
    "Observation",
    "PayloadError",
    "SelectionError",
    "Tracker",
    "TrackingParams",
    "clusters_process",
    "detect",
    "parse_clusters",
]


class CalibrationMissingError(RuntimeError):
    """A frame arrived before the device's calibration was set."""


class ClustersProcess:
    """``process(frame) -> {"clusters": [...]}`` for the worker framework.

    The calibration (for disparity → metres and the intrinsics of the 3-D centroids) comes from the
    service: the worker calls :meth:`set_calibration` with the ``kinect/<dev>/calibration`` JSON
    before it takes frames. Built with one, it is ready at once (evaluation, tests).
    """

    def __init__(self, calibration: Calibration | dict[str, Any] | None = None,
                 params: DetectionParams | None = None) -> None:
        self.params = params or DetectionParams()
        self._converter: DepthConverter | None = None
        self._intrinsics: Intrinsics | None = None
        self.last: Detection | None = None  # the last frame's detection (labels, for overlays)
        if calibration is not None:
            self.set_calibration(calibration)

    def set_calibration(self, calibration: Calibration | dict[str, Any]) -> None:
        """Raises ValueError for a JSON dict that is not a calibration."""
        if isinstance(calibration, dict):
            calibration = calibration_from_json(calibration)
        self._converter = DepthConverter(calibration)
        self._intrinsics = Intrinsics.from_calibration(calibration)

    @property
    def calibration(self) -> Calibration | None:
        return None if self._converter is None else self._converter.calibration

    def detect(self, frame: depth_codecs.Decoded) -> Detection:
        """Raises CalibrationMissingError before :meth:`set_calibration`, ValueError for non-depth units."""
        if self._converter is None or self._intrinsics is None:
            raise CalibrationMissingError("the clusters worker has no calibration yet")
        self.last = detect(self._converter.metres(frame.array, frame.units), self._intrinsics, self.params)
        return self.last

    def __call__(self, frame: depth_codecs.Decoded) -> dict[str, Any]:
        return clusters_json(self.detect(frame).clusters)


def clusters_process(calibration: Calibration | dict[str, Any] | None = None,
                     params: DetectionParams | None = None) -> ClustersProcess:
    """The clusters worker's ``process``; the worker sets the calibration when it has none."""
    return ClustersProcess(calibration, params)
