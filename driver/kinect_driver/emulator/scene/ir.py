"""IR frames (640×488, 10-bit): the projector's dot pattern as the IR camera sees it.

The pattern is fixed in *projector* coordinates: a surface at depth z shows the dots of projector
column u - f·b/z (the disparity the depth processor measures), so the dots slide sideways as things
move in depth. Brightness is the dot's level × the surface's albedo × min(1, (1.8 m / z)²), on a dim
ambient floor; the projector's shadows and places with no surface get the ambient floor only. The
488 IR rows are the 480 depth rows with 4 rows replicated above and below [geometry unverified].
"""

from __future__ import annotations

import hashlib

import numpy as np

from ..scenes import DEPTH_SHAPE, IR_PAD_ROWS, IR_SHAPE

__all__ = ["IrModel"]

DOT_DENSITY = 0.11   # share of projector pixels lit by a dot
AMBIENT = 6          # the sensor's floor, 10-bit counts
MARGIN = 128         # projector columns beyond the image (disparities up to this many px)
FULL_M = 1.8         # dots return at full brightness up to this distance, then fall off as 1/z²


class IrModel:
    """IR synthesis for one unit (seed) and one projector geometry (``shift_px`` = f·b, px·m)."""

    def __init__(self, seed: int, shift_px: float) -> None:
        digest = hashlib.sha256(f"kinect-emulator/ir-dots/{seed}".encode()).digest()
        rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
        h, w = IR_SHAPE
        dots = rng.random((h, w + MARGIN)) < DOT_DENSITY
        level = np.where(dots, rng.integers(120, 256, (h, w + MARGIN)), rng.integers(0, 12, (h, w + MARGIN)))
        # The real pattern's brighter registration dots, one per 3x3 tile of the field of view.
        for ty in range(3):
            for tx in range(3):
                y, x = (2 * ty + 1) * h // 6, (2 * tx + 1) * (w + MARGIN) // 6
                level[y - 1:y + 2, x - 1:x + 2] = 255
        self.dots = level.astype(np.uint16).ravel()
        self.row_base = (np.arange(h, dtype=np.int32) * (w + MARGIN))[:, None]
        self.col_base = (np.arange(w, dtype=np.int32) + MARGIN)[None, :]
        mm = np.arange(65536, dtype=np.float64)
        with np.errstate(divide="ignore"):
            shift = np.rint(shift_px * 1000.0 / mm)
        self.shift = np.clip(np.nan_to_num(shift, posinf=MARGIN), 0, MARGIN).astype(np.int32)
        gain = 255.0 * np.minimum(1.0, (FULL_M * 1000.0 / np.maximum(mm, 1.0)) ** 2)
        gain[0] = 0
        self.gain = np.rint(gain).astype(np.uint16)
        self.rows = np.clip(np.arange(h) - IR_PAD_ROWS, 0, DEPTH_SHAPE[0] - 1)

    def render(self, z: np.ndarray, label: np.ndarray, shadow: np.ndarray, albedo: np.ndarray) -> np.ndarray:
        """IR frame from depth ``z`` (m, inf = nothing), labels, the geometric projector shadow and
        the per-label albedo (uint16, 0..255)."""
        ir = np.empty(IR_SHAPE, dtype=np.uint16)
        self.render_block(ir, z, label, shadow, albedo, (0, DEPTH_SHAPE[0], 0, DEPTH_SHAPE[1]))
        return ir

    def render_block(self, ir: np.ndarray, z: np.ndarray, label: np.ndarray, shadow: np.ndarray,
                     albedo: np.ndarray, box: tuple[int, int, int, int]) -> None:
        """Recompute the IR pixels seen through depth rows y0..y1 and columns x0..x1 (``box``), the
        replicated pad rows included."""
        y0, y1, x0, x1 = box
        h = DEPTH_SHAPE[0]
        r0 = y0 + IR_PAD_ROWS if y0 > 0 else 0
        r1 = y1 + IR_PAD_ROWS if y1 < h else IR_SHAPE[0]
        rows = self.rows[r0:r1]
        cols = slice(x0, x1)
        mm = np.minimum(z[rows, cols], np.float32(65.535)) * np.float32(1000.0)
        mm = mm.astype(np.uint16)
        lit = ~shadow[rows, cols]
        col = self.col_base[:, cols] - self.shift[mm]
        level = self.dots[self.row_base[r0:r1] + col]
        level *= self.gain[mm]
        level >>= 8
        level *= albedo[label[rows, cols]]
        level >>= 6
        level *= lit
        level += AMBIENT
        ir[r0:r1, cols] = level
