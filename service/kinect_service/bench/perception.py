"""Perception: detection (per stage) and tracking milliseconds per 640×480 frame, on one core.

``kinectd bench perception [--quick] [--scene S] [--seed N] [--frames N] [--data DIR]``: the scene's
frames are captured first (emulator → driver → the default lossless codec, as ``kinectd eval
tracking`` does), then each frame goes through what the clusters worker and the tracker do — decode,
depth → metres, :func:`detect` (its stages timed by ``detect(timings=...)``), the clusters JSON, the
tracker fed from that JSON — with OpenCV on one thread. Figures are medians and means over the frames
(the first ten are warm-up), and ``detect_plus_track_ms`` is the issue's goal (≤ 16 ms). With ``--data``
(default ``../shared/data/real`` when it exists) detection is also timed on the real depth frames.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

import depth_codecs

from ..eval import capture, real_depth
from ..perception import Tracker, clusters_json, parse_clusters
from ..perception.clusters import STAGES, DetectionParams, Intrinsics, detect
from ..perception.frames import DepthConverter
from . import emit

WARMUP = 10
REAL_DATA = Path("../shared/data/real")
GOAL_MS = 16.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="120 frames instead of 600, two real frames")
    parser.add_argument("--scene", default="chase", help="the emulator's scene (default chase)")
    parser.add_argument("--seed", type=int, default=1, help="the scene's seed (default 1)")
    parser.add_argument("--frames", type=int, default=None, help="frames to time (default 600; 120 with --quick)")
    parser.add_argument("--data", default=None,
                        help=f"real depth frames to time detection on (default {REAL_DATA} if it exists; "
                             "'' for none)")


def _figures(name: str, values: list[float], **extra: object) -> None:
    a = np.asarray(values)
    emit("perception", name, float(np.median(a)), unit="ms", mean=round(float(a.mean()), 3),
         p95=round(float(np.percentile(a, 95)), 3), **extra)


def bench_scene(scene: str, seed: int, frames: int) -> None:
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    cap = capture(scene, seed, frames + WARMUP)
    captured_s = time.perf_counter() - t0
    try:
        converter, intrinsics = DepthConverter(cap.calibration), Intrinsics.from_calibration(cap.calibration)
        params = DetectionParams()
        tracker = Tracker()
        rows: dict[str, list[float]] = {k: [] for k in ("decode", "metres", *STAGES, "detect", "json",
                                                         "track", "detect_plus_track")}
        clusters = 0
        for index, data in enumerate(cap.frames):
            t0 = time.perf_counter()
            frame = depth_codecs.decode(data)
            t1 = time.perf_counter()
            metres = converter.metres(frame.array, frame.units)
            t2 = time.perf_counter()
            stages: dict[str, float] = {}
            det = detect(metres, intrinsics, params, timings=stages)
            t3 = time.perf_counter()
            text = json.dumps(clusters_json(det.clusters))
            t4 = time.perf_counter()
            tracker.update(parse_clusters(json.loads(text)), frame.timestamp)
            t5 = time.perf_counter()
            if index < WARMUP:
                continue
            clusters += len(det.clusters)
            for key, seconds in (("decode", t1 - t0), ("metres", t2 - t1), ("detect", t3 - t2), ("json", t4 - t3),
                                 ("track", t5 - t4), ("detect_plus_track", t5 - t1), *stages.items()):
                rows[key].append(seconds * 1000)
    finally:
        cap.close()
    where = {"scene": scene, "seed": seed, "frames": frames}
    emit("perception", "capture_s", captured_s, unit="s", note="emulator -> driver -> codec, before timing", **where)
    for stage in STAGES:
        if rows[stage]:
            _figures(f"detect_{stage}_ms", rows[stage], **where)
    _figures("decode_ms", rows["decode"], note="the default lossless codec", **where)
    _figures("metres_ms", rows["metres"], note="disparity -> float32 metres", **where)
    _figures("detect_ms", rows["detect"], clusters_per_frame=round(clusters / max(1, frames), 2), **where)
    _figures("json_ms", rows["json"], note="the clusters payload, masks included", **where)
    _figures("track_ms", rows["track"], note="the tracker fed from the JSON", **where)
    _figures("detect_plus_track_ms", rows["detect_plus_track"], goal=GOAL_MS,
             note="metres + detection + JSON + tracking: what eval tracking reports as ms_per_frame", **where)


def bench_real(data: Path, limit: int | None) -> None:
    cv2.setNumThreads(1)
    times: list[float] = []
    shapes: set[tuple[int, int]] = set()
    for _real, metres, intrinsics in real_depth(data):
        detect(metres, intrinsics)  # warm-up of this size
        t0 = time.perf_counter()
        detect(metres, intrinsics)
        times.append((time.perf_counter() - t0) * 1000)
        shapes.add(metres.shape)
        if limit is not None and len(times) >= limit:
            break
    if times:
        _figures("detect_real_ms", times, frames=len(times), data=str(data),
                 sizes=sorted(f"{w}x{h}" for h, w in shapes))


def run(args: argparse.Namespace) -> int:
    frames = args.frames if args.frames is not None else (120 if args.quick else 600)
    if frames < 1:
        raise SystemExit("--frames must be at least 1")
    bench_scene(args.scene, args.seed, frames)
    data = Path(args.data) if args.data else None  # '' = none
    if args.data is None and REAL_DATA.is_dir():
        data = REAL_DATA
    if data is not None:
        if not data.is_dir():
            raise SystemExit(f"--data: no such folder: {data}")
        bench_real(data, 2 if args.quick else None)
    return 0
