"""``kinectd eval tracking`` and ``kinectd eval clusters`` as a user runs them (subprocesses)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from kinect_service.eval import REPORT_KEYS

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT.parent / "shared" / "data" / "real"
# the keys issue 6 fixes for the --json line
DOCUMENTED_KEYS = ("person_recall", "fragments_per_person", "unmatched_per_frame", "id_switches",
                   "id_switches_per_1000", "target_kept", "target_rmse_m", "outlier_ratio", "ms_per_frame",
                   "detect_ms", "track_ms", "frames")
RATIOS = ("person_recall", "target_kept", "outlier_ratio")


def kinectd(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "kinect_service.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return done


def test_eval_tracking_json_ends_with_the_documented_figures(tmp_path):
    overlays = tmp_path / "overlays"
    done = kinectd("eval", "tracking", "--scene", "walk", "--frames", "90", "--json", "--save-overlay", str(overlays))
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert REPORT_KEYS == DOCUMENTED_KEYS
    missing = set(DOCUMENTED_KEYS) - set(report)
    assert not missing, f"the JSON line lacks {sorted(missing)}"
    assert report["frames"] == 90
    for key in RATIOS:
        assert report[key] is None or 0.0 <= report[key] <= 1.0, (key, report[key])
    assert report["person_recall"] is not None  # the walker is visible in the first 3 s
    assert isinstance(report["id_switches"], int) and report["id_switches"] >= 0
    assert report["id_switches_per_1000"] == pytest.approx(1000 * report["id_switches"] / 90)
    for key in ("fragments_per_person", "unmatched_per_frame"):
        assert report[key] >= 0
    assert report["target_rmse_m"] is None or report["target_rmse_m"] >= 0
    for key in ("ms_per_frame", "detect_ms", "track_ms"):
        assert isinstance(report[key], int | float) and math.isfinite(report[key]) and report[key] > 0
    assert report["ms_per_frame"] == pytest.approx(report["detect_ms"] + report["track_ms"], rel=1e-6)
    pngs = sorted(overlays.glob("*.png"))
    assert pngs  # every 30 frames, and frames where something went wrong
    image = cv2.imread(str(pngs[0]))
    assert image is not None and image.shape == (480, 640, 3)


def test_eval_tracking_stops_overlays_at_the_limit_and_says_where(tmp_path):
    overlays = tmp_path / "overlays"
    done = kinectd("eval", "tracking", "--scene", "walk", "--frames", "12", "--save-overlay", str(overlays),
                   "--overlay-every", "1", "--overlay-limit", "5")
    assert sorted(p.name for p in overlays.glob("*.png")) == [f"frame{i:05d}.png" for i in range(5)]
    assert "overlays: 5 written, the limit (--overlay-limit); frame 5 and later not drawn" in done.stderr
    assert done.stderr.count("overlays:") == 1


def test_eval_clusters_writes_an_overlay_per_real_frame(tmp_path):
    data = tmp_path / "real"
    picks = {
        "tum_rgbd_open3d_sample": ["TUM_depth.png"],
        "7scenes_redkitchen_tsdf_fusion": ["frame-000150.depth.png", "camera-intrinsics.txt"],
        "pcl_mosd_subset": ["test3.pcd"],
    }
    sizes = {}
    for folder, names in picks.items():
        if not (REAL / folder).is_dir():
            pytest.skip(f"{REAL / folder} is missing")
        (data / folder).mkdir(parents=True)
        for name in names:
            shutil.copy(REAL / folder / name, data / folder / name)
    sizes["tum_rgbd_open3d_sample"] = cv2.imread(str(data / "tum_rgbd_open3d_sample" / "TUM_depth.png"),
                                                 cv2.IMREAD_UNCHANGED).shape[:2]
    sizes["7scenes_redkitchen_tsdf_fusion"] = cv2.imread(
        str(data / "7scenes_redkitchen_tsdf_fusion" / "frame-000150.depth.png"), cv2.IMREAD_UNCHANGED).shape[:2]
    sizes["pcl_mosd_subset"] = (480, 640)  # an organized 640×480 cloud
    out = tmp_path / "overlays"
    done = kinectd("eval", "clusters", "--data", str(data), "--save-overlay", str(out), "--json")
    lines = [json.loads(line) for line in done.stdout.strip().splitlines()]
    rows, summary = lines[:-1], lines[-1]
    assert summary["frames"] == len(rows) == 3
    assert all(r["clusters"] >= 1 for r in rows)
    mosd = next(r for r in rows if r["dataset"] == "pcl_mosd_subset")
    assert mosd["objects"] >= 1 and 0 <= mosd["mean_best_iou"] <= 1  # scored against its labels
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 3
    for dataset, shape in sizes.items():
        written = [p for p in pngs if p.name.startswith(dataset + "_")]
        assert len(written) == 1, (dataset, [p.name for p in pngs])
        image = cv2.imread(str(written[0]))
        assert image is not None and image.shape == (*shape, 3), (written[0].name, image.shape)


def test_the_evaluation_clicks_on_the_target_itself():
    from kinect_service.eval import _selection_pixel
    labels = np.zeros((480, 640), np.int32)
    labels[100:200, 0:20] = 3  # an arm coming in at the border
    labels[400:440, 0:30] = 3  # a foot
    labels[250:350, 0:80] = 7  # the crate between them, where the centroid of arm and foot falls
    assert _selection_pixel((25.0, 300.0), labels, 3) == (24.0, 400.0)  # the nearest of its own pixels (the foot)
    assert _selection_pixel((10.5, 150.5), labels, 3) == (10.5, 150.5)  # on the target: as it is
    assert _selection_pixel((10.0, 150.0), labels, 9) == (10.0, 150.0)  # no such pixel: as it is
