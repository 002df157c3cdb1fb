"""What the Kinect's depth processor makes of the geometry: projector shadows, holes, noise, 11-bit codes.

Input is a z-buffer (:class:`~.render.Layer`); output the raw 11-bit disparity frame (2047 = no
reading). The model, each part calibrated on the real frames (``kinectd bench emulator``):

* **Projector shadow.** The projector sits ``b`` = dcmos_emitter_dist to the camera's right (+x), so
  image rows are epipolar lines: a point at column u and depth z meets the projector's pattern at
  column u - f·b/z. A point is in shadow when a point to its right has a projector column at or left
  of its own (the nearer surface intercepts that projector ray): a right-to-left running minimum
  per row. Shadows therefore fall on the *left* of near objects. The real sensor's block matching
  fills a few pixels of each shadow from both sides (``SHADOW_FAR_PX`` from the lit far side with
  the far depth, ``SHADOW_NEAR_PX`` from the near side with the near depth: foreground fattening), so
  shadows narrower than about 7 px leave no hole, as in the real frames.
* **Holes:** out of range (depthmodel.MIN_MM..MAX_MM), nothing there, a material's ``dropout``,
  grazing incidence, weak returns far away and a sparse base rate, drawn from smooth random fields
  so that holes come in clumps. No extra holes at the other (lit) side of depth edges: the real
  frames have almost none there (``EDGE_HOLE_P`` can add them).
* **Noise** in disparity, spatially correlated (the real residuals' correlation length is 3-4 px),
  with σ = NOISE_CODES_0 + NOISE_CODES_1 / z[m] codes (a little less than constant in disparity, as
  measured), larger at depth edges; then rounding to the 11-bit code. Depth noise therefore grows
  about as z².

All random fields come from tables made once per seed; frame k takes windows of them at offsets
drawn from (seed, k), so a frame is a pure function of its inputs.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from ..depthmodel import MAX_MM, MIN_MM, RAW_NONE_11, Calibration
from ..scenes import DEPTH_SHAPE
from .geometry import Rays

__all__ = ["DepthMeasure", "Measured"]

# -- calibrated constants (see the module docstring and docs/scenes.md "Calibration") ----------------
NOISE_CODES_0 = 0.10        # disparity noise σ, in 1/8-pixel codes: s0 + s1 / z[m]
NOISE_CODES_1 = 0.70
NOISE_BLUR_PX = (2.4, 2.9)  # correlation of the noise field (Gaussian σ, x and y)
NOISE_WHITE = 0.30          # share of uncorrelated noise (amplitude)
EDGE_NOISE_GAIN = 2.0       # noise multiplier within the depth-edge band
EDGE_JUMP_PX = 1.5          # a disparity step of more than this between neighbours is a depth edge
EDGE_HOLE_P = 0.0           # chance of a hole in the edge band (non-shadow edges)
SHADOW_FAR_PX = (2, 4)      # shadow pixels filled from the lit far side: base + U * spread
SHADOW_NEAR_PX = (2, 2)     # ... and from the near side with the near depth (fattening)
GRAZING_COS = 0.10          # below this incidence cosine (~84°) returns start to fail
GRAZING_P = 0.9
FAR_M = (5.0, 9.0)          # beyond 5 m returns start to fail, by 9 m with FAR_P
FAR_P = 0.5
BASE_P = 0.0004             # sparse dropout everywhere
HOLE_BLUR_PX = 2.0          # clumpiness of holes

BANK = 4                    # random fields per kind
PAD = 48                    # fields are this much larger than the frame, for the per-frame offsets


def _rng(seed: int, tag: str, *extra: int) -> np.random.Generator:
    digest = hashlib.sha256(f"kinect-emulator/measure/{tag}/{seed}/{'/'.join(map(str, extra))}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _smooth(rng: np.random.Generator, shape: tuple[int, int], sigma: tuple[float, float]) -> np.ndarray:
    import cv2  # OpenCV's separable blur; only used to build the tables

    field = rng.standard_normal(shape).astype(np.float32)
    field = cv2.GaussianBlur(field, (0, 0), sigmaX=sigma[0], sigmaY=sigma[1], borderType=cv2.BORDER_REFLECT)
    field /= field.std()
    return field


@dataclass
class Maps:
    """The geometric (noise-free, frame-independent) part of the measurement, per pixel: inverse depth
    (1/m, 0 = nothing), the exact raw code, noise σ (codes), dropout probability, in range, projector
    shadow, depth-edge band."""

    inv: np.ndarray
    rawx: np.ndarray
    sigma: np.ndarray
    p: np.ndarray
    in_range: np.ndarray
    shadow: np.ndarray
    edge: np.ndarray

    def copy(self) -> Maps:
        return Maps(*(a.copy() for a in (self.inv, self.rawx, self.sigma, self.p, self.in_range, self.shadow,
                                          self.edge)))


@dataclass
class Measured:
    """One measured depth frame: raw codes and the hole mask."""

    raw: np.ndarray
    holes: np.ndarray


Box = tuple[int, int, int, int]  # rows y0..y1, columns x0..x1 (exclusive ends)


class DepthMeasure:
    """The depth processor of one emulated unit (seed) with one calibration."""

    def __init__(self, seed: int, calibration: Calibration, rays: Rays, noise: bool = True) -> None:
        c = calibration
        self.seed = seed
        self.noise = noise
        # raw = c0 - c1 / z[m]: the reference §5.2 formula solved for raw (depthmodel.py).
        self.c0 = 4.0 * c.dcmos_emitter_dist / c.reference_pixel_size + 1.5 + 4.0 * c.const_shift
        self.c1 = 40.0 * c.dcmos_emitter_dist * c.reference_distance / c.reference_pixel_size / 1000.0
        self.shift_px = rays.f * rays.baseline_m  # disparity (px) = shift_px / z[m]
        h, w = DEPTH_SHAPE
        self.cols = np.arange(w, dtype=np.float32)
        shape = (h + PAD, w + PAD)
        self._noise: list[np.ndarray] = []
        self._uniform: list[np.ndarray] = []
        if noise:
            rng = _rng(seed, "tables")
            for _ in range(BANK):
                smooth = _smooth(rng, shape, NOISE_BLUR_PX)
                white = rng.standard_normal(shape).astype(np.float32)
                field = np.sqrt(1.0 - NOISE_WHITE ** 2) * smooth + NOISE_WHITE * white
                self._noise.append(field.astype(np.float32))
                u = _smooth(rng, shape, (HOLE_BLUR_PX, HOLE_BLUR_PX))
                # A smooth field made roughly uniform on [0, 1) (logistic approximation of the normal CDF).
                self._uniform.append((1.0 / (1.0 + np.exp(-1.702 * u))).astype(np.float32))

    # -- geometric maps ------------------------------------------------------------------------

    def _pointwise(self, z: np.ndarray, label: np.ndarray, cosi: np.ndarray, dropout: np.ndarray,
                   grazing: np.ndarray) -> tuple[np.ndarray, ...]:
        with np.errstate(divide="ignore"):
            inv = np.float32(1.0) / z
        rawx = np.float32(self.c0) - np.float32(self.c1) * inv
        sigma = np.float32(NOISE_CODES_0) + np.float32(NOISE_CODES_1) * inv
        p = dropout.take(label)
        g = np.minimum(np.maximum((np.float32(GRAZING_COS) - cosi) * np.float32(1.0 / GRAZING_COS), 0.0), 1.0)
        g *= g
        g *= grazing.take(label)  # per label: 0 for surfaces without incidence angles (people)
        p += np.float32(GRAZING_P) * g
        far = np.minimum(np.maximum((z - np.float32(FAR_M[0])) * np.float32(1.0 / (FAR_M[1] - FAR_M[0])), 0.0), 1.0)
        p += np.float32(FAR_P) * far
        p += np.float32(BASE_P)
        in_range = (z >= np.float32(MIN_MM / 1000.0)) & (z <= np.float32(MAX_MM / 1000.0))
        return inv, rawx, sigma, p, in_range

    def _shadow(self, inv: np.ndarray, x0: int = 0) -> np.ndarray:
        """Projector shadow of a block of rows whose first column is image column ``x0``: a point is in
        shadow when a point to its right meets the projector at or left of its own projector column."""
        up = self.cols[x0:x0 + inv.shape[1]] - np.float32(self.shift_px) * inv
        suffix = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
        shadow = np.zeros(inv.shape, dtype=bool)
        np.greater_equal(up[:, :-1], suffix[:, 1:], out=shadow[:, :-1])
        shadow &= inv > 0
        return shadow

    @staticmethod
    def _edges(d: np.ndarray) -> np.ndarray:
        """Pixels within 2 px (4-neighbour steps) of a disparity step > EDGE_JUMP_PX between neighbours."""
        edge = np.zeros(d.shape, dtype=bool)
        jump = np.abs(d[:, 1:] - d[:, :-1]) > np.float32(EDGE_JUMP_PX)
        edge[:, 1:] |= jump
        edge[:, :-1] |= jump
        jump = np.abs(d[1:] - d[:-1]) > np.float32(EDGE_JUMP_PX)
        edge[1:] |= jump
        edge[:-1] |= jump
        grown = edge.copy()
        grown[:, 1:] |= edge[:, :-1]
        grown[:, :-1] |= edge[:, 1:]
        grown[1:] |= edge[:-1]
        grown[:-1] |= edge[1:]
        return grown

    def prepare(self, z: np.ndarray, label: np.ndarray, cosi: np.ndarray, dropout: np.ndarray,
                grazing: np.ndarray) -> Maps:
        """The geometric maps of a whole frame. ``dropout`` and ``grazing`` are per-label tables: the
        material's share of no reading, and 1 where ``cosi`` (incidence cosine) applies, else 0."""
        inv, rawx, sigma, p, in_range = self._pointwise(z, label, cosi, dropout, grazing)
        return Maps(inv, rawx, sigma, p, in_range, self._shadow(inv), self._edges(np.float32(self.shift_px) * inv))

    def update(self, static: Maps, z: np.ndarray, label: np.ndarray, cosi: np.ndarray, dropout: np.ndarray,
               grazing: np.ndarray, boxes: list[Box]) -> tuple[Maps, list[Box]]:
        """The maps of a frame that differs from the static one only inside ``boxes``; identical to
        :meth:`prepare` of the whole frame. Also returns the boxes outside which the shadow is unchanged.

        Shadows: a point at u can only be shadowed by points within (u, u + D] with D = f·b / z_min
        (see :meth:`_shadow`), so only columns x0 - D .. x1 can change, and they need columns up to
        x1 + D. Edges look 2 px around a pixel.
        """
        h, w = DEPTH_SHAPE
        maps = static.copy()
        for y0, y1, x0, x1 in boxes:
            region = (slice(y0, y1), slice(x0, x1))
            inv, rawx, sigma, p, in_range = self._pointwise(z[region], label[region], cosi[region], dropout, grazing)
            maps.inv[region], maps.rawx[region], maps.sigma[region] = inv, rawx, sigma
            maps.p[region], maps.in_range[region] = p, in_range
        changed = []
        for y0, y1, x0, x1 in boxes:
            reach = int(np.ceil(self.shift_px * float(maps.inv[y0:y1].max()))) + 1
            a, b, c = max(0, x0 - reach), x1, min(w, x1 + reach + 1)
            maps.shadow[y0:y1, a:b] = self._shadow(maps.inv[y0:y1, a:c], a)[:, :b - a]
            changed.append((y0, y1, a, b))
        for y0, y1, x0, x1 in boxes:
            ey0, ey1, ex0, ex1 = max(0, y0 - 4), min(h, y1 + 4), max(0, x0 - 4), min(w, x1 + 4)
            edge = self._edges(np.float32(self.shift_px) * maps.inv[ey0:ey1, ex0:ex1])
            iy0, iy1, ix0, ix1 = max(0, y0 - 2), min(h, y1 + 2), max(0, x0 - 2), min(w, x1 + 2)
            maps.edge[iy0:iy1, ix0:ix1] = edge[iy0 - ey0:iy1 - ey0, ix0 - ex0:ix1 - ex0]
        return maps, changed

    # -- the per-frame random part -------------------------------------------------------------

    def _window(self, bank: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
        h, w = DEPTH_SHAPE
        field = bank[int(rng.integers(len(bank)))]
        dy, dx = (int(v) for v in rng.integers(0, PAD + 1, 2))
        if rng.random() < 0.5:
            return field[dy:dy + h, dx:dx + w]
        return field[PAD - dy:PAD - dy + h, dx:dx + w][::-1]  # flipped: more variety from the same tables

    def measure(self, maps: Maps, k: int) -> Measured:
        """Raw 11-bit frame k (2047 = no reading) from a frame's geometric maps."""
        if not self.noise:
            holes = maps.shadow | ~maps.in_range
            return Measured(self._codes(maps.rawx.copy(), holes), holes)
        rng = _rng(self.seed, "frame", k)
        u_holes, u_edges, u_shadow = (self._window(self._uniform, rng) for _ in range(3))
        noise = self._window(self._noise, rng)
        rawx = maps.rawx.copy()
        holes = self._shadow_holes(maps.shadow, maps.inv, rawx, u_shadow)
        holes |= ~maps.in_range
        holes |= u_holes < maps.p
        edge = maps.edge & ~maps.shadow
        holes |= edge & (u_edges < np.float32(EDGE_HOLE_P))
        sigma = maps.sigma
        at_edges = np.flatnonzero(edge)
        if len(at_edges):
            sigma = sigma.copy()
            sigma.ravel()[at_edges] *= np.float32(EDGE_NOISE_GAIN)
        spread = np.multiply(sigma, noise)
        rawx += spread
        return Measured(self._codes(rawx, holes), holes)

    @staticmethod
    def _codes(raw_f: np.ndarray, holes: np.ndarray) -> np.ndarray:
        """Round to 11-bit codes (in place on ``raw_f``), 2047 where ``holes``."""
        np.clip(raw_f, 0.0, float(RAW_NONE_11 - 1), out=raw_f)
        np.rint(raw_f, out=raw_f)
        raw = raw_f.astype(np.uint16)
        # Codes are <= 2046 < 2048, so OR-ing 2047 (all 11 bits) in makes exactly 2047.
        raw |= holes.view(np.uint8) * np.uint16(RAW_NONE_11)
        return raw

    def _shadow_holes(self, shadow: np.ndarray, inv: np.ndarray, rawx: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The no-reading part of the shadows, run by run along the rows. Each run keeps up to
        SHADOW_FAR_PX pixels on its left (far, lit side) with their own depth and up to SHADOW_NEAR_PX
        on its right with the depth of the near surface beyond it (written into ``rawx``)."""
        h, w = DEPTH_SHAPE
        padded = np.zeros((h, w + 2), dtype=np.int8)
        padded[:, 1:-1] = shadow
        step = np.diff(padded.ravel())
        starts = np.flatnonzero(step == 1)       # flat index (in padded rows) of each run's first pixel - 1
        ends = np.flatnonzero(step == -1)        # ... of its last pixel
        holes = np.zeros(DEPTH_SHAPE, dtype=bool)
        if not len(starts):
            return holes
        lengths = ends - starts
        rows = starts // (w + 2)
        first = starts % (w + 2)                 # image column of the run's first pixel
        total = int(lengths.sum())
        run = np.repeat(np.arange(len(starts)), lengths)
        pos = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)  # 0 .. length-1
        ys = rows[run]
        xs = first[run] + pos
        uu = u[ys, xs]
        from_left = pos + 1
        from_right = lengths[run] - pos
        beyond = first[run] + lengths[run]       # the near surface's column
        fat = (from_right <= np.float32(SHADOW_NEAR_PX[0]) + np.float32(SHADOW_NEAR_PX[1]) * (1.0 - uu)) & (beyond < w)
        keep = ~fat & (from_left <= np.float32(SHADOW_FAR_PX[0]) + np.float32(SHADOW_FAR_PX[1]) * uu)
        hole = ~fat & ~keep
        holes[ys[hole], xs[hole]] = True
        if fat.any():
            rawx[ys[fat], xs[fat]] = np.float32(self.c0) - np.float32(self.c1) * inv[ys[fat], beyond[fat]]
        return holes
