"""Depth calibration: raw 11-bit disparity ↔ millimetres, intrinsics and 3-D points.

The camera reports its zero-plane geometry (GET_FIXED_PARAMS) and a constant shift (ALGORITHM_PARAMS
0x00) at open; libfreenect's table method turns them into a 2048-entry raw → mm table
(``reference/kinect-v1-usb.md`` §5.1–5.4). Without device data the OpenNI2 defaults stand in
(:data:`DEFAULT_CALIBRATION`), which is the usual "constant formula".
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np

from .errors import ProtocolError

__all__ = [
    "DEFAULT_CALIBRATION",
    "REGISTRATION_FIELDS",
    "Calibration",
    "Intrinsics",
    "depth_to_points",
    "parse_const_shift",
    "parse_fixed_params",
    "parse_padding",
    "parse_registration",
    "raw_to_mm",
]

MAX_MM = 10_000  # libfreenect's DEPTH_MM ceiling; beyond it the formula is past its useful range
NO_READING_RAW = 2047

#: the 29 int32 words of the ALGORITHM_PARAMS 0x40 reply, in order (§5.1)
REGISTRATION_FIELDS = (
    "dx_center", "ax", "bx", "cx", "dx", "dx_start", "ay", "by", "cy", "dy", "dy_start",
    "dx_beta_start", "dy_beta_start", "rollout_blank", "rollout_size", "dx_beta_inc", "dy_beta_inc",
    "dxdx_start", "dxdy_start", "dydx_start", "dydy_start", "dxdxdx_start", "dydxdx_start",
    "dxdxdy_start", "dydxdy_start", "back_comp1", "dydydx_start", "back_comp2", "dydydy_start",
)  # fmt: skip


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the 640x480 depth image, in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480


@dataclass(frozen=True)
class Calibration:
    """The camera's depth parameters as read at open (JSON-serialisable with :meth:`to_dict`).

    Units as the device reports them: ``dcmos_emitter_dist`` and ``dcmos_rcmos_dist`` in cm,
    ``reference_distance`` (the zero plane) in cm-scale units such that 10 × it is millimetres (120 →
    1200 mm), ``reference_pixel_size`` in mm per pixel of the 1280-wide sensor.
    """

    dcmos_emitter_dist: float = 7.5
    dcmos_rcmos_dist: float = 2.4
    reference_distance: float = 120.0
    reference_pixel_size: float = 0.1052
    const_shift: int = 200
    pad_start_lines: int = 0
    pad_end_lines: int = 0
    pad_cropping_lines: int = 0
    registration: dict[str, int] = field(default_factory=dict)
    source: str = "default"  # "device" when read from a camera

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["intrinsics"] = asdict(self.intrinsics)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError naming them."""
        known = {f.name for f in fields(cls)}
        extra = set(data) - known - {"intrinsics"}
        if extra:
            raise ValueError(f"unknown calibration keys: {sorted(extra)}")
        return cls(**{k: v for k, v in data.items() if k in known})

    @property
    def intrinsics(self) -> Intrinsics:
        # libfreenect's camera_to_world: x = (u - 320) * 2 * pixel_size * z / reference_distance; the
        # 2 because the zero-plane pixel size is for the 1280-wide sensor.
        f = self.reference_distance / (2.0 * self.reference_pixel_size)
        return Intrinsics(fx=f, fy=f, cx=320.0, cy=240.0)

    @cached_property
    def raw_to_mm_table(self) -> np.ndarray:
        """2048 uint16 entries: raw disparity → millimetres, 0 where there is no valid depth."""
        raw = np.arange(2048, dtype=np.float64)
        fixed_ref_x = (raw - 4.0 * self.const_shift) / 4.0 - 0.375
        metric = fixed_ref_x * self.reference_pixel_size
        with np.errstate(divide="ignore", invalid="ignore"):
            mm = 10.0 * (
                self.reference_distance
                + metric * self.reference_distance / (self.dcmos_emitter_dist - metric)
            )
        valid = np.isfinite(mm) & (mm > 0) & (mm <= MAX_MM) & (metric < self.dcmos_emitter_dist)
        table = np.where(valid, np.rint(np.nan_to_num(mm)), 0).astype(np.uint16)
        table[NO_READING_RAW] = 0
        table.setflags(write=False)
        return table


DEFAULT_CALIBRATION = Calibration()


def raw_to_mm(raw: np.ndarray, calibration: Calibration = DEFAULT_CALIBRATION) -> np.ndarray:
    """Raw 11-bit disparity (any shape, uint16) → millimetres (uint16, 0 = no reading)."""
    raw = np.asarray(raw)
    if raw.dtype != np.uint16:
        raise TypeError(f"raw depth must be uint16, got {raw.dtype}")
    return calibration.raw_to_mm_table[np.minimum(raw, NO_READING_RAW)]


def depth_to_points(depth_mm: np.ndarray, calibration: Calibration = DEFAULT_CALIBRATION) -> np.ndarray:
    """A 480x640 depth image in mm (0 = none) → (480, 640, 3) float32 points in metres, NaN where none.

    Camera frame: x right, y down, z forward (the pinhole convention of :attr:`Calibration.intrinsics`).
    """
    depth_mm = np.asarray(depth_mm)
    k = calibration.intrinsics
    if depth_mm.shape != (k.height, k.width):
        raise ValueError(f"depth must be {k.height}x{k.width}, got {depth_mm.shape}")
    z = depth_mm.astype(np.float32) / 1000.0
    z[depth_mm == 0] = np.nan
    u = (np.arange(k.width, dtype=np.float32) - np.float32(k.cx)) / np.float32(k.fx)
    v = (np.arange(k.height, dtype=np.float32) - np.float32(k.cy)) / np.float32(k.fy)
    points = np.empty((k.height, k.width, 3), dtype=np.float32)
    points[..., 0] = z * u[None, :]
    points[..., 1] = z * v[:, None]
    points[..., 2] = z
    return points


# --- the device's replies (payloads include the 2-byte status word) ---------------------------------
def _need(payload: bytes, size: int, what: str) -> None:
    if len(payload) != size:
        raise ProtocolError(f"{what} reply has {len(payload)} payload bytes, expected {size}")


def parse_fixed_params(payload: bytes, expected_size: int) -> dict[str, float]:
    """GET_FIXED_PARAMS: the zero-plane floats at payload offsets 94, 98, 102, 106."""
    _need(payload, expected_size, "fixed-parameters")
    emitter, rcmos, ref_dist, pixel = struct.unpack_from("<4f", payload, 94)
    values = {
        "dcmos_emitter_dist": emitter,
        "dcmos_rcmos_dist": rcmos,
        "reference_distance": ref_dist,
        "reference_pixel_size": pixel,
    }
    for name, value in values.items():
        if not np.isfinite(value) or value <= 0:
            raise ProtocolError(f"fixed-parameters reply gives an implausible {name} = {value!r}")
    return values


def parse_registration(payload: bytes) -> dict[str, int]:
    """ALGORITHM_PARAMS 0x40: 29 int32 words from payload offset 2."""
    _need(payload, 2 + 4 * len(REGISTRATION_FIELDS), "registration")
    return dict(zip(REGISTRATION_FIELDS, struct.unpack_from(f"<{len(REGISTRATION_FIELDS)}i", payload, 2)))


def parse_padding(payload: bytes) -> tuple[int, int, int]:
    """ALGORITHM_PARAMS 0x41: start_lines, end_lines, cropping_lines."""
    _need(payload, 8, "padding")
    return struct.unpack_from("<3H", payload, 2)


def parse_const_shift(payload: bytes) -> int:
    """ALGORITHM_PARAMS 0x00: the constant shift."""
    _need(payload, 4, "depth-info")
    return struct.unpack_from("<H", payload, 2)[0]
