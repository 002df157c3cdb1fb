"""Per-frame ground truth of a rendered world: labels, and per object its box, pixel count, centroid
(of the pixels with a reading, back-projected through the emulator's own calibration), and for people
the body centre and joints in the camera frame."""

from __future__ import annotations

import numpy as np

from ..depthmodel import RAW_NONE_11, DepthModel
from ..scenes import DEPTH_SHAPE, Truth, TruthObject
from .bodies import BodyPose
from .geometry import CX, CY, CameraPose, Rays
from .schema import BoxSpec, SceneSpec

__all__ = ["build_truth"]


def _triple(p: np.ndarray) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])


def build_truth(spec: SceneSpec, labels: np.ndarray, raw: np.ndarray, model: DepthModel, rays: Rays,
                pose: CameraPose, bodies: dict[int, BodyPose]) -> Truth:
    """Truth of one frame from its labels (int16), its raw codes and the people's poses (world frame)."""
    h, w = DEPTH_SHAPE
    objects = spec.objects
    n = len(objects) + 1
    flat = labels.ravel().astype(np.intp)
    pixels = np.bincount(flat, minlength=n)
    rows = np.zeros((n, h), dtype=bool)
    cols = np.zeros((n, w), dtype=bool)
    rows[labels, np.arange(h)[:, None]] = True
    cols[labels, np.arange(w)[None, :]] = True
    valid = (raw != RAW_NONE_11).ravel()
    z = np.zeros(h * w)
    z[valid] = model.mm_from_raw(raw.ravel()[valid]) / 1000.0
    u = np.broadcast_to(np.arange(w, dtype=np.float64)[None, :], DEPTH_SHAPE).ravel()
    v = np.broadcast_to(np.arange(h, dtype=np.float64)[:, None], DEPTH_SHAPE).ravel()
    seen = np.bincount(flat[valid], minlength=n)
    sz = np.bincount(flat[valid], weights=z[valid], minlength=n)
    sx = np.bincount(flat[valid], weights=((u[valid] - CX) / rays.f) * z[valid], minlength=n)
    sy = np.bincount(flat[valid], weights=((v[valid] - CY) / rays.f) * z[valid], minlength=n)
    out = []
    for oid, kind, item in objects:
        bbox = None
        if pixels[oid]:
            r = np.flatnonzero(rows[oid])
            c = np.flatnonzero(cols[oid])
            bbox = [int(c[0]), int(r[0]), int(c[-1]) + 1, int(r[-1]) + 1]
        centroid = None
        depth = None
        if seen[oid]:
            centroid = (float(sx[oid] / seen[oid]), float(sy[oid] / seen[oid]), float(sz[oid] / seen[oid]))
            depth = 1000.0 * centroid[2]
        center = None
        joints: dict[str, tuple[float, float, float]] = {}
        if kind == "person":
            body = bodies[oid]
            center = _triple(pose.to_camera(body.center))
            joints = {name: _triple(pose.to_camera(p)) for name, p in body.joints.items()}
        elif isinstance(item, BoxSpec):
            c3 = np.array([item.center[0], item.center[1], item.z_m + item.size[2] / 2.0])
            center = _triple(pose.to_camera(c3))
        out.append(TruthObject(id=oid, kind=kind, name=item.name, target=bool(getattr(item, "target", False)),
                               bbox=bbox, pixels=int(pixels[oid]), centroid_m=centroid, body_center_m=center,
                               joints=joints, depth_mm=depth))
    return Truth(labels=labels.astype(np.int32), objects=out)
