"""Decoded depth frames (any of the codecs' depth units) as float32 metres, NaN = no reading."""

from __future__ import annotations

from typing import Any

import numpy as np

from kinect_driver.depth import Calibration

__all__ = ["DepthConverter", "calibration_from_json"]

MM_PER_M = 1000.0


def calibration_from_json(data: dict[str, Any]) -> Calibration:
    """A :class:`Calibration` from the service's ``kinect/<dev>/calibration`` JSON (``v`` ignored).

    Raises:
        ValueError: unknown keys (naming them) or values that do not make a calibration.
    """
    fields = {k: v for k, v in data.items() if k != "v"}
    try:
        return Calibration.from_dict(fields)
    except TypeError as err:
        raise ValueError(f"not a calibration: {err}") from err


class DepthConverter:
    """Depth arrays in ``"disparity"``, ``"mm"`` or ``"m"`` units → float32 metres (NaN = none).

    Disparity goes through the calibration's raw → mm table, mm through a 65 536-entry table: one
    gather per frame either way.
    """

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        table = calibration.raw_to_mm_table.astype(np.float32) / np.float32(MM_PER_M)
        table[calibration.raw_to_mm_table == 0] = np.nan
        self._disparity = table
        self._mm: np.ndarray | None = None

    def metres(self, array: np.ndarray, units: str) -> np.ndarray:
        """Raises ValueError for units that are not depth (``"ir10"``) or an array that does not fit them."""
        if units == "m":
            if array.dtype.kind != "f":
                raise ValueError(f'"m" depth must be a float array, got {array.dtype}')
            return np.asarray(array, dtype=np.float32)
        if array.dtype != np.uint16:
            raise ValueError(f"{units!r} depth must be uint16, got {array.dtype}")
        if units == "disparity":
            return self._disparity.take(array, mode="clip")  # values above 2047 read as none
        if units == "mm":
            if self._mm is None:
                mm = np.arange(65536, dtype=np.float32) / np.float32(MM_PER_M)
                mm[0] = np.nan
                self._mm = mm
            return self._mm[array]
        raise ValueError(f'clusters need depth in "disparity", "mm" or "m" units, got {units!r}')
