"""Ray casting into a z-buffer: floors, walls, boxes (the static layer) and people's capsules.

Everything is vectorized numpy on float32. Rays have z = 1 in the camera frame, so the ray parameter
at a hit is the depth z in metres. Static geometry fills the whole frame (cached per camera pose);
each capsule is intersected only inside its screen-space bounding box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scenes import DEPTH_SHAPE
from .bodies import Capsule
from .geometry import CX, CY, CameraPose, Rays
from .schema import BoxSpec, PlaneSpec

__all__ = ["Layer", "render_capsules", "render_static"]

NEAR_M = 0.05  # nothing nearer than this is rendered


@dataclass
class Layer:
    """A z-buffer: depth (m, float32, +inf = nothing), object label (int16, 0 = nothing) and the cosine
    of the incidence angle (float32, 1 where nothing or unknown)."""

    z: np.ndarray
    label: np.ndarray
    cosi: np.ndarray

    @classmethod
    def empty(cls) -> Layer:
        return cls(np.full(DEPTH_SHAPE, np.inf, dtype=np.float32), np.zeros(DEPTH_SHAPE, dtype=np.int16),
                   np.ones(DEPTH_SHAPE, dtype=np.float32))

    def copy(self) -> Layer:
        """A copy for drawing people into: z and labels are copied, the incidence cosines shared
        (people do not write them; their pixels' grazing is switched off per label instead)."""
        return Layer(self.z.copy(), self.label.copy(), self.cosi)

    def merge(self, region: tuple[slice, slice], t: np.ndarray, label: int, cosi: np.ndarray | float) -> None:
        """Keep ``t`` (depth over ``region``) where it is nearer than what the buffer holds."""
        z = self.z[region]
        closer = t < z
        np.copyto(z, t, where=closer)
        np.copyto(self.label[region], np.int16(label), where=closer)
        np.copyto(self.cosi[region], np.asarray(cosi, dtype=np.float32), where=closer)


def _world_dirs(rays: Rays, pose: CameraPose, rows: slice, cols: slice) -> tuple[np.ndarray, ...]:
    """World-frame directions (x, y, z components) of the rays in a region; each component is
    x[u] * R[0, j] + y[v] * R[1, j] + R[2, j] (rays have camera z = 1)."""
    x, y = rays.x[cols], rays.y[rows]
    r = pose.rotation.astype(np.float32)
    return tuple(x[None, :] * r[0, j] + (y * r[1, j] + r[2, j])[:, None] for j in range(3))


def _project_bbox(points_cam: np.ndarray, rays: Rays, grow_px: float) -> tuple[slice, slice] | None:
    """Screen box of camera-frame points (all in front of the camera), grown by ``grow_px``; None if
    it misses the image."""
    z = points_cam[:, 2]
    u = CX + rays.f * points_cam[:, 0] / z
    v = CY + rays.f * points_cam[:, 1] / z
    h, w = DEPTH_SHAPE
    x0, x1 = max(0, math.floor(u.min() - grow_px)), min(w, math.ceil(u.max() + grow_px) + 1)
    y0, y1 = max(0, math.floor(v.min() - grow_px)), min(h, math.ceil(v.max() + grow_px) + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    return slice(y0, y1), slice(x0, x1)


def _plane(layer: Layer, plane: PlaneSpec, label: int, dirs: tuple[np.ndarray, ...], dnorm: np.ndarray,
           pose: CameraPose) -> None:
    wx, wy, wz = dirs
    c = pose.position
    with np.errstate(divide="ignore", invalid="ignore"):
        if plane.kind == "floor":
            t = np.float32(plane.z_m - c[2]) / wz
            hit = t > NEAR_M
            cosi = np.abs(wz) / dnorm
        else:
            assert plane.start is not None and plane.end is not None and plane.height_m is not None
            p0 = np.asarray(plane.start, dtype=np.float64)
            along = np.asarray(plane.end, dtype=np.float64) - p0
            length = float(np.hypot(*along))
            along /= length
            normal = np.array([-along[1], along[0]])
            den = wx * np.float32(normal[0]) + wy * np.float32(normal[1])
            t = np.float32(normal @ (p0 - c[:2])) / den
            s = np.float32(along @ (c[:2] - p0)) + t * (wx * np.float32(along[0]) + wy * np.float32(along[1]))
            zc = np.float32(c[2]) + t * wz
            hit = (t > NEAR_M) & (s >= 0) & (s <= length) & (zc >= plane.z_m) & (zc <= plane.z_m + plane.height_m)
            cosi = np.abs(den) / dnorm
    t = np.where(hit, t, np.float32(np.inf))
    layer.merge((slice(None), slice(None)), t, label, cosi)


def _box(layer: Layer, box: BoxSpec, label: int, rays: Rays, pose: CameraPose) -> None:
    yaw = math.radians(box.yaw_deg)
    axes = np.array([[math.cos(yaw), math.sin(yaw), 0.0], [-math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    half = np.asarray(box.size, dtype=np.float64) / 2.0
    center = np.array([box.center[0], box.center[1], box.z_m + half[2]])
    corners = center + (np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half) @ axes
    cam = pose.to_camera(corners)
    if cam[:, 2].max() < NEAR_M:
        return
    region = (slice(None), slice(None)) if cam[:, 2].min() < NEAR_M else _project_bbox(cam, rays, 2.0)
    if region is None:
        return
    rows, cols = region
    wx, wy, wz = _world_dirs(rays, pose, rows, cols)
    origin = axes @ (pose.position - center)
    near = far = None
    face = np.zeros(wx.shape, dtype=np.int8)
    local_dirs = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(3):
            d = wx * np.float32(axes[j, 0]) + wy * np.float32(axes[j, 1]) + wz * np.float32(axes[j, 2])
            local_dirs.append(d)
            inv = np.float32(1.0) / d
            t1 = (np.float32(-half[j] - origin[j])) * inv
            t2 = (np.float32(half[j] - origin[j])) * inv
            tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
            # A ray parallel to a slab and outside it never enters: inv = inf makes t1, t2 = -inf/+inf
            # or NaN (0 * inf); treat NaN as "outside".
            tn = np.where(np.isnan(tn), np.float32(np.inf), tn)
            tf = np.where(np.isnan(tf), np.float32(-np.inf), tf)
            if near is None:
                near, far = tn, tf
            else:
                assert far is not None
                face = np.where(tn > near, np.int8(j), face)
                near = np.maximum(near, tn)
                far = np.minimum(far, tf)
    assert near is not None and far is not None
    hit = (near <= far) & (near > NEAR_M)
    t = np.where(hit, near, np.float32(np.inf))
    dnorm = np.sqrt(rays.dd[rows, cols])
    cosi = np.abs(np.choose(face, local_dirs)) / dnorm
    layer.merge(region, t, label, cosi)


def render_static(planes: list[tuple[int, PlaneSpec]], boxes: list[tuple[int, BoxSpec]], rays: Rays,
                  pose: CameraPose) -> Layer:
    """Floors, walls and boxes seen from ``pose``."""
    layer = Layer.empty()
    everywhere = (slice(None), slice(None))
    dirs = _world_dirs(rays, pose, *everywhere)
    dnorm = np.sqrt(rays.dd)
    for label, plane in planes:
        _plane(layer, plane, label, dirs, dnorm, pose)
    for label, box in boxes:
        _box(layer, box, label, rays, pose)
    return layer


def render_capsules(layer: Layer, capsules: tuple[Capsule, ...], label: int, rays: Rays,
                    pose: CameraPose) -> tuple[slice, slice] | None:
    """Draw one body's capsules into ``layer``; returns the screen box they cover (None: out of view)."""
    h, w = DEPTH_SHAPE
    ends = pose.to_camera(np.array([[c.a, c.b] for c in capsules]).reshape(-1, 3)).reshape(-1, 2, 3)
    radius = np.array([c.radius for c in capsules])
    z = ends[:, :, 2]
    zmin = z.min(axis=1) - radius
    with np.errstate(divide="ignore", invalid="ignore"):
        u = CX + rays.f * ends[:, :, 0] / z
        v = CY + rays.f * ends[:, :, 1] / z
        grow = rays.f * radius / zmin + 1.0
    x0 = np.floor(u.min(axis=1) - grow)
    x1 = np.ceil(u.max(axis=1) + grow) + 1
    y0 = np.floor(v.min(axis=1) - grow)
    y1 = np.ceil(v.max(axis=1) + grow) + 1
    near = zmin < NEAR_M  # too close for a screen box: the whole frame
    x0[near], y0[near], x1[near], y1[near] = 0, 0, w, h
    seen = (z.max(axis=1) + radius >= NEAR_M) & (x1 > 0) & (y1 > 0) & (x0 < w) & (y0 < h)
    box = [w, h, 0, 0]
    for i in np.flatnonzero(seen).tolist():
        rows = slice(int(max(0, y0[i])), int(min(h, y1[i])))
        cols = slice(int(max(0, x0[i])), int(min(w, x1[i])))
        t = _capsule_hits(ends[i, 0], ends[i, 1], float(radius[i]), capsules[i].caps, rays, rows, cols)
        zr = layer.z[rows, cols]
        closer = t < zr
        np.copyto(zr, t, where=closer)
        np.copyto(layer.label[rows, cols], np.int16(label), where=closer)
        box = [min(box[0], cols.start), min(box[1], rows.start), max(box[2], cols.stop), max(box[3], rows.stop)]
    if box[0] >= box[2]:
        return None
    return slice(box[1], box[3]), slice(box[0], box[2])


def _capsule_hits(a: np.ndarray, b: np.ndarray, r: float, caps: tuple[bool, bool], rays: Rays,
                  rows: slice, cols: slice) -> np.ndarray:
    """Depth (m) of the nearest hit of each ray in the region with the capsule a-b of radius r (camera
    frame, rays d from the origin), +inf for a miss.

    Body: with n the unit axis, project onto the plane normal to it: |t d⊥ - A⊥|² = r², where
    |d⊥|² = d·d - (d·n)² and d⊥·A⊥ = d·A - (d·n)(A·n); the hit counts if its axial coordinate
    t (d·n) - A·n lies on the segment. End spheres where ``caps`` says they can be seen. NaNs (no real
    root) fail every comparison, so they need no separate test.
    """
    f32 = np.float32
    x, y = rays.x[cols], rays.y[rows]
    dd = rays.dd[rows, cols]
    ax, ay, az = (float(v) for v in a)
    bx, by, bz = (float(v) for v in b)
    length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    if length < 1e-9:
        n = (0.0, 0.0, 1.0)
        length = 0.0
    else:
        n = ((bx - ax) / length, (by - ay) / length, (bz - az) / length)
    an = ax * n[0] + ay * n[1] + az * n[2]
    aa, bb = ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz
    c_perp = aa - an * an - r * r
    with np.errstate(invalid="ignore", divide="ignore"):
        p = x[None, :] * f32(n[0]) + (y * f32(n[1]) + f32(n[2]))[:, None]   # d . n
        q = x[None, :] * f32(ax) + (y * f32(ay) + f32(az))[:, None]         # d . A
        a2 = dd - p * p
        b2 = q - p * f32(an)
        disc = b2 * b2
        disc -= a2 * f32(c_perp)
        t = b2 - np.sqrt(disc)
        t /= a2
        s = t * p
        s -= f32(an)
        t[~((s >= 0) & (s <= f32(length)))] = np.inf
        for use, at_b, ee in ((caps[0], False, aa), (caps[1], True, bb)):
            if not use:
                continue
            de = q + f32(length) * p if at_b else q                            # d . end
            hs = de * de
            hs -= dd * f32(ee - r * r)
            ts = de - np.sqrt(hs)
            ts /= dd
            np.fmin(t, ts, out=t)
    t[t < NEAR_M] = np.inf
    return t
