"""A rendered world: a :class:`~.schema.SceneSpec` seen through the emulated Kinect, frame by frame."""

from __future__ import annotations

import hashlib
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..depthmodel import Calibration, DepthModel
from ..scenes import FPS, Scene, SensorState, Truth
from .bodies import Body, BodyPose
from .geometry import CameraPose, Rays, camera_pose, rays_for
from .ir import IrModel
from .measure import DepthMeasure, Maps
from .render import Layer, render_capsules, render_static
from .schema import BoxSpec, PersonSpec, PlaneSpec, SceneSpec
from .truth import build_truth

__all__ = ["STAGES", "WorldScene"]

STAGES = ("static", "people", "measure", "ir")


def _rng(seed: int, tag: str) -> np.random.Generator:
    digest = hashlib.sha256(f"kinect-emulator/world/{tag}/{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _cal_key(c: Calibration) -> tuple[float, ...]:
    return (c.dcmos_emitter_dist, c.reference_distance, c.reference_pixel_size, float(c.const_shift))


@dataclass
class _Static:
    """The static part of every frame from one camera pose: z-buffer, geometric maps, IR."""

    layer: Layer
    maps: Maps
    ir: np.ndarray | None = None


@dataclass
class _Frame:
    """What a rendered frame keeps for IR and truth (about 3 MB): true depth, labels, the shadow."""

    pose: CameraPose
    static: _Static
    z: np.ndarray
    label: np.ndarray
    shadow: np.ndarray
    changed: list[tuple[int, int, int, int]]  # outside these boxes the shadow (and so IR) is the static one
    raw: np.ndarray
    bodies: dict[int, BodyPose]
    ir: np.ndarray | None = None


class _Unit:
    """What depends on the calibration: rays, the depth model, the depth processor, the IR model."""

    def __init__(self, seed: int, calibration: Calibration, noise: bool) -> None:
        self.calibration = calibration
        self.rays: Rays = rays_for(calibration)
        self.model = DepthModel(calibration)
        self.measure = DepthMeasure(seed, calibration, self.rays, noise)
        self.ir = IrModel(seed, self.measure.shift_px)


class WorldScene(Scene):
    """Frames and ground truth of a scene file's world. Thread-safe (one frame renders at a time).

    Frame k shows the world at t = (k / 30 s) modulo ``spec.duration_s``, seen from the sensor state
    the emulator recorded for it (motor tilt, robot pose). ``seed`` varies the noise, the hole
    pattern and small details of the people (gait phase, arm swing), never the script.
    """

    _STATIC_CACHE = 3
    _FRAME_CACHE = 6
    render_ahead = True

    def __init__(self, spec: SceneSpec, seed: int) -> None:
        super().__init__(seed)
        self.spec = spec
        self.name = spec.name
        objects = spec.objects
        self._planes = [(oid, item) for oid, _, item in objects if isinstance(item, PlaneSpec)]
        self._boxes = [(oid, item) for oid, _, item in objects if isinstance(item, BoxSpec)]
        self._bodies = {oid: Body(item, _rng(seed, f"body/{oid}")) for oid, _, item in objects
                        if isinstance(item, PersonSpec)}
        n = len(objects) + 1
        self._dropout = np.zeros(n, dtype=np.float32)
        self._albedo = np.zeros(n, dtype=np.uint16)
        self._grazing = np.zeros(n, dtype=np.float32)  # 1: the z-buffer's incidence angle applies
        for oid, _, item in objects:
            self._dropout[oid] = item.dropout
            self._albedo[oid] = round(255 * item.albedo)
            self._grazing[oid] = 0.0 if isinstance(item, PersonSpec) else 1.0
        # Rendering holds _lock; the cache has its own lock, so a finished frame can be fetched while
        # the next one renders (the emulator renders ahead on another thread).
        self._lock = threading.Lock()
        self._cache_lock = threading.Lock()
        self._units: OrderedDict[tuple[float, ...], _Unit] = OrderedDict()
        self._static: OrderedDict[tuple[Any, ...], _Static] = OrderedDict()
        self._frames: OrderedDict[tuple[Any, ...], _Frame] = OrderedDict()
        self.stage_seconds = {stage: 0.0 for stage in STAGES}
        self.stage_counts = {stage: 0 for stage in STAGES}

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickled (for the render worker process) as what it is made of: caches and locks stay behind.
        return (type(self), (self.spec, self.seed))

    def __repr__(self) -> str:
        return f"<WorldScene {self.name!r} seed={self.seed} {len(self.spec.people)} people>"

    @property
    def initial_sensor(self) -> SensorState:
        r = self.spec.robot
        return SensorState(self.spec.sensor.tilt_deg, (r.x_m, r.y_m, r.yaw_deg))

    def time_of(self, k: int) -> float:
        """Scene time (s) shown by frame k."""
        return (k / FPS) % self.spec.duration_s

    def _unit(self, calibration: Calibration) -> _Unit:
        key = _cal_key(calibration)
        unit = self._units.get(key)
        if unit is None or unit.calibration != calibration:
            unit = _Unit(self.seed, calibration, self.spec.noise)
            self._units[key] = unit
            while len(self._units) > 2:
                self._units.popitem(last=False)
        return unit

    def _tick(self, stage: str, t0: float) -> float:
        now = time.perf_counter()
        self.stage_seconds[stage] += now - t0
        self.stage_counts[stage] += 1
        return now

    def _cached(self, k: int, calibration: Calibration, sensor: SensorState | None) -> _Frame | None:
        key = (_cal_key(calibration), sensor or self.initial_sensor, k)
        with self._cache_lock:
            frame = self._frames.get(key)
            if frame is not None:
                self._frames.move_to_end(key)
            return frame

    def _frame(self, k: int, calibration: Calibration, sensor: SensorState | None) -> tuple[_Unit, _Frame]:
        """Frame k (from the cache, or rendered); call with ``_lock`` held."""
        sensor = sensor or self.initial_sensor
        unit = self._unit(calibration)
        key = (_cal_key(calibration), sensor, k)
        frame = self._cached(k, calibration, sensor)
        if frame is not None:
            return unit, frame
        t0 = time.perf_counter()
        pose = camera_pose(self.spec.sensor, sensor)
        skey = (_cal_key(calibration), pose.key())
        static = self._static.get(skey)
        if static is None:
            base = render_static(self._planes, self._boxes, unit.rays, pose)
            static = _Static(base, unit.measure.prepare(base.z, base.label, base.cosi, self._dropout, self._grazing))
            self._static[skey] = static
            while len(self._static) > self._STATIC_CACHE:
                self._static.popitem(last=False)
        layer = static.layer.copy()
        t0 = self._tick("static", t0)
        t = self.time_of(k)
        bodies = {oid: body.pose(t) for oid, body in self._bodies.items()}
        boxes = []
        for oid, body in bodies.items():
            region = render_capsules(layer, body.capsules, oid, unit.rays, pose)
            if region is not None:
                rows, cols = region
                boxes.append((rows.start, rows.stop, cols.start, cols.stop))
        t0 = self._tick("people", t0)
        if boxes:
            maps, changed = unit.measure.update(static.maps, layer.z, layer.label, layer.cosi, self._dropout,
                                                self._grazing, boxes)
        else:
            maps, changed = static.maps, []
        raw = unit.measure.measure(maps, k).raw
        raw.setflags(write=False)
        self._tick("measure", t0)
        frame = _Frame(pose, static, layer.z, layer.label, maps.shadow, changed, raw, bodies)
        with self._cache_lock:
            self._frames[key] = frame
            while len(self._frames) > self._FRAME_CACHE:
                self._frames.popitem(last=False)
        return unit, frame

    def _ir(self, unit: _Unit, frame: _Frame) -> np.ndarray:
        static = frame.static
        if static.ir is None:
            base = static.layer
            static.ir = unit.ir.render(base.z, base.label, static.maps.shadow, self._albedo)
        ir = static.ir.copy()
        for box in frame.changed:
            unit.ir.render_block(ir, frame.z, frame.label, frame.shadow, self._albedo, box)
        return ir

    def render(self, stream: str, k: int, calibration: Calibration,
               sensor: SensorState | None = None) -> np.ndarray:
        """Frame k: ``"depth"`` -> raw 11-bit (480, 640), 2047 = none; ``"ir"`` -> 10-bit (488, 640).
        The arrays are read-only (they are cached)."""
        if stream not in ("depth", "ir"):
            raise ValueError(f"unknown stream {stream!r}; expected 'depth' or 'ir'")
        frame = self._cached(k, calibration, sensor)
        if frame is not None:
            if stream == "depth":
                return frame.raw
            if frame.ir is not None:
                return frame.ir
        with self._lock:
            unit, frame = self._frame(k, calibration, sensor)
            if stream == "depth":
                return frame.raw
            if frame.ir is None:
                t0 = time.perf_counter()
                frame.ir = self._ir(unit, frame)
                frame.ir.setflags(write=False)
                self._tick("ir", t0)
            return frame.ir

    def render_mm(self, k: int) -> np.ndarray:
        """Measured depth of frame k in mm (uint16, 0 = no reading), initial sensor state, the seed's
        calibration."""
        calibration = Calibration.for_seed(self.seed)
        raw = self.render("depth", k, calibration)
        mm = np.rint(self._unit(calibration).model.mm_from_raw(raw)).astype(np.uint16)
        mm[raw == 2047] = 0
        return mm

    def truth(self, k: int, sensor: SensorState | None = None, calibration: Calibration | None = None) -> Truth:
        calibration = calibration or Calibration.for_seed(self.seed)
        with self._lock:
            unit, frame = self._frame(k, calibration, sensor)
            return build_truth(self.spec, frame.label, frame.raw, unit.model, unit.rays, frame.pose, frame.bodies)

    def geometry(self, k: int, calibration: Calibration | None = None,
                 sensor: SensorState | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The noise-free geometry of frame k, for tests and tools: true depth (m, float32, inf where
        nothing), labels (int16) and the projector shadow (bool)."""
        calibration = calibration or Calibration.for_seed(self.seed)
        with self._lock:
            _, frame = self._frame(k, calibration, sensor)
            return frame.z.copy(), frame.label.copy(), frame.shadow.copy()
