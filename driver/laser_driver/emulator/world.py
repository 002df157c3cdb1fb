"""What the emulated laser sees: a horizontal slice of a scene, ray cast from the laser's mount.

A scene for the laser is anything with this small interface (:class:`LaserScene`):

* ``name``, ``duration_s`` (the scene loops), ``noise`` (False: exact ranges, no random dropouts);
* ``mount``: the scanner on the robot base, ``(x_m, y_m, z_m, yaw_deg)``;
* ``robot``: the base's initial pose in the world, ``(x_m, y_m, yaw_deg)``;
* ``primitives(t, z)``: the geometry at scene time ``t`` that a horizontal plane at height ``z`` can
  hit: vertical segments (walls, box sides) and 3-D capsules (people's limbs), with object ids and
  dropout rates.

Two kinds are provided. :class:`KinectWorld` wraps a world of the Kinect emulator
(``kinect_driver.emulator.scene``: rooms, boxes and walking people, docs/scenes.md), so laser and
depth see the same people in the same places at the same scene time, with the same object ids as
the depth ground truth. :class:`SimpleRoom` is a built-in room with one walking person that needs
nothing else (``"laser_room"``).

Ray casting is vectorized over every beam and primitive at once: segment intersections in 2-D, and the
exact ray–capsule intersection in 3-D for the people (horizontal rays at the mount's height).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["LASER_SCENES", "KinectWorld", "LaserScene", "Primitives", "SimpleRoom", "cast", "cast_segments",
           "load_laser_scene"]

#: the laser's default mount when a scene names none: 12 cm ahead of the base centre, 25 cm up
DEFAULT_MOUNT = (0.12, 0.0, 0.25, 0.0)


@dataclass(frozen=True)
class Primitives:
    """Geometry a horizontal scan plane can hit.

    ``segments``: (S, 4) x0, y0, x1, y1 of vertical surfaces crossing the plane, ``segment_ids`` (S,).
    ``capsule_a``, ``capsule_b`` (C, 3) axis ends, ``capsule_r`` (C,) radii, ``capsule_ids`` (C,).
    ``dropout``: indexed by object id, the share of beams on that object that return nothing.
    """

    segments: np.ndarray
    segment_ids: np.ndarray
    dropout: np.ndarray
    capsule_a: np.ndarray
    capsule_b: np.ndarray
    capsule_r: np.ndarray
    capsule_ids: np.ndarray


class LaserScene(Protocol):
    name: str
    duration_s: float
    noise: bool
    mount: tuple[float, float, float, float]
    robot: tuple[float, float, float]

    def primitives(self, t: float, z: float) -> Primitives: ...


def _no_capsules() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int32)


def _box_edges(cx: float, cy: float, length: float, width: float, yaw_deg: float) -> list[tuple[float, ...]]:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    corners = []
    for u, v in ((0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5)):
        x, y = u * length, v * width
        corners.append((cx + c * x - s * y, cy + s * x + c * y))
    return [(*corners[i], *corners[(i + 1) % 4]) for i in range(4)]


class KinectWorld:
    """A Kinect emulator world (``kinect_driver.emulator.scene.WorldScene``) seen by the laser.

    Walls and boxes whose height span contains the scan plane become segments; floors are never hit
    by a level scanner. People are their 15 capsules at scene time t, exactly as the depth renderer
    draws them (the same seeded gait). Object ids are the depth ground truth's.
    """

    def __init__(self, world: Any) -> None:
        spec = world.spec
        self.world = world
        self.name = spec.name
        self.duration_s = float(spec.duration_s)
        self.noise = bool(spec.noise)
        laser = spec.laser
        self.mount = DEFAULT_MOUNT if laser is None else (laser.x_m, laser.y_m, laser.z_m, laser.yaw_deg)
        self.robot = (spec.robot.x_m, spec.robot.y_m, spec.robot.yaw_deg)
        self._static: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._kinds = {oid: kind for oid, kind, _ in spec.objects}
        self._dropout = np.zeros(len(spec.objects) + 1)
        for oid, _, item in spec.objects:
            self._dropout[oid] = item.dropout

    def _static_at(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        cached = self._static.get(z)
        if cached is not None:
            return cached
        segs, ids = [], []
        for oid, kind, item in self.world.spec.objects:
            if kind == "wall":
                if item.z_m <= z <= item.z_m + item.height_m:
                    segs.append((*item.start, *item.end))
                    ids.append(oid)
            elif kind == "box" and item.z_m <= z <= item.z_m + item.size[2]:
                for edge in _box_edges(*item.center, item.size[0], item.size[1], item.yaw_deg):
                    segs.append(edge)
                    ids.append(oid)
        out = (np.asarray(segs, dtype=np.float64).reshape(-1, 4), np.asarray(ids, dtype=np.int32))
        self._static[z] = out
        return out

    def body_poses(self, t: float) -> dict[int, Any]:
        """Every person's pose at scene time t, {object id: BodyPose}."""
        public = getattr(self.world, "bodies_at", None)   # the accessor asked of the scene model
        if public is not None:
            return dict(public(t))
        # Until WorldScene exposes the poses it renders, its seeded bodies are read directly (the same
        # Body objects the depth renderer uses, so gait phase and sway agree with the depth frames).
        return {oid: body.pose(t) for oid, body in self.world._bodies.items()}

    def primitives(self, t: float, z: float) -> Primitives:
        segs, ids = self._static_at(z)
        a, b, r, cid = [], [], [], []
        for oid, pose in self.body_poses(t).items():
            for cap in pose.capsules:
                lo = min(cap.a[2], cap.b[2]) - cap.radius
                hi = max(cap.a[2], cap.b[2]) + cap.radius
                if lo <= z <= hi:
                    a.append(cap.a)
                    b.append(cap.b)
                    r.append(cap.radius)
                    cid.append(oid)
        if a:
            caps = (np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64),
                    np.asarray(r, dtype=np.float64), np.asarray(cid, dtype=np.int32))
        else:
            caps = _no_capsules()
        return Primitives(segs, ids, self._dropout, *caps)

    def kind(self, object_id: int) -> str:
        return self._kinds.get(object_id, "")


class SimpleRoom:
    """The built-in ``laser_room``: a 6 × 5 m room, a box, and one person (two legs, a torso) walking
    back and forth across the scanner's view 2 m ahead at 1 m/s, the legs swinging. Object ids: 1–4
    the walls, 5 the box, 6 the person. Needs nothing but numpy."""

    name = "laser_room"
    duration_s = 8.0
    noise = True
    mount = DEFAULT_MOUNT
    robot = (0.0, 0.0, 0.0)

    def __init__(self) -> None:
        walls = [(-1.0, 2.5, 5.0, 2.5), (5.0, 2.5, 5.0, -2.5), (5.0, -2.5, -1.0, -2.5), (-1.0, -2.5, -1.0, 2.5)]
        box = _box_edges(3.5, 1.5, 0.6, 0.4, 20.0)
        self._segments = np.asarray(walls + box, dtype=np.float64)
        self._ids = np.asarray([1, 2, 3, 4, 5, 5, 5, 5], dtype=np.int32)
        self._dropout = np.zeros(7)

    def person(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, heading, gait phase) at scene time t: walking y = −1.5 → +1.5 and back at x = 2 m."""
        t = t % self.duration_s
        half = self.duration_s / 2
        y = -1.5 + 3.0 * (t / half) if t < half else 1.5 - 3.0 * ((t - half) / half)
        heading = math.pi / 2 if t < half else -math.pi / 2
        return 2.0, y, heading, 2 * math.pi * (abs(y) / 0.7)

    def primitives(self, t: float, z: float) -> Primitives:
        x, y, heading, phase = self.person(t)
        fx, fy = math.cos(heading), math.sin(heading)
        sx, sy = -fy, fx                       # to the person's left
        a, b, r = [], [], []
        for side, offset in ((1.0, 0.0), (-1.0, math.pi)):
            swing = 0.35 * math.sin(phase + offset)
            hip = np.array([x + side * 0.1 * sx, y + side * 0.1 * sy, 0.85])
            foot = hip + np.array([swing * fx, swing * fy, -0.0]) * 0.5
            foot[2] = 0.05
            a.append(hip)
            b.append(foot)
            r.append(0.06)
        a.append(np.array([x, y, 0.9]))
        b.append(np.array([x, y, 1.5]))
        r.append(0.16)
        keep = [i for i in range(len(a)) if min(a[i][2], b[i][2]) - r[i] <= z <= max(a[i][2], b[i][2]) + r[i]]
        if keep:
            caps = (np.asarray([a[i] for i in keep]), np.asarray([b[i] for i in keep]),
                    np.asarray([r[i] for i in keep]), np.full(len(keep), 6, dtype=np.int32))
        else:
            caps = _no_capsules()
        return Primitives(self._segments, self._ids, self._dropout, *caps)


LASER_SCENES = ("laser_room",)


def load_laser_scene(scene: Any, seed: int) -> LaserScene:
    """A scene for the laser from a name, a scene file path, a Kinect ``WorldScene``, or any object
    with the :class:`LaserScene` interface.

    Names: ``laser_room`` (built in here), or any world of the Kinect emulator (``empty_room``,
    ``walk``, ``crossing``, ``chase``, or a scene file path: docs/scenes.md).

    Raises:
        ValueError: an unknown name; a scene file that does not follow the schema (``SceneError``).
    """
    if hasattr(scene, "primitives") and hasattr(scene, "mount"):
        return scene
    if hasattr(scene, "spec") and hasattr(scene.spec, "planes"):
        return KinectWorld(scene)
    if not isinstance(scene, str):
        raise ValueError(f"not a laser scene: {scene!r}")
    if scene == "laser_room":
        return SimpleRoom()
    try:
        from kinect_driver.emulator import scene as worlds
    except ImportError as err:  # the Kinect scene model is optional for the laser
        raise ValueError(f"unknown laser scene {scene!r} (the Kinect scenes cannot be loaded: {err}); "
                         f"built in: {list(LASER_SCENES)}") from err
    if scene in worlds.BUILTIN_WORLDS or worlds.is_scene_path(scene):
        return KinectWorld(worlds.load_scene(scene, seed))
    raise ValueError(f"unknown laser scene {scene!r}; scenes: {list(LASER_SCENES) + list(worlds.BUILTIN_WORLDS)} "
                     f"or a scene file path")


# -- ray casting -----------------------------------------------------------------------------------


def cast(origin: tuple[float, float, float], directions: np.ndarray, prims: Primitives,
         static: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distances (m; inf where nothing is hit) and object ids (0 = nothing) of horizontal rays from
    ``origin`` (x, y, z) along unit ``directions`` (N, 2). ``static``: the result of
    :func:`cast_segments` for the same rays, when the caller cached it (walls and boxes do not move)."""
    best, ids = cast_segments(origin, directions, prims.segments, prims.segment_ids) if static is None else static
    if not prims.capsule_r.size:
        return best, ids
    best, ids = best.copy(), ids.copy()
    rows = _capsule_candidates(origin, directions, prims)
    if rows.size:
        tcap = _capsules(*origin, directions[rows], prims.capsule_a, prims.capsule_b, prims.capsule_r)
        j = np.argmin(tcap, axis=1)
        tmin = tcap[np.arange(rows.size), j]
        closer = tmin < best[rows]
        best[rows] = np.where(closer, tmin, best[rows])
        ids[rows] = np.where(closer, prims.capsule_ids[j], ids[rows])
    return best, ids


def cast_segments(origin: tuple[float, float, float], directions: np.ndarray, segments: np.ndarray,
                  segment_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The static part of :func:`cast`: rays against vertical segments only."""
    ox, oy, _ = origin
    n = directions.shape[0]
    best = np.full(n, np.inf)
    ids = np.zeros(n, dtype=np.int32)
    if not segments.size:
        return best, ids
    dx, dy = directions[:, 0:1], directions[:, 1:2]          # (N, 1)
    px, py = segments[:, 0] - ox, segments[:, 1] - oy        # (S,)
    ex, ey = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    denom = dx * ey - dy * ex                                # (N, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom
        u = (px * dy - py * dx) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf)
    j = np.argmin(t, axis=1)
    best = t[np.arange(n), j]
    ids = np.where(np.isfinite(best), segment_ids[j], 0).astype(np.int32)
    return best, ids


def _capsule_candidates(origin: tuple[float, float, float], directions: np.ndarray, prims: Primitives) -> np.ndarray:
    """Indices of the rays that can hit any capsule: those within each capsule's angular window seen
    from the origin (its axis's angular extent widened by asin(r / distance)). A person covers a few
    degrees of the 240° scan, so most rays are skipped."""
    ox, oy, _ = origin
    a, b, r = prims.capsule_a, prims.capsule_b, prims.capsule_r
    ax, ay, bx, by = a[:, 0] - ox, a[:, 1] - oy, b[:, 0] - ox, b[:, 1] - oy
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    f = np.clip(np.where(ee > 1e-12, -(ax * ex + ay * ey) / np.maximum(ee, 1e-12), 0.0), 0.0, 1.0)
    near = np.hypot(ax + f * ex, ay + f * ey)               # distance from the origin to the axis (2-D)
    ta, tb = np.arctan2(ay, ax), np.arctan2(by, bx)
    span = (tb - ta + np.pi) % (2 * np.pi) - np.pi
    centre = ta + span / 2
    half = np.abs(span) / 2 + np.arcsin(np.clip(r / np.maximum(near, 1e-9), 0.0, 1.0)) + 1e-3
    half = np.where(near <= r, np.pi, half)                 # the origin inside a capsule's footprint
    beam = np.arctan2(directions[:, 1], directions[:, 0])
    off = np.abs((beam[:, None] - centre[None, :] + np.pi) % (2 * np.pi) - np.pi)
    return np.flatnonzero((off <= half[None, :]).any(axis=1))


def _capsules(ox: float, oy: float, oz: float, directions: np.ndarray, a: np.ndarray, b: np.ndarray,
              r: np.ndarray) -> np.ndarray:
    """Ray parameter of the first hit of each ray (N) on each capsule (C): (N, C), inf for a miss.

    The ray is o + t·d with d = (dx, dy, 0) of unit length. First the capsule's cylinder (hits whose
    foot on the axis falls between the ends), then its two end spheres.
    """
    dx, dy = directions[:, 0:1], directions[:, 1:2]
    ba = b - a                                             # (C, 3)
    oa = np.array([ox, oy, oz]) - a                        # (C, 3)
    baba = np.einsum("ij,ij->i", ba, ba)                   # (C,)
    bard = dx * ba[:, 0] + dy * ba[:, 1]                   # (N, C)
    baoa = np.einsum("ij,ij->i", ba, oa)                   # (C,)
    rdoa = dx * oa[:, 0] + dy * oa[:, 1]                   # (N, C)
    oaoa = np.einsum("ij,ij->i", oa, oa)                   # (C,)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    disc = qb * qb - qa * qc
    out = np.full(qa.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t_cyl = (-qb - root) / qa
        foot = baoa + t_cyl * bard
        cyl = (disc >= 0) & (qa > 1e-12) & (t_cyl > 0) & (foot > 0) & (foot < baba)
        out = np.where(cyl, t_cyl, out)
        for end in (a, b):
            oc = np.array([ox, oy, oz]) - end              # (C, 3)
            bq = dx * oc[:, 0] + dy * oc[:, 1]             # (N, C)
            cq = np.einsum("ij,ij->i", oc, oc) - r * r     # (C,)
            h = bq * bq - cq
            t_sph = -bq - np.sqrt(np.maximum(h, 0.0))
            sph = (h >= 0) & (t_sph > 0)
            out = np.where(sph & (t_sph < out), t_sph, out)
    return out
