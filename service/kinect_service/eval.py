"""``kinectd eval tracking|clusters``: cluster detection and tracking measured against ground truth.

``eval tracking`` runs, in one process and without a network, emulator → driver → the service's
default lossless depth codec (encode + decode, exactly the bytes a worker gets) → detection → the
clusters JSON → tracking, and scores each frame against the emulator's ground truth. Frames are first
captured (and encoded) as fast as the emulator gives them, then processed one by one with the
emulator idle, so the timings are not shared with rendering and the result does not depend on the
machine's speed (ages come from the device timestamps).

Per frame, a person counts as visible with ≥ 1 500 labelled pixels:

* **person recall** — visible people for which some cluster's box has IoU ≥ 0.5 with theirs;
* **fragments per person** — clusters whose area lies ≥ 50 % inside one visible person, per visible
  person;
* **unmatched clusters per frame** — clusters with less than 50 % of their area on any one object;
* **ID switches** — a person's matched track changing between the frames it is matched in, over all
  people; its matched track is that of the best-IoU cluster (IoU ≥ 0.5) among the clusters lying
  ≥ 50 % on it (so an occluder, whose box can overlap the box of a person split around it, is not
  taken for them);
* **target kept** — the scene's target (else the first person) is selected at the pixel of its
  ``centroid_m`` in the first frame it is visible; then, over the frames it is visible, the share in
  which the target track's box has IoU ≥ 0.5 with its box;
* **target RMSE, outlier ratio** (seed 001): over those frames, the distance between the published
  target position and the truth's ``centroid_m``; errors > 0.3 m (or no position) are outliers, their
  ratio is N_outliers / N_frames, and the RMSE is over the others;
* **ms per frame** — detection (depth → metres, detection, clusters JSON) and tracking (JSON parse,
  update), wall clock, one thread.

``eval clusters`` runs the detection on real depth images (``depth_codecs.io``), writes overlays and,
for PCD files with a ``label`` field (mOSD), scores the clusters per labelled object (best-match
pixel IoU).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import depth_codecs
import kinect_driver as kd
from depth_codecs.io import RealFrame, lzf_decompress, real_frames
from kinect_driver.depth import Calibration

from .perception import ClustersProcess, DetectionParams, Tracker, TrackingParams, parse_clusters
from .perception.clusters import Detection, Intrinsics, detect
from .perception.overlay import draw_clusters
from .serve import DEFAULT_CODECS

__all__ = ["TrackingEval", "add_arguments", "evaluate_clusters", "evaluate_tracking", "parse_overrides", "run"]

VISIBLE_PIXELS = 1500
IOU_MATCH = 0.5
INSIDE_SHARE = 0.5
OUTLIER_M = 0.3
OVERLAY_LIMIT = 400  # PNGs per run at most, by default (--overlay-limit)
#: PCD frames (PCL/OpenNI, registered to RGB): fx = fy = 525, principal point (319.5, 239.5)
OPENNI_INTRINSICS = Intrinsics(525.0, 525.0, 319.5, 239.5)
REPORT_KEYS = ("person_recall", "fragments_per_person", "unmatched_per_frame", "id_switches", "id_switches_per_1000",
               "target_kept", "target_rmse_m", "outlier_ratio", "ms_per_frame", "detect_ms", "track_ms", "frames")


def box_iou(a: Any, b: Any) -> float:
    """IoU of two [x0, y0, x1, y1] boxes (x1, y1 exclusive)."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


# --- capture -----------------------------------------------------------------------------------------
@dataclass
class Capture:
    """Encoded frames of one emulated run, with the emulator kept open for its ground truth."""

    emulator: Any
    calibration: Calibration
    frames: list[bytes]
    dropped: int

    def truth(self, timestamp: int) -> Any:
        return self.emulator.truth(timestamp)

    def close(self) -> None:
        self.emulator.close()


def capture(scene: str, seed: int, count: int, codec: str = DEFAULT_CODECS["depth"]) -> Capture:
    """``count`` depth frames from the emulated scene through the driver, encoded with ``codec``."""
    from kinect_driver.emulator import Emulator

    emu = Emulator(scene=scene, seed=seed, pace="unpaced")
    try:
        frames: list[bytes] = []
        last_seq = None
        dropped = 0
        with kd.open(backend=emu) as dev:
            calibration = Calibration.from_dict(dev.calibration)
            with dev.start_depth("11bit", queue_size=64) as stream:
                while len(frames) < count:
                    f = stream.read(timeout=10.0)
                    if last_seq is not None and f.seq != last_seq + 1:
                        dropped += f.seq - last_seq - 1
                    last_seq = f.seq
                    frames.append(depth_codecs.encode(f.data, codec, units="disparity", meta={
                        "seq": f.seq, "timestamp": f.timestamp, "host_time_ns": f.host_time_ns}))
        return Capture(emu, calibration, frames, dropped)
    except BaseException:
        emu.close()
        raise


# --- tracking evaluation -------------------------------------------------------------------------------
@dataclass
class TrackingEval:
    """Accumulates the per-frame scores of one run (see the module doc)."""

    frames: int = 0
    visible: int = 0  # visible person-frames
    found: int = 0
    fragments: int = 0
    clusters: int = 0
    unmatched: int = 0
    id_switches: int = 0
    target_frames: int = 0
    target_kept: int = 0
    target_errors: list[float] = field(default_factory=list)  # m; inf = no position published
    detect_ms: list[float] = field(default_factory=list)
    track_ms: list[float] = field(default_factory=list)
    last_track: dict[int, int] = field(default_factory=dict)  # person id → its last matched track
    per_person: dict[str, list[int]] = field(default_factory=dict)  # name → [visible, found, fragments, switches]
    switch_log: list[tuple[int, str, int, int]] = field(default_factory=list)

    def report(self) -> dict[str, Any]:
        errors = np.asarray(self.target_errors, dtype=np.float64)
        inliers = errors[errors <= OUTLIER_M]
        total = np.asarray(self.detect_ms) + np.asarray(self.track_ms)
        return {
            "person_recall": self.found / self.visible if self.visible else None,
            "fragments_per_person": self.fragments / self.visible if self.visible else None,
            "unmatched_per_frame": self.unmatched / self.frames if self.frames else None,
            "id_switches": self.id_switches,
            "id_switches_per_1000": 1000.0 * self.id_switches / self.frames if self.frames else None,
            "target_kept": self.target_kept / self.target_frames if self.target_frames else None,
            "target_rmse_m": float(np.sqrt(np.mean(inliers**2))) if inliers.size else None,
            "outlier_ratio": float(np.mean(errors > OUTLIER_M)) if errors.size else None,
            "ms_per_frame": float(total.mean()) if total.size else None,
            "detect_ms": float(np.mean(self.detect_ms)) if self.detect_ms else None,
            "track_ms": float(np.mean(self.track_ms)) if self.track_ms else None,
            "frames": self.frames,
            # beyond the fixed keys
            "target_error_sd_m": float(np.std(inliers)) if inliers.size else None,  # seed 001's formula
            "detect_ms_median": float(np.median(self.detect_ms)) if self.detect_ms else None,
            "track_ms_median": float(np.median(self.track_ms)) if self.track_ms else None,
            "ms_per_frame_median": float(np.median(total)) if total.size else None,
            "ms_per_frame_p95": float(np.percentile(total, 95)) if total.size else None,
            "clusters_per_frame": self.clusters / self.frames if self.frames else None,
            "target_frames": self.target_frames,
            "per_person": {name: {"visible": v, "recall": round(f / v, 4) if v else None,
                                  "fragments": round(g / v, 3) if v else None, "id_switches": sw}
                           for name, (v, f, g, sw) in sorted(self.per_person.items())},
        }


def _contingency(detection: Detection, labels: np.ndarray) -> np.ndarray:
    """(clusters + 1) × (objects + 1) pixel counts: row c + 1 is cluster c, column j object j."""
    n = len(detection.clusters)
    lut = np.zeros(int(detection.labels.max()) + 1, np.int64)
    for i, c in enumerate(detection.clusters):
        lut[c.label] = i + 1
    columns = int(labels.max()) + 1
    joint = np.bincount((lut[detection.labels] * columns + labels).ravel(), minlength=(n + 1) * columns)
    return joint.reshape(n + 1, columns)


def _selection_pixel(pixel: tuple[float, float], labels: np.ndarray, target_id: int) -> tuple[float, float]:
    """Where the evaluation clicks to select the target: the pixel of its 3-D centroid, unless that
    pixel shows something else (a person coming into the image shows an arm and a foot, and the
    centroid of those falls on the crate behind), then the target's own pixel nearest to it."""
    u, v = pixel
    h, w = labels.shape
    col, row = min(max(int(u), 0), w - 1), min(max(int(v), 0), h - 1)
    if labels[row, col] == target_id:
        return u, v
    rows, cols = np.nonzero(labels == target_id)
    if rows.size == 0:
        return u, v
    k = int(np.argmin((cols + 0.5 - u) ** 2 + (rows + 0.5 - v) ** 2))
    return float(cols[k]), float(rows[k])


def _project(point: Any, k: Intrinsics) -> tuple[float, float]:
    x, y, z = point
    return k.fx * x / z + k.cx, k.fy * y / z + k.cy


def evaluate_tracking(scene: str, seed: int = 1, frames: int = 1800, *,
                      detection: DetectionParams | None = None, tracking: TrackingParams | None = None,
                      overlay_dir: Path | None = None, overlay_every: int = 30, overlay_limit: int = OVERLAY_LIMIT,
                      progress: bool = False) -> dict[str, Any]:
    """Run and score one scene; returns the report (the keys of the JSON line)."""
    cv2.setNumThreads(1)  # timings for one core, as a worker uses it
    started = time.monotonic()
    cap = capture(scene, seed, frames)
    try:
        report = _score(cap, detection, tracking, overlay_dir, overlay_every, overlay_limit, progress)
    finally:
        cap.close()
    report.update(scene=scene, seed=seed, frames_dropped=cap.dropped, wall_s=round(time.monotonic() - started, 1))
    return report


def _score(cap: Any, detection: DetectionParams | None, tracking: TrackingParams | None,
           overlay_dir: Path | None, overlay_every: int, overlay_limit: int, progress: bool) -> dict[str, Any]:
    process = ClustersProcess(cap.calibration, detection)
    intrinsics = Intrinsics.from_calibration(cap.calibration)
    tracker = Tracker(tracking)
    ev = TrackingEval()
    target_id: int | None = None  # ground truth id of the target person
    selected = False
    overlays, limit_told = 0, False
    if overlay_dir is not None:
        overlay_dir.mkdir(parents=True, exist_ok=True)
    for index, data in enumerate(cap.frames):
        frame = depth_codecs.decode(data)
        t0 = time.perf_counter()
        result = json.dumps(process(frame))  # what the worker publishes
        t1 = time.perf_counter()
        update = tracker.update(parse_clusters(json.loads(result)), frame.timestamp)
        t2 = time.perf_counter()
        ev.detect_ms.append((t1 - t0) * 1000)
        ev.track_ms.append((t2 - t1) * 1000)
        det = process.last
        truth = cap.truth(frame.timestamp)
        people = [o for o in truth.objects if o.kind == "person"]
        if target_id is None and people:
            target = next((o for o in people if o.target), people[0])
            target_id = target.id
        visible = {o.id: o for o in people if o.pixels >= VISIBLE_PIXELS}
        if not selected and target_id in visible and visible[target_id].centroid_m is not None:
            u, v = _selection_pixel(_project(visible[target_id].centroid_m, intrinsics), truth.labels, target_id)
            tracker.select_pixel(u, v)
            selected = True
            update = tracker.current()  # the same frame, now with the target known
        event = _score_frame(ev, det, update, truth, visible, target_id if selected else None, index)
        wanted = overlay_dir is not None and (index % overlay_every == 0 or bool(event))
        if wanted and overlays == overlay_limit and not limit_told:
            print(f"overlays: {overlay_limit} written, the limit (--overlay-limit); frame {index} and later not drawn",
                  file=sys.stderr, flush=True)
            limit_told = True
        if wanted and overlays < overlay_limit:
            caption = f"#{index} seq {frame.seq}: {len(det.clusters)} clusters, target {tracker.target}"
            if event:
                caption += f" - {event}"
            boxes = [o.bbox for o in visible.values()]
            image = draw_clusters(process._converter.metres(frame.array, frame.units), det, update.ids,
                                  tracker.target, boxes, caption)
            cv2.imwrite(str(overlay_dir / f"frame{index:05d}.png"), image)
            overlays += 1
        if progress and index % 100 == 0:
            print(f"  frame {index}/{len(cap.frames)}", file=sys.stderr, flush=True)
    report = ev.report()
    report["id_switch_frames"] = [f"#{i} {name}: {a}->{b}" for i, name, a, b in ev.switch_log][:50]
    report["reidentified"] = tracker.reidentified
    report["held"] = tracker.held
    report["inherited"] = tracker.inherited
    return report


def _score_frame(ev: TrackingEval, det: Detection, update: Any, truth: Any, visible: dict[int, Any],
                 target_id: int | None, index: int) -> str:
    """Add one frame to ``ev``; returns a short note of what went wrong in it (for overlays), or ''."""
    notes = []
    ev.frames += 1
    ev.clusters += len(det.clusters)
    joint = _contingency(det, truth.labels)
    areas = joint[1:].sum(axis=1).astype(np.float64)
    share = joint[1:, 1:] / np.maximum(areas, 1)[:, None]  # cluster × object
    ev.unmatched += int(np.count_nonzero(share.max(axis=1, initial=0.0) < INSIDE_SHARE)) if len(det.clusters) else 0
    boxes = [c.bbox for c in det.clusters]
    for pid, person in visible.items():
        tally = ev.per_person.setdefault(person.name, [0, 0, 0, 0])
        ev.visible += 1
        tally[0] += 1
        if pid - 1 < share.shape[1]:
            pieces = int(np.count_nonzero(share[:, pid - 1] >= INSIDE_SHARE))
            ev.fragments += pieces
            tally[2] += pieces
        ious = [box_iou(b, person.bbox) for b in boxes]
        if ious and max(ious) >= IOU_MATCH:
            ev.found += 1
            tally[1] += 1
        else:
            notes.append(f"{person.name} not found")
        # the person's track: that of its best-IoU cluster among those mostly on it (not an occluder
        # whose box happens to overlap a box split around it)
        own = [i for i in range(len(boxes)) if pid - 1 < share.shape[1] and share[i, pid - 1] >= INSIDE_SHARE
               and ious[i] >= IOU_MATCH]
        if own:
            track = update.ids[max(own, key=lambda i: ious[i])]
            previous = ev.last_track.get(pid)
            if previous is not None and previous != track:
                ev.id_switches += 1
                tally[3] += 1
                ev.switch_log.append((index, person.name, previous, track))
                notes.append(f"{person.name} {previous}->{track}")
            ev.last_track[pid] = track
    if target_id is not None and target_id in visible:
        person = visible[target_id]
        ev.target_frames += 1
        box = next((t["bbox"] for t in update.tracks if t["id"] == update.target), None)  # all its pieces
        if box is not None and box_iou(box, person.bbox) >= IOU_MATCH:
            ev.target_kept += 1
        else:
            notes.append("target lost")
        if update.target_position is not None and person.centroid_m is not None:
            ev.target_errors.append(math.dist(update.target_position, person.centroid_m))
        else:
            ev.target_errors.append(math.inf)
    return ", ".join(notes)


# --- real frames ---------------------------------------------------------------------------------------
def _pcd_labels(path: Path) -> np.ndarray | None:
    """The ``label`` field of an organized binary(_compressed) PCD as an H×W int64 array, or None."""
    data = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = data.index(b"\n", pos)
        key, *values = data[pos:end].decode("ascii", "replace").split()
        pos = end + 1
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    fields = header["FIELDS"]
    if "label" not in fields:
        return None
    sizes = [int(s) for s in header["SIZE"]]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
    n = width * height
    i = fields.index("label")
    if sizes[i] != 4 or counts[i] != 1 or header["TYPE"][i] != "U":
        return None
    body = data[pos:]
    if header["DATA"][0] == "binary_compressed":
        csize, usize = (int(v) for v in np.frombuffer(body, "<u4", 2))
        raw = lzf_decompress(body[8:8 + csize], usize)
        offset = sum(s * c * n for s, c in zip(sizes[:i], counts[:i]))
        labels = np.frombuffer(raw, "<u4", count=n, offset=offset)
    elif header["DATA"][0] == "binary":
        record = np.dtype([(f"f{j}", f"V{s * c}") for j, (s, c) in enumerate(zip(sizes, counts))])
        labels = np.frombuffer(body, record, count=n)[f"f{i}"].view("<u4")
    else:
        return None
    return labels.astype(np.int64).reshape(height, width)


def _objects_of_mosd(labels: np.ndarray) -> np.ndarray:
    """mOSD instance labels → objects: 0 none, 1..9 the table (→ 1), 10k..10k+9 object k (→ k)."""
    out = np.where(labels >= 10, labels // 10, np.minimum(labels, 1))
    return out


def _intrinsics_for(path: Path) -> Intrinsics:
    if path.suffix == ".pcd":
        return OPENNI_INTRINSICS
    text = path.parent / "camera-intrinsics.txt"  # 7-Scenes
    if text.exists():
        k = np.loadtxt(text)
        return Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))
    return Intrinsics.from_calibration(Calibration())


def real_depth(data: Path) -> Iterator[tuple[RealFrame, np.ndarray, Intrinsics]]:
    """The real frames under ``data`` that have depth: (frame, float32 metres with NaN = none,
    the intrinsics of its dataset)."""
    for real in real_frames(data):
        if real.mm is None:
            continue
        metres = real.mm.astype(np.float32) / 1000.0
        metres[real.mm == 0] = np.nan
        yield real, metres, _intrinsics_for(real.path)


def evaluate_clusters(data: Path, overlay_dir: Path | None = None,
                      params: DetectionParams | None = None) -> Iterator[dict[str, Any]]:
    """Per real frame: its clusters (and, with labels, the best-match IoU per object); overlays."""
    cv2.setNumThreads(1)
    if overlay_dir is not None:
        overlay_dir.mkdir(parents=True, exist_ok=True)
    for real, metres, intrinsics in real_depth(data):
        t0 = time.perf_counter()
        det = detect(metres, intrinsics, params)
        ms = (time.perf_counter() - t0) * 1000
        row: dict[str, Any] = {"file": str(real.path.relative_to(data)) if real.path.is_relative_to(data) else str(real.path),
                               "dataset": real.dataset, "clusters": len(det.clusters), "detect_ms": round(ms, 2),
                               "areas": sorted((c.area for c in det.clusters), reverse=True)[:8]}
        truth_boxes: list[list[int]] = []
        labels = _pcd_labels(real.path) if real.path.suffix == ".pcd" else None
        if labels is not None:
            row.update(_score_labels(det, _objects_of_mosd(labels)))
            for obj in np.unique(_objects_of_mosd(labels)):
                if obj == 0:
                    continue
                ys, xs = np.nonzero(_objects_of_mosd(labels) == obj)
                truth_boxes.append([int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1])
        if overlay_dir is not None:
            name = real.path.name.replace(".", "_") + ".png"
            caption = f"{real.path.name}: {len(det.clusters)} clusters"
            if "mean_best_iou" in row:
                caption += f", mean best IoU {row['mean_best_iou']:.2f}"
            cv2.imwrite(str(overlay_dir / f"{real.dataset}_{name}"), draw_clusters(metres, det, None, None, truth_boxes,
                                                                                   caption))
        yield row


def _score_labels(det: Detection, objects: np.ndarray) -> dict[str, Any]:
    """Best-match pixel IoU per labelled object (clusters against objects)."""
    joint = _contingency(det, objects)
    cluster_area = joint[1:].sum(axis=1)
    object_area = joint.sum(axis=0)
    best: dict[str, float] = {}
    for obj in range(1, joint.shape[1]):
        if object_area[obj] == 0:
            continue
        inter = joint[1:, obj]
        union = cluster_area + object_area[obj] - inter
        iou = inter / np.maximum(union, 1)
        best["table" if obj == 1 else f"object{obj - 1}"] = round(float(iou.max()) if iou.size else 0.0, 3)
    values = list(best.values())
    return {"best_iou": best, "mean_best_iou": round(float(np.mean(values)), 3) if values else None,
            "objects_found": sum(v >= IOU_MATCH for v in values), "objects": len(values)}


# --- command line --------------------------------------------------------------------------------------
def parse_overrides(pairs: list[str] | None, what: str) -> dict[str, Any]:
    """``NAME=VALUE`` pairs (values as JSON where they parse: numbers, true/false, null) → a dict."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"--{what} takes NAME=VALUE, got {pair!r}")
        try:
            out[name] = json.loads(value)
        except ValueError:
            out[name] = value
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="eval", required=True, metavar="WHAT")
    p = sub.add_parser("tracking", help="detection + tracking on an emulated scene, scored against its ground truth")
    p.add_argument("--scene", required=True, metavar="NAME_OR_FILE", help="a built-in scene or a scene file")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--frames", type=int, default=1800, metavar="N")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    p.add_argument("--save-overlay", type=Path, metavar="DIR", help="write PNGs of clusters and tracks on the depth")
    p.add_argument("--overlay-every", type=int, default=30, metavar="N",
                   help="an overlay every N frames, plus frames with an ID switch or a lost target (default 30)")
    p.add_argument("--overlay-limit", type=int, default=OVERLAY_LIMIT, metavar="N",
                   help=f"write at most N overlays; a line on stderr says where they stopped (default {OVERLAY_LIMIT})")
    p.add_argument("--detect", action="append", metavar="NAME=VALUE", help="a detection parameter (repeatable)")
    p.add_argument("--track", action="append", metavar="NAME=VALUE", help="a tracking parameter (repeatable)")
    p.set_defaults(func=run)
    p = sub.add_parser("clusters", help="detection on real depth images: overlays, and scores where labels exist")
    p.add_argument("--data", type=Path, required=True, metavar="DIR", help="a folder of depth images (as shared/data/real)")
    p.add_argument("--save-overlay", type=Path, metavar="DIR", help="write PNGs of the clusters")
    p.add_argument("--json", action="store_true", help="one JSON line per frame, then a summary line")
    p.add_argument("--detect", action="append", metavar="NAME=VALUE", help="a detection parameter (repeatable)")
    p.set_defaults(func=run)


def _format(value: Any, percent: bool = False) -> str:
    if value is None:
        return "-"
    if percent:
        return f"{100 * value:.1f} %"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def run(args: argparse.Namespace) -> int:
    detection = DetectionParams.from_mapping(parse_overrides(args.detect, "detect"))
    if args.eval == "clusters":
        rows = list(evaluate_clusters(args.data, args.save_overlay, detection))
        scored = [r for r in rows if r.get("mean_best_iou") is not None]
        for r in rows:
            print(json.dumps(r) if args.json else
                  f"{r['file']}: {r['clusters']} clusters in {r['detect_ms']:.1f} ms"
                  + (f", best IoU per object {r['best_iou']}, found {r['objects_found']}/{r['objects']}" if "best_iou" in r else ""))
        summary = {"frames": len(rows),
                   "mean_best_iou": round(float(np.mean([r["mean_best_iou"] for r in scored])), 3) if scored else None,
                   "objects_found": sum(r["objects_found"] for r in scored), "objects": sum(r["objects"] for r in scored),
                   "detect_ms_median": round(float(np.median([r["detect_ms"] for r in rows])), 2) if rows else None}
        print(json.dumps(summary) if args.json else f"summary: {summary}")
        return 0
    tracking = TrackingParams.from_mapping(parse_overrides(args.track, "track"))
    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    report = evaluate_tracking(args.scene, args.seed, args.frames, detection=detection, tracking=tracking,
                               overlay_dir=args.save_overlay, overlay_every=max(1, args.overlay_every),
                               overlay_limit=max(0, args.overlay_limit),
                               progress=not args.json)
    lines = [
        f"scene {args.scene}, seed {args.seed}: {report['frames']} frames ({report['frames_dropped']} dropped in capture)",
        f"  person recall         {_format(report['person_recall'], True)}",
        f"  fragments / person    {_format(report['fragments_per_person'])}",
        f"  unmatched / frame     {_format(report['unmatched_per_frame'])}",
        f"  ID switches           {report['id_switches']} ({_format(report['id_switches_per_1000'])} per 1000 frames)",
        f"  target kept           {_format(report['target_kept'], True)}",
        f"  target RMSE           {_format(report['target_rmse_m'])} m, outliers {_format(report['outlier_ratio'], True)}",
        f"  ms / frame            {_format(report['ms_per_frame'])} (detect {_format(report['detect_ms'])}, "
        f"track {_format(report['track_ms'])}; median {_format(report['ms_per_frame_median'])})",
    ]
    print("\n".join(lines), flush=True)
    if args.json:
        print(json.dumps(report))
    return 0
