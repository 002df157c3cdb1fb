"""Real Kinect depth frames (7-Scenes) replayed through the emulator come out of the driver in mm,
equal to the recording up to the 11-bit disparity quantisation."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import kinect_driver as kd

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "7scenes_redkitchen_tsdf_fusion"


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real frames not found at {REAL}")
def test_replayed_real_frames_survive_the_wire_to_quantisation():
    files = sorted(REAL.glob("*.depth.png"))[:4]
    with kd.open(f"emu://replay?dir={REAL}&pace=unpaced") as dev, dev.start_depth("mm") as depth:
        frames = [depth.read(timeout=5.0) for _ in range(len(files))]
        table = dev.depth_calibration.raw_to_mm_table.astype(np.int64)
    assert [f.seq for f in frames] == list(range(len(files)))
    for frame, path in zip(frames, files):
        recorded = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(np.int64)
        got = frame.data.astype(np.int64)
        in_range = (recorded >= 500) & (recorded <= 7000)
        assert in_range.mean() > 0.5
        assert np.all(got[in_range] > 0), "every recorded reading in range must arrive"
        assert np.all(got[(recorded == 0) | (recorded == 65535)] == 0), "holes stay holes"
        # half the step between neighbouring raw codes bounds the quantisation error (+1 mm: both
        # sides round to whole millimetres)
        monotonic = int(np.argmax(table == 0))  # the table rises from raw 0 up to the formula's pole
        raw = np.clip(np.searchsorted(table[:monotonic], got[in_range]), 1, monotonic - 2)
        step = np.maximum(table[raw + 1] - table[raw], table[raw] - table[raw - 1])
        error = np.abs(got[in_range] - recorded[in_range])
        bad = error > (step + 1) // 2 + 1
        assert not bad.any(), f"{bad.sum()} pixels beyond quantisation, e.g. error {error[bad][:5]} step {step[bad][:5]}"
