"""The emulated world: scenes render depth (through the calibration) and IR, and know their ground truth.

A scene is a pure function of its construction arguments, the frame index k (frame k shows the
world at t = k / 30 s after the stream started) and the :class:`SensorState` (motor tilt, robot pose)
the emulator recorded for that frame. Built-ins here:

* ``pattern``: a back wall and a floor, three moving shapes (a bar, a box, a disc) at different
  depths, fixed no-reading regions (a "window" beyond range, a light-absorbing panel, sparse dropout)
  and the structured-light shadow to the left of each shape.
* ``replay``: a folder of 16-bit PNG depth images in millimetres x ``scale`` (0 and 65535 = no
  reading), sorted by name and looped.

Both render millimetres first and convert with the camera's :class:`DepthModel`, so a driver's
raw -> mm table recovers the millimetres up to quantisation. IR is synthesised from the millimetres.
The rendered worlds (``empty_room``, ``walk``, ``crossing``, ``chase`` and scene files) live in
:mod:`kinect_driver.emulator.scene`.
"""

from __future__ import annotations

import hashlib
import math
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .depthmodel import Calibration, DepthModel

DEPTH_SHAPE = (480, 640)
IR_SHAPE = (488, 640)
FPS = 30.0
# IR rows above/below the depth image: the IR sensor's 488 lines framed around the depth's 480
# [unverified geometry].
IR_PAD_ROWS = 4
# Structured-light shadow width ~ focal length x baseline x (1/z_near - 1/z_far) (px, mm).
_FOCAL_PX = 580.0
_BASELINE_MM = 75.0


@dataclass(frozen=True)
class SensorState:
    """Where the sensor was when a frame was started: the motor's tilt and the robot's pose.

    ``tilt_deg`` is the tilt motor's angle (positive up); ``robot_pose`` is (x_m, y_m, yaw_deg) of the
    robot base in the scene's world frame. Scenes without a world (pattern, replay) ignore both.
    """

    tilt_deg: float = 0.0
    robot_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class TruthObject:
    """One object of a frame's ground truth. Dict-style access (``obj["bbox"]``) works too.

    Attributes:
        id: the object's label in :attr:`Truth.labels` (>= 1).
        kind: "person", "box", "wall" or "floor" (the ``pattern`` scene uses its shapes' names).
        name: the name the scene gives it.
        target: True for the person a scene marks ``"target": true``.
        bbox: [x0, y0, x1, y1] of its labelled pixels (x1, y1 exclusive), None if it has none.
        pixels: labelled pixel count (no-reading pixels included).
        centroid_m: mean of its labelled pixels that have a reading, back-projected (camera frame: x
            right, y down, z forward; metres), None if it has none.
        body_center_m: people: the torso's centre (camera frame, metres) whether visible or not; boxes:
            the box's centre; None otherwise.
        joints: people: name -> (x, y, z) camera frame, metres (head, neck, shoulders, elbows, hands,
            hips, knees, feet, left_/right_ prefixed); empty otherwise.
        depth_mm: mean measured depth of its pixels that have a reading (None if none).
    """

    id: int
    kind: str
    name: str = ""
    target: bool = False
    bbox: list[int] | None = None
    pixels: int = 0
    centroid_m: tuple[float, float, float] | None = None
    body_center_m: tuple[float, float, float] | None = None
    joints: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    depth_mm: float | None = None

    def __getitem__(self, key: str) -> Any:
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key) if key in self.__dataclass_fields__ else default

    @property
    def visible(self) -> bool:
        """True if any pixel of the frame is labelled with it."""
        return self.pixels > 0


@dataclass(frozen=True)
class Truth:
    """Ground truth of one depth frame: per-pixel object ids (0 = nothing) and the objects.

    Labels describe the scene's geometry, not the measurement: a no-reading pixel on an object (its
    shadow, a dropout) is still labelled with it. ``objects`` are :class:`TruthObject`; rendered worlds
    list every object of the scene (``pixels == 0`` when out of view), the ``pattern`` scene only
    those in view.
    """

    labels: np.ndarray
    objects: list[TruthObject] = field(default_factory=list)

    def object(self, key: int | str) -> TruthObject:
        """The object with this id or name (KeyError if none)."""
        for obj in self.objects:
            if obj.id == key or obj.name == key:
                return obj
        raise KeyError(key)

    @property
    def target(self) -> TruthObject | None:
        """The person marked as the target, or None."""
        return next((obj for obj in self.objects if obj.target), None)


def _rng(seed: int, tag: str) -> np.random.Generator:
    digest = hashlib.sha256(f"kinect-emulator/scene/{tag}/{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


Region = tuple[slice, slice]


class Scene(ABC):
    """What the emulator needs of a world. Subclasses implement :meth:`render_mm` and :meth:`truth`.

    :meth:`render` converts :meth:`render_mm` through the calibration (depth) or synthesises
    projector speckle from it (IR); override it for a different IR model (rendered worlds override
    it to use the sensor state). A scene with a static background may also implement
    :meth:`background_mm` and :meth:`frame_mm`, so that only the regions that differ from the
    background are converted (the result is identical).
    """

    name: str = "scene"
    #: the emulator renders frame k + 1 on a helper thread while frame k is sent (expensive scenes)
    render_ahead: bool = False

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._model: tuple[Calibration, DepthModel] | None = None
        self._speckle: np.ndarray | None = None
        self._gain: np.ndarray | None = None
        self._depth_background: tuple[Calibration, np.ndarray] | None = None
        self._ir_background: np.ndarray | None = None

    @abstractmethod
    def render_mm(self, k: int) -> np.ndarray:
        """Depth of frame k in millimetres, uint16 (480, 640), 0 = no reading."""

    @abstractmethod
    def truth(self, k: int, sensor: SensorState | None = None, calibration: Calibration | None = None) -> Truth:
        """Ground truth of depth frame k (seen from ``sensor``; None: :attr:`initial_sensor`)."""

    @property
    def initial_sensor(self) -> SensorState:
        """The sensor state before anyone moves the motor or the robot."""
        return SensorState()

    def background_mm(self) -> np.ndarray | None:
        """The static part of every frame (None: no such thing)."""
        return None

    def frame_mm(self, k: int) -> tuple[np.ndarray, list[Region] | None]:
        """Frame k in mm, and the regions (row, column slices) outside which it equals
        :meth:`background_mm` (None: it may differ anywhere)."""
        return self.render_mm(k), None

    def render(self, stream: str, k: int, calibration: Calibration,
               sensor: SensorState | None = None) -> np.ndarray:
        """Frame k as the camera produces it: ``"depth"`` -> raw 11-bit (480, 640), 2047 = none;
        ``"ir"`` -> 10-bit IR (488, 640). This base implementation ignores ``sensor``."""
        if stream not in ("depth", "ir"):
            raise ValueError(f"unknown stream {stream!r}; expected 'depth' or 'ir'")
        mm, regions = self.frame_mm(k)
        background = self.background_mm() if regions is not None else None
        if stream == "depth":
            model = self.depth_model(calibration)
            if background is None:
                return model.raw11(mm)
            if self._depth_background is None or self._depth_background[0] != calibration:
                self._depth_background = (calibration, model.raw11(background))
            raw = self._depth_background[1].copy()
            for rows, cols in regions:
                raw[rows, cols] = model.raw11(mm[rows, cols])
            return raw
        if background is None:
            return self.ir_from_mm(mm)
        if self._ir_background is None:
            self._ir_background = self.ir_from_mm(background)
        ir = self._ir_background.copy()
        for rows, cols in regions:
            self._ir_block(ir, mm, rows, cols)
        return ir

    def depth_model(self, calibration: Calibration) -> DepthModel:
        """The (cached) depth model of a calibration."""
        if self._model is None or self._model[0] != calibration:
            self._model = (calibration, DepthModel(calibration))
        return self._model[1]

    def _ir_tables(self) -> tuple[np.ndarray, np.ndarray]:
        if self._speckle is None:
            rng = _rng(self.seed, "speckle")
            dots = rng.random(IR_SHAPE) < 0.12
            level = np.where(dots, rng.integers(150, 256, IR_SHAPE), rng.integers(0, 24, IR_SHAPE))
            self._speckle = level.astype(np.uint16)
            z_m = np.maximum(np.arange(65536, dtype=np.float64) / 1000.0, 1e-3)
            gain = np.rint(255.0 * np.minimum(1.0, 1.0 / z_m ** 2))
            gain[0] = 0  # no reading: no projector return, dark
            self._gain = gain.astype(np.uint16)
        return self._speckle, self._gain

    def ir_from_mm(self, mm: np.ndarray) -> np.ndarray:
        """IR image: a fixed projector dot pattern whose brightness falls off as 1/z² beyond 1 m,
        plus a dim ambient floor; no-reading pixels (no projector return) stay dark. 10-bit, at most
        (255 * 255 >> 6) + 6 = 1022."""
        speckle, gain = self._ir_tables()
        padded = np.empty(IR_SHAPE, dtype=np.uint16)
        padded[IR_PAD_ROWS:IR_PAD_ROWS + DEPTH_SHAPE[0]] = mm
        padded[:IR_PAD_ROWS] = mm[:1]
        padded[IR_PAD_ROWS + DEPTH_SHAPE[0]:] = mm[-1:]
        ir = speckle * gain[padded]
        ir >>= 6
        ir += 6
        return ir

    def _ir_block(self, ir: np.ndarray, mm: np.ndarray, rows: slice, cols: slice) -> None:
        """Recompute the IR pixels seen through depth region (rows, cols), pad rows included."""
        speckle, gain = self._ir_tables()
        start, stop = rows.start or 0, DEPTH_SHAPE[0] if rows.stop is None else rows.stop
        blocks = [(slice(start + IR_PAD_ROWS, stop + IR_PAD_ROWS), mm[start:stop, cols])]
        if start == 0:
            blocks.append((slice(0, IR_PAD_ROWS), mm[:1, cols]))
        if stop == DEPTH_SHAPE[0]:
            blocks.append((slice(IR_PAD_ROWS + DEPTH_SHAPE[0], IR_SHAPE[0]), mm[-1:, cols]))
        for ir_rows, depth in blocks:
            block = speckle[ir_rows, cols] * gain[depth]
            block >>= 6
            block += 6
            ir[ir_rows, cols] = block


@dataclass(frozen=True)
class _Shape:
    id: int
    kind: str
    depth_mm: int
    size: tuple[int, int]  # (width, height) in px


class PatternScene(Scene):
    """Deterministic moving shapes over a wall and floor, with no-reading regions."""

    name = "pattern"

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        rng = _rng(seed, "pattern")
        self._phase = rng.uniform(0, 2 * math.pi, 3)
        h, w = DEPTH_SHAPE
        ys, xs = np.mgrid[0:h, 0:w]
        wall = 3500.0 + (xs - 320) * 1.0
        floor_start = 300
        floor = 3500.0 - (ys - floor_start) * (2200.0 / (h - 1 - floor_start))
        bg = np.where(ys < floor_start, wall, np.minimum(wall, floor))
        bg = np.rint(bg).astype(np.uint16)
        bg[20:110, 20:140] = 0       # a window: beyond range, no reading
        bg[60:150, 480:600] = 0      # a light-absorbing panel
        bg[rng.random(DEPTH_SHAPE) < 0.004] = 0   # sparse dropout
        self._background = bg
        # Farthest first: later shapes are nearer and paint over earlier ones.
        self._shapes = (
            _Shape(1, "bar", 2500, (30, 200)),
            _Shape(2, "box", 1800, (100, 140)),
            _Shape(3, "disc", 1200, (100, 100)),
        )
        yy, xx = np.mgrid[0:100, 0:100]
        self._disc_mask = (xx - 49.5) ** 2 + (yy - 49.5) ** 2 <= 50.0 ** 2

    def _layout(self, k: int) -> list[tuple[_Shape, int, int, np.ndarray]]:
        """Each shape's top-left corner and mask at frame k (corners may lie outside the image)."""
        t = k / FPS
        bar, box, disc = self._shapes
        out = []
        x = round(((t / 10.0 + self._phase[0] / (2 * math.pi)) % 1.0) * (640 + 60)) - 30
        out.append((bar, x, 60, np.ones((bar.size[1], bar.size[0]), dtype=bool)))
        x = round(200 + 150 * math.sin(2 * math.pi * t / 6.0 + self._phase[1]))
        out.append((box, x, 250, np.ones((box.size[1], box.size[0]), dtype=bool)))
        a = 2 * math.pi * t / 4.0 + self._phase[2]
        x = round(420 + 80 * math.cos(a)) - 50
        y = round(200 + 80 * math.sin(a)) - 50
        out.append((disc, x, y, self._disc_mask))
        return out

    @staticmethod
    def _clip(x: int, y: int, mask: np.ndarray) -> tuple[slice, slice, np.ndarray] | None:
        h, w = DEPTH_SHAPE
        mh, mw = mask.shape
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + mw, w), min(y + mh, h)
        if x0 >= x1 or y0 >= y1:
            return None
        return slice(y0, y1), slice(x0, x1), mask[y0 - y:y1 - y, x0 - x:x1 - x]

    def background_mm(self) -> np.ndarray:
        return self._background

    def render_mm(self, k: int) -> np.ndarray:
        return self.frame_mm(k)[0]

    def frame_mm(self, k: int) -> tuple[np.ndarray, list[Region]]:
        mm = self._background.copy()
        regions: list[Region] = []
        for shape, x, y, mask in self._layout(k):
            # Shadow: the projector sits beside the IR camera, so the background just left of a near
            # object receives no dots [unverified side]. Only pixels farther than the shape darken.
            shift = round(_FOCAL_PX * _BASELINE_MM * (1.0 / shape.depth_mm - 1.0 / 3500.0))
            if shift > 0:
                clipped = self._clip(x - shift, y, mask)
                if clipped is not None:
                    rows, cols, m = clipped
                    region = mm[rows, cols]
                    region[m & ((region > shape.depth_mm) | (region == 0))] = 0
                    regions.append((rows, cols))
            clipped = self._clip(x, y, mask)
            if clipped is not None:
                rows, cols, m = clipped
                mm[rows, cols][m] = shape.depth_mm
                regions.append((rows, cols))
        return mm, regions

    def truth(self, k: int, sensor: SensorState | None = None, calibration: Calibration | None = None) -> Truth:
        labels = np.zeros(DEPTH_SHAPE, dtype=np.int32)
        placed = []
        for shape, x, y, mask in self._layout(k):
            clipped = self._clip(x, y, mask)
            if clipped is not None:
                rows, cols, m = clipped
                labels[rows, cols][m] = shape.id
                placed.append(shape)
        mm = self.render_mm(k)
        c = calibration or Calibration.for_seed(self.seed)
        f = c.reference_distance / (2.0 * c.reference_pixel_size)
        objects = []
        for shape in placed:
            ys, xs = np.nonzero(labels == shape.id)
            if len(xs):
                z = mm[ys, xs].astype(np.float64) / 1000.0
                seen = z > 0
                centroid = None
                if seen.any():
                    zs = z[seen]
                    centroid = (float(np.mean((xs[seen] - 320.0) * zs / f)),
                                float(np.mean((ys[seen] - 240.0) * zs / f)), float(np.mean(zs)))
                objects.append(TruthObject(
                    id=shape.id, kind=shape.kind, name=shape.kind, pixels=len(xs),
                    bbox=[int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1],
                    centroid_m=centroid, depth_mm=float(shape.depth_mm)))
        return Truth(labels=labels, objects=objects)


class ReplayScene(Scene):
    """A folder of 16-bit greyscale PNG depth images (millimetres x scale), sorted by name, looped.

    Files that are not 16-bit greyscale PNGs (colour images kept alongside, for instance) are skipped.
    Images of another size are resized to 640x480 (nearest neighbour). IR is synthesised from depth.
    """

    name = "replay"
    _CACHE_FRAMES = 32

    def __init__(self, seed: int, directory: str | Path, scale: float = 1.0) -> None:
        super().__init__(seed)
        if not isinstance(scale, (int, float)) or isinstance(scale, bool) or not scale > 0:
            raise ValueError(f"replay scale must be a number > 0, got {scale!r}")
        folder = Path(directory)
        if not folder.is_dir():
            raise ValueError(f"replay dir {str(folder)!r} is not a directory")
        self._files = [p for p in sorted(folder.glob("*.png")) if _is_png_gray16(p)]
        if not self._files:
            raise ValueError(f"replay dir {str(folder)!r} holds no 16-bit greyscale PNG")
        self.directory = folder
        self.scale = float(scale)
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._rendered: OrderedDict[tuple[str, int], np.ndarray] = OrderedDict()
        self._rendered_for: Calibration | None = None

    @property
    def files(self) -> list[Path]:
        """The images replayed, in order."""
        return list(self._files)

    def render_mm(self, k: int) -> np.ndarray:
        index = k % len(self._files)
        cached = self._cache.get(index)
        if cached is not None:
            self._cache.move_to_end(index)
            return cached
        import cv2  # imported here: only replay needs OpenCV

        image = cv2.imread(str(self._files[index]), cv2.IMREAD_UNCHANGED)
        if image is None or image.dtype != np.uint16 or image.ndim != 2:
            raise ValueError(f"cannot read {self._files[index]} as a 16-bit greyscale PNG")
        if image.shape != DEPTH_SHAPE:
            image = cv2.resize(image, (DEPTH_SHAPE[1], DEPTH_SHAPE[0]), interpolation=cv2.INTER_NEAREST)
        invalid = (image == 0) | (image == 65535)
        mm = np.rint(image.astype(np.float64) / self.scale)
        mm = np.clip(mm, 0, 65535).astype(np.uint16)
        mm[invalid] = 0
        mm.setflags(write=False)
        self._cache[index] = mm
        if len(self._cache) > self._CACHE_FRAMES:
            self._cache.popitem(last=False)
        return mm

    def render(self, stream: str, k: int, calibration: Calibration,
               sensor: SensorState | None = None) -> np.ndarray:
        # The folder loops: converted frames are cached too (per stream and image, for one calibration).
        if self._rendered_for != calibration:
            self._rendered.clear()
            self._rendered_for = calibration
        key = (stream, k % len(self._files))
        cached = self._rendered.get(key)
        if cached is None:
            cached = super().render(stream, k, calibration)
            cached.setflags(write=False)
            self._rendered[key] = cached
            if len(self._rendered) > self._CACHE_FRAMES:
                self._rendered.popitem(last=False)
        else:
            self._rendered.move_to_end(key)
        return cached

    def truth(self, k: int, sensor: SensorState | None = None, calibration: Calibration | None = None) -> Truth:
        return Truth(labels=np.zeros(DEPTH_SHAPE, dtype=np.int32), objects=[])


def _is_png_gray16(path: Path) -> bool:
    """True for a PNG whose IHDR says bit depth 16, colour type 0 (read from the header only)."""
    try:
        with path.open("rb") as f:
            head = f.read(26)
    except OSError:
        return False
    return len(head) == 26 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" \
        and head[24] == 16 and head[25] == 0


BUILTIN_SCENES = ("pattern", "replay", "empty_room", "walk", "crossing", "chase")


def make_scene(name: str, seed: int, params: Mapping[str, Any] | None = None) -> Scene:
    """Build a scene: a built-in name, or the path of a scene file (a name with a '/' or ending in
    '.json'; ``docs/scenes.md``). ValueError for an unknown name or parameter; a bad scene file raises
    :class:`~kinect_driver.emulator.scene.SceneError` (a ValueError) naming the field."""
    params = dict(params or {})
    if name == "pattern":
        if params:
            raise ValueError(f"scene 'pattern' takes no parameters, got {sorted(params)}")
        return PatternScene(seed)
    if name == "replay":
        unknown = set(params) - {"dir", "scale"}
        if unknown:
            raise ValueError(f"unknown replay parameter {sorted(unknown)[0]!r}; known: ['dir', 'scale']")
        if "dir" not in params:
            raise ValueError("scene 'replay' needs the parameter 'dir'")
        return ReplayScene(seed, params["dir"], params.get("scale", 1.0))
    from . import scene as world  # the rendered worlds; imported here (scene imports this module)

    if name in world.BUILTIN_WORLDS or world.is_scene_path(name):
        if params:
            raise ValueError(f"scene {name!r} takes no parameters, got {sorted(params)}")
        return world.load_scene(name, seed)
    raise ValueError(f"unknown scene {name!r}; built-in scenes: {list(BUILTIN_SCENES)}, "
                     "or the path of a scene file (docs/scenes.md)")
