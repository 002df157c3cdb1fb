"""The emulated camera's calibration profile and the millimetre <-> raw disparity model (reference §5).

Raw -> mm is the table formula of §5.2 (parameter coefficient 4, offset 0.375)::

    x      = (raw - 4 * const_shift) / 4 - 0.375
    metric = x * reference_pixel_size
    mm     = 10 * (reference_distance + metric * reference_distance / (emitter_dist - metric))

The emulator needs the other direction: scenes are rendered in millimetres and turned into the raw
codes a real camera would send. Solving the formula for ``metric`` gives, with z = mm / 10,
``metric = emitter_dist * (z - reference_distance) / z``, and ``raw = 4 * (metric / pixel_size + 0.375)
+ 4 * const_shift``, rounded to the nearest code. A driver's raw -> mm table therefore recovers the
rendered millimetres up to one code's quantisation step.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

RAW_NONE_11 = 2047
RAW_NONE_10 = 1023
# Depth the emulated camera reports; outside it gives "no reading" [unverified: real limits vary by
# unit and surface; these bracket the usable range quoted for the Kinect v1].
MIN_MM = 400
MAX_MM = 8000

REGISTRATION_FIELDS = (
    "dx_center", "ax", "bx", "cx", "dx", "dx_start", "ay", "by", "cy", "dy", "dy_start",
    "dx_beta_start", "dy_beta_start", "rollout_blank", "rollout_size", "dx_beta_inc", "dy_beta_inc",
    "dxdx_start", "dxdy_start", "dydx_start", "dydy_start", "dxdxdx_start", "dydxdx_start",
    "dxdxdy_start", "dydxdy_start", "back_comp1", "dydydx_start", "back_comp2", "dydydy_start",
)


def _f32(x: float) -> float:
    """The value as the device sends it: a float32."""
    return float(np.float32(x))


def _unit_hash(seed: int, tag: str) -> np.random.Generator:
    digest = hashlib.sha256(f"kinect-emulator/{tag}/{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


@dataclass(frozen=True)
class Calibration:
    """What the emulated camera reports through opcodes 0x04 and 0x16.

    The values vary a little with the seed around the generic defaults of §5.1 (emitter distance 7.5,
    zero-plane distance 120, pixel size 0.1052, const shift 200), so a driver that ignores the
    device's numbers and hardcodes the defaults is caught [unverified: real per-unit spread unknown].
    """

    dcmos_emitter_dist: float
    dcmos_rcmos_dist: float
    reference_distance: float
    reference_pixel_size: float
    const_shift: int
    start_lines: int
    end_lines: int
    cropping_lines: int
    registration: dict[str, int] = field(default_factory=dict)

    @classmethod
    def for_seed(cls, seed: int) -> Calibration:
        """The deterministic profile of the unit with this seed."""
        rng = _unit_hash(seed, "calibration")
        registration = {
            name: int(v) for name, v in zip(REGISTRATION_FIELDS, rng.integers(-5000, 5000, len(REGISTRATION_FIELDS)))
        }
        return cls(
            dcmos_emitter_dist=_f32(7.5 + rng.uniform(-0.05, 0.05)),
            dcmos_rcmos_dist=_f32(2.3 + rng.uniform(-0.05, 0.05)),
            reference_distance=_f32(120.0 + rng.uniform(-0.5, 0.5)),
            reference_pixel_size=_f32(0.1052 * (1.0 + rng.uniform(-0.005, 0.005))),
            const_shift=int(200 + rng.integers(-4, 5)),
            # Pad info [unverified values]: start_lines stays 0 (the only value libfreenect's
            # registration handles correctly, pitfall 17); the others are small non-zero numbers so
            # that a parser reading the wrong word is caught.
            start_lines=0,
            end_lines=int(rng.integers(1, 9)),
            cropping_lines=int(rng.integers(1, 9)),
            registration=registration,
        )

    def as_dict(self, model: str) -> dict[str, Any]:
        """JSON-serialisable form (the numbers exactly as the device sends them)."""
        return {
            "model": model,
            "zero_plane": {
                "dcmos_emitter_dist": self.dcmos_emitter_dist,
                "dcmos_rcmos_dist": self.dcmos_rcmos_dist,
                "reference_distance": self.reference_distance,
                "reference_pixel_size": self.reference_pixel_size,
            },
            "const_shift": self.const_shift,
            "pad_info": {
                "start_lines": self.start_lines,
                "end_lines": self.end_lines,
                "cropping_lines": self.cropping_lines,
            },
            "registration": dict(self.registration),
            "fixed_params_size": 322 if model == "1414" else 334,
        }


class DepthModel:
    """mm <-> raw conversions for one calibration, with the lookup tables scenes render through."""

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        mm = np.arange(65536, dtype=np.float64)
        raw = self.raw_from_mm(mm)
        valid = (mm >= MIN_MM) & (mm <= MAX_MM)
        lut = np.full(65536, RAW_NONE_11, dtype=np.uint16)
        lut[valid] = np.clip(np.rint(raw[valid]), 0, 2046).astype(np.uint16)
        self._lut11 = lut
        self._lut10 = np.where(lut == RAW_NONE_11, RAW_NONE_10, lut >> 1).astype(np.uint16)

    def mm_from_raw(self, raw: np.ndarray | float) -> np.ndarray:
        """Millimetres for raw codes by the §5.2 formula (float; no clamping, 2047 not special)."""
        c = self.calibration
        x = (np.asarray(raw, dtype=np.float64) - 4.0 * c.const_shift) / 4.0 - 0.375
        metric = x * c.reference_pixel_size
        return 10.0 * (c.reference_distance + metric * c.reference_distance / (c.dcmos_emitter_dist - metric))

    def raw_from_mm(self, mm: np.ndarray | float) -> np.ndarray:
        """Exact (unrounded) raw code for millimetres: the inverse of :meth:`mm_from_raw`."""
        c = self.calibration
        z = np.asarray(mm, dtype=np.float64) / 10.0
        with np.errstate(divide="ignore", invalid="ignore"):
            metric = c.dcmos_emitter_dist * (z - c.reference_distance) / z
        return 4.0 * (metric / c.reference_pixel_size + 0.375) + 4.0 * c.const_shift

    def raw11(self, mm: np.ndarray) -> np.ndarray:
        """uint16 millimetres (0 = no reading) -> raw 11-bit codes, 2047 where no reading."""
        return self._lut11[mm]

    def raw10(self, mm: np.ndarray) -> np.ndarray:
        """uint16 millimetres -> 10-bit depth codes: the 11-bit code halved, 1023 = no reading.

        [unverified] The reference does not establish what 10-bit depth carries; halving the 11-bit
        disparity keeps it monotonic and the all-ones code free for "no reading".
        """
        return self._lut10[mm]
