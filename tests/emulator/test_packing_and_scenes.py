"""Pixel packing (reference §4.3 golden vectors), the mm <-> raw depth model, and the scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from isoharness import unpack

from kinect_driver.emulator import BUILTIN_SCENES, Emulator, frame_for
from kinect_driver.emulator.depthmodel import MAX_MM, MIN_MM, Calibration, DepthModel
from kinect_driver.emulator.packing import pack10, pack11
from kinect_driver.emulator.scenes import PatternScene, ReplayScene, make_scene

REAL = Path("/work/shared/data/real/7scenes_redkitchen_tsdf_fusion")


@pytest.mark.parametrize("pixels,hexbytes", [
    ([0, 1, 2, 3, 1024, 2047, 100, 1500], "00 00 04 01 00 38 01 FF C3 25 DC"),
    ([1, 2, 3, 4, 5, 6, 7, 8], "00 20 08 01 80 40 0A 01 80 38 08"),
    ([2047] * 8, "FF FF FF FF FF FF FF FF FF FF FF"),
])
def test_pack11_golden(pixels, hexbytes):
    assert pack11(np.array(pixels, dtype=np.uint16)).tobytes() == bytes.fromhex(hexbytes)


@pytest.mark.parametrize("pixels,hexbytes", [
    ([1023, 0, 341, 682], "FF C0 05 56 AA"),
    ([1, 2, 3, 4], "00 40 20 0C 04"),
])
def test_pack10_golden(pixels, hexbytes):
    assert pack10(np.array(pixels, dtype=np.uint16)).tobytes() == bytes.fromhex(hexbytes)


def test_packing_round_trips_against_bitstream_unpacker():
    rng = np.random.default_rng(3)
    v11 = rng.integers(0, 2048, 640 * 8, dtype=np.uint16)
    assert np.array_equal(unpack(pack11(v11).tobytes(), 11, v11.size), v11)
    v10 = rng.integers(0, 1024, 640 * 4, dtype=np.uint16)
    assert np.array_equal(unpack(pack10(v10).tobytes(), 10, v10.size), v10)
    with pytest.raises(ValueError):
        pack11(np.zeros(7, dtype=np.uint16))


def test_depth_model_formula_and_inverse():
    cal = Calibration(7.5, 2.4, 120.0, 0.1052, 200, 0, 0, 0, {})
    model = DepthModel(cal)
    # Reference §5.2 illustration (libfreenect formula column).
    for raw, mm in [(500, 583), (700, 885), (800, 1194), (900, 1833), (1000, 3948)]:
        assert abs(float(model.mm_from_raw(raw)) - mm) < 1.0
    mm = np.arange(MIN_MM, MAX_MM + 1, dtype=np.uint16)
    raw = model.raw11(mm)
    assert raw.max() <= 2046 and np.all(np.diff(raw.astype(int)) >= 0)
    # Rounded to the nearest code: each mm lies in its code's interval [f(raw - 1/2), f(raw + 1/2)].
    lo = model.mm_from_raw(raw.astype(float) - 0.5)
    hi = model.mm_from_raw(raw.astype(float) + 0.5)
    assert np.all((lo - 1e-6 <= mm) & (mm <= hi + 1e-6))
    recovered = model.mm_from_raw(raw.astype(float))
    assert np.all(np.abs(recovered - mm) <= (hi - lo))
    assert model.raw11(np.array([0, MIN_MM - 1, MAX_MM + 1, 65535], dtype=np.uint16)).tolist() == [2047] * 4
    assert model.raw10(np.array([0, 1000], dtype=np.uint16)).tolist() == [1023, int(model.raw11(np.uint16(1000))) >> 1]


def test_calibration_profile_is_json_and_seeded():
    import json

    with Emulator(seed=11) as emu:
        cal = emu.calibration
    assert json.loads(json.dumps(cal)) == cal
    assert set(cal["registration"]) >= {"dx_center", "ax", "dydydy_start"} and len(cal["registration"]) == 29
    assert 196 <= cal["const_shift"] <= 204 and cal["pad_info"]["start_lines"] == 0


def test_pattern_scene_truth_and_holes():
    scene = PatternScene(seed=2)
    cal = Calibration.for_seed(2)
    depth = scene.render("depth", 40, cal)
    mm = scene.render_mm(40)
    truth = scene.truth(40)
    assert depth.shape == (480, 640) and depth.dtype == np.uint16
    assert np.array_equal(depth == 2047, mm == 0)
    assert 0.01 < (depth == 2047).mean() < 0.2  # window, panel, dropout and shadows
    assert truth.labels.shape == (480, 640)
    kinds = {o["kind"] for o in truth.objects}
    assert kinds <= {"bar", "box", "disc"} and len(kinds) >= 2
    for obj in truth.objects:
        x0, y0, x1, y1 = obj["bbox"]
        inside = truth.labels[y0:y1, x0:x1] == obj["id"]
        assert inside.any() and inside[0].any() and inside[-1].any() and inside[:, 0].any() and inside[:, -1].any()
        assert (truth.labels == obj["id"]).sum() == inside.sum()
        on_object = (truth.labels == obj["id"]) & (mm > 0)
        assert np.all(mm[on_object] == obj["depth_mm"])
    # The shapes move.
    assert not np.array_equal(scene.render("depth", 41, cal), depth)


def test_pattern_incremental_render_equals_full_conversion():
    scene = PatternScene(seed=5)
    cal = Calibration.for_seed(5)
    model = scene.depth_model(cal)
    for k in (0, 17, 123, 999):
        mm = scene.render_mm(k)
        assert np.array_equal(scene.render("depth", k, cal), model.raw11(mm))
        assert np.array_equal(scene.render("ir", k, cal), scene.ir_from_mm(mm))


def test_pattern_ir_falls_off_and_is_dark_in_holes():
    scene = PatternScene(seed=1)
    cal = Calibration.for_seed(1)
    ir = scene.render("ir", 10, cal)
    mm = scene.render_mm(10)
    assert ir.shape == (488, 640) and ir.max() <= 1023
    body = ir[4:484]
    holes = body[mm == 0]
    near = body[(mm > 0) & (mm < 1500)]
    far = body[mm > 3000]
    assert holes.max() <= 6
    assert np.percentile(near, 95) > 2 * np.percentile(far, 95)


def test_frame_for_is_a_pure_function():
    a = frame_for("pattern", 3, "depth", "11bit", 12)
    b = frame_for("pattern", 3, "depth", "11bit", 12)
    assert np.array_equal(a, b)
    ten = frame_for("pattern", 3, "depth", "10bit", 12)
    assert np.array_equal(ten == 1023, a == 2047) and np.array_equal(ten[a != 2047], a[a != 2047] >> 1)
    ir = frame_for("pattern", 3, "ir", "ir", 12)
    assert ir.shape == (488, 640)
    with pytest.raises(ValueError):
        frame_for("pattern", 3, "ir", "11bit", 0)


def test_unknown_scene_lists_builtins():
    with pytest.raises(ValueError) as err:
        make_scene("rooms", 1)
    assert all(name in str(err.value) for name in BUILTIN_SCENES)
    with pytest.raises(ValueError):
        Emulator(scene="nope")


@pytest.mark.skipif(not REAL.is_dir(), reason="real 7-Scenes frames not present")
def test_replay_of_real_frames():
    import cv2

    scene = ReplayScene(1, REAL, scale=1)
    files = scene.files
    assert len(files) == 25 and all(p.name.endswith(".depth.png") for p in files)  # colour PNG skipped
    cal = Calibration.for_seed(1)
    model = scene.depth_model(cal)
    image = cv2.imread(str(files[3]), cv2.IMREAD_UNCHANGED)
    raw = scene.render("depth", 3, cal)
    valid = (image > 0) & (image < 65535) & (image >= MIN_MM) & (image <= MAX_MM)
    assert np.array_equal(raw != 2047, valid)
    recovered = model.mm_from_raw(raw[valid].astype(float))
    assert np.percentile(np.abs(recovered - image[valid]), 99) < 60
    assert np.array_equal(scene.render("depth", 3 + 25, cal), raw)  # looped
    half = ReplayScene(1, REAL, scale=2).render_mm(3)
    assert abs(int(half[valid].astype(int).mean()) - int(image[valid].astype(int).mean() / 2)) <= 1
    with pytest.raises(ValueError):
        ReplayScene(1, REAL / "nope")
