"""``kinectd bench perception`` on a few emulator frames: every stage is reported, inside detection."""

from __future__ import annotations

import json

from kinect_service.bench import perception as bench
from kinect_service.perception.clusters import STAGES


def test_the_bench_reports_every_stage_within_the_detection_it_times(capsys) -> None:
    bench.bench_scene("chase", 1, 12)
    figures = {d["metric"]: d for d in map(json.loads, capsys.readouterr().out.splitlines())}
    assert all(d["bench"] == "perception" and d["frames"] == 12 for k, d in figures.items() if k != "capture_s")
    stages = [figures[f"detect_{stage}_ms"] for stage in STAGES]
    detect, total = figures["detect_ms"], figures["detect_plus_track_ms"]
    assert all(s["value"] > 0 for s in stages)
    assert sum(s["mean"] for s in stages) <= detect["mean"] + 0.01  # the stages are parts of detect() (means to 3 places)
    assert detect["mean"] + figures["track_ms"]["mean"] <= total["mean"] + 0.01
    assert detect["clusters_per_frame"] > 0 and total["goal"] == bench.GOAL_MS
