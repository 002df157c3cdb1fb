"""The four units a frame can be in, their wire ids, and the checks and maps that go with them.

=============  ========  =====================  ==============================================
units          dtype     no reading             values
=============  ========  =====================  ==============================================
``disparity``  uint16    2047                   raw 11-bit Kinect disparity, 0..2047
``mm``         uint16    0                      millimetres, 0..65535
``m``          float32   NaN (and ±inf)         metres; float64 input is converted to float32
``ir10``       uint16    (none)                 10-bit IR, 0..1023
=============  ========  =====================  ==============================================

The lossless integer codecs work on a "zero = none" image (:func:`to_zero_none`): ``mm`` and ``ir10``
as they are, ``disparity`` mapped bijectively (2047 → 0, v → v + 1) so that every codec that treats 0
specially (RVL's zero runs, kdz's mask) sees holes as 0.
"""

from __future__ import annotations

import numpy as np

from .errors import EncodeError

__all__ = [
    "DISPARITY_NONE",
    "MAX_SIDE",
    "UNITS",
    "UNIT_IDS",
    "check_array",
    "from_zero_none",
    "to_zero_none",
    "valid_mask",
]

MAX_SIDE = 4096  # width and height cap, on both sides of the wire
DISPARITY_NONE = 2047
IR10_MAX = 1023

#: units name → wire id (container byte 9); ids are never reused
UNIT_IDS: dict[str, int] = {"disparity": 1, "mm": 2, "m": 3, "ir10": 4}
UNITS: tuple[str, ...] = tuple(UNIT_IDS)

#: the largest value an integer unit can hold (checked on encode and on decode)
MAX_VALUE: dict[str, int] = {"disparity": DISPARITY_NONE, "mm": 65535, "ir10": IR10_MAX}


def check_array(array: object, units: str | None, accepted: frozenset[str], codec: str) -> tuple[np.ndarray, str]:
    """Validate an array for ``codec``: 2-D, 1..4096 per side, the dtype and value range its units need.

    Returns the array as a C-contiguous little-endian array (float64 metres become float32) and the
    units (``"m"`` when ``units`` is None and the array is float).

    Raises:
        EncodeError: naming what was expected.
    """
    if not isinstance(array, np.ndarray):
        raise EncodeError(f"expected a numpy array, got {type(array).__name__}")
    if array.ndim != 2:
        raise EncodeError(f"expected a 2-D (height, width) array, got shape {array.shape}")
    h, w = array.shape
    if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE):
        raise EncodeError(f"width and height must be 1..{MAX_SIDE}, got {w}×{h}")
    if array.dtype.kind == "f":
        if units not in (None, "m"):
            raise EncodeError(f"float arrays are metres (units 'm'), got units {units!r}")
        if array.dtype not in (np.float32, np.float64):
            raise EncodeError(f"metres must be float32 or float64, got {array.dtype}")
        units = "m"
        array = np.ascontiguousarray(array, dtype="<f4")
    elif array.dtype.kind in "ui":
        if units is None:
            raise EncodeError(f"units are required for integer arrays: one of {[u for u in UNITS if u != 'm']}")
        if units not in MAX_VALUE:
            raise EncodeError(f"units must be one of {list(UNITS)} ('m' needs a float array), got {units!r}")
        if array.dtype != np.uint16:
            raise EncodeError(f"units {units!r} need a uint16 array, got {array.dtype}")
        array = np.ascontiguousarray(array, dtype="<u2")
        top = int(array.max())
        if top > MAX_VALUE[units]:
            raise EncodeError(f"units {units!r} hold 0..{MAX_VALUE[units]}, got a value {top}")
    else:
        raise EncodeError(f"expected a uint16 or float array, got {array.dtype}")
    if units not in accepted:
        raise EncodeError(f"codec {codec!r} accepts units {sorted(accepted)}, got {units!r}")
    return array, units


def valid_mask(array: np.ndarray, units: str) -> np.ndarray:
    """True where a pixel holds a reading."""
    if units == "m":
        return np.isfinite(array)
    if units == "disparity":
        return array != DISPARITY_NONE
    if units == "mm":
        return array != 0
    return np.ones(array.shape, dtype=bool)


def to_zero_none(array: np.ndarray, units: str) -> np.ndarray:
    """uint16 image in which 0 means "none" (disparity: 2047 → 0, v → v + 1; others unchanged)."""
    if units != "disparity":
        return array
    out = array + np.uint16(1)
    out[array == DISPARITY_NONE] = 0
    return out


def from_zero_none(array: np.ndarray, units: str) -> np.ndarray:
    """Inverse of :func:`to_zero_none` (the caller has checked disparity values are ≤ 2048)."""
    if units != "disparity":
        return array
    out = array - np.uint16(1)
    out[array == 0] = DISPARITY_NONE
    return out
