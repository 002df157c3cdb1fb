"""``kinectd bench codecs`` on a tiny folder: it runs, checks exactness, prints what it promises."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from codecframes import REAL

from kinect_driver.depth import DEFAULT_CALIBRATION, raw_to_mm
from kinect_service.bench import codecs as bench


def test_mm_to_disparity_inverts_the_table() -> None:
    table = DEFAULT_CALIBRATION.raw_to_mm_table
    raw = np.arange(0, 1000, dtype=np.uint16)
    ok = table[raw] > 0
    mm = table[raw][ok]
    back = bench.mm_to_disparity(mm)
    np.testing.assert_array_equal(raw_to_mm(back), mm)  # exact where the table is one-to-one
    assert bench.mm_to_disparity(np.array([0, 1, 60000], np.uint16)).tolist() == [2047, 2047, 2047]


def _args(data: Path, **kw) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    ns = parser.parse_args(["--data", str(data), "--quick", "--emulator-frames", "1"])
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def _tiny(tmp_path: Path) -> Path:
    src = REAL / "7scenes_redkitchen_tsdf_fusion" / "frame-000150.depth.png"
    if not src.exists():
        pytest.skip(f"real frame not found: {src}")
    (tmp_path / "seven").mkdir()
    mm = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)[::4, ::4]  # a quarter-size real frame keeps it fast
    cv2.imwrite(str(tmp_path / "seven" / "frame-000150.depth.png"), mm)
    return tmp_path


def test_bench_json_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.run(_args(_tiny(tmp_path))) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    rows = [r for r in lines if r["bench"] == "codecs"]
    sets = {r["set"] for r in rows}
    assert {"real mm", "real disparity", "real m", "emulator disparity", "emulator mm"} <= sets
    names = {r["codec"] for r in rows}
    assert {"kdz", "rvl", "png16", "raw", "png8", "jpeg8", "OpenCV PNG16 L1", "OpenCV PNG16 L3",
            "zstd 1 raw bytes", "ROS 32FC1 inverse depth + PNG L3"} <= names
    for r in rows:
        assert r["exact"] in (True, None) and r["value"] > 0 and r["encode_ms"] >= 0
        if r["codec"] in ("png8", "jpeg8"):
            assert r["nan_flips"] == 0
    accept = [r for r in lines if r["bench"] == "acceptance" and r["against"] == "OpenCV PNG16 L3"]
    assert len(accept) == 1 and accept[0]["bytes_limit"] == 0.8 and accept[0]["value"] <= 0.8


def test_bench_markdown_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plot = None
    try:
        import matplotlib  # noqa: F401

        plot = str(tmp_path / "codecs.png")
    except ImportError:
        pass
    assert bench.run(_args(_tiny(tmp_path), format="markdown", plot=plot, emulator_frames=0)) == 0
    out = capsys.readouterr().out
    assert "| codec | bytes/frame |" in out and "**real mm**" in out and "`kdz`" in out
    if plot:
        assert Path(plot).stat().st_size > 10_000
