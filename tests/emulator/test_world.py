"""Rendered worlds: scene files and their validator, built-in scenes, shadows, quantisation against the
driver's conversion, ground truth, determinism across processes, the sensor state."""

from __future__ import annotations

import copy
import hashlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import kinect_driver as kd
from kinect_driver.emulator import T0, Emulator, SceneError, frame_for
from kinect_driver.emulator.depthmodel import MAX_MM, MIN_MM, Calibration, DepthModel
from kinect_driver.emulator.packetizer import frame_index
from kinect_driver.emulator.scene import BUILTIN_WORLDS, load_scene, load_spec, parse_spec, scene_from_mapping
from kinect_driver.emulator.scene.bodies import JOINTS
from kinect_driver.emulator.scene.measure import DepthMeasure

DOCS = Path(__file__).resolve().parents[2] / "docs" / "scenes.md"

BOX_SCENE = {
    "duration_s": 10, "noise": False, "sensor": {"height_m": 1.0},
    "planes": [{"kind": "floor", "name": "floor"},
               {"kind": "wall", "name": "wall", "from": [3.0, 4.0], "to": [3.0, -4.0], "height_m": 3.0}],
    "boxes": [{"name": "box", "center": [1.5, 0.0], "size": [0.3, 0.4, 1.6]}],
}


def doc_example() -> dict:
    text = DOCS.read_text()
    block = re.search(r"<!-- scene-example -->\s*```json\n(.*?)```", text, re.S)
    assert block, "docs/scenes.md lost its example block"
    return json.loads(block.group(1))


def mm_of(raw: np.ndarray, seed: int) -> np.ndarray:
    model = DepthModel(Calibration.for_seed(seed))
    mm = model.mm_from_raw(raw.astype(np.float64))
    mm[raw == 2047] = 0
    return mm


# -- the schema ----------------------------------------------------------------------------------


@pytest.mark.parametrize("change, field", [
    (lambda s: s.pop("duration_s"), "duration_s"),
    (lambda s: s.update(duration_s=-1), "duration_s"),
    (lambda s: s.update(colour="red"), "colour"),
    (lambda s: s["sensor"].update(tilt_deg=40), "sensor.tilt_deg"),
    (lambda s: s["sensor"].update(height="1"), "sensor.height"),
    (lambda s: s["planes"][0].update(kind="ceiling"), "planes[0].kind"),
    (lambda s: s["planes"][1].update(to=[-1, 1.5, 0]), "planes[1].to"),
    (lambda s: s["planes"][1].update(height_m=0), "planes[1].height_m"),
    (lambda s: s["boxes"][0].update(size=[0.8, 0.5, 0]), "boxes[0].size[2]"),
    (lambda s: s["boxes"][0].update(center=[1, "a"]), "boxes[0].center[1]"),
    (lambda s: s["boxes"][0].update(dropout=1.5), "boxes[0].dropout"),
    (lambda s: s["people"][0]["path"].insert(0, {"to": [1, 1]}), "people[0].path[0]"),
    (lambda s: s["people"][0]["path"].append({"at": [1, 1]}), "people[0].path[5].at"),
    (lambda s: s["people"][0]["path"].append({"pause_s": 1, "turn_deg": 90}), "people[0].path[5]"),
    (lambda s: s["people"][0]["path"][1].update(speed_mps=0), "people[0].path[1].speed_mps"),
    (lambda s: s["people"][0]["path"][2].update(pause_s=True), "people[0].path[2].pause_s"),
    (lambda s: s["people"][0].update(height_m=3.0), "people[0].height_m"),
    (lambda s: s["people"][0].update(target="yes"), "people[0].target"),
    (lambda s: s["people"][1].update(target=True), "people[1].target"),
    (lambda s: s["people"][1].update(name="guide"), "people[1].name"),
    (lambda s: s.update(people={}), "people"),
])
def test_schema_errors_name_the_field(tmp_path, change, field):
    scene = doc_example()
    change(scene)
    with pytest.raises(SceneError) as err:
        parse_spec(scene, "room.json")
    assert err.value.field == field
    assert str(err.value).startswith(f"room.json: {field}: ")
    path = tmp_path / "room.json"
    path.write_text(json.dumps(scene))
    with pytest.raises(ValueError, match=re.escape(field)):  # SceneError is a ValueError
        Emulator(scene=str(path))


def test_unreadable_scene_files(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_spec(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{\"duration_s\": 10,,}")
    with pytest.raises(SceneError, match="not valid JSON") as err:
        Emulator(scene=str(bad))
    assert err.value.field == ""
    with pytest.raises(ValueError, match="scene"):
        Emulator(scene="nonexistent_world")


def test_scene_file_written_from_the_docs(tmp_path):
    path = tmp_path / "hallway.json"
    path.write_text(json.dumps(doc_example()))
    with Emulator(scene=str(path), seed=3) as emu:
        assert emu.scene.name == "hallway" and emu.tilt_state().angle_deg == 5.0
        assert emu.scene.spec.laser is not None and emu.scene.spec.laser.x_m == 0.15
    with Emulator.from_url(f"emu://{path}?seed=3&pace=unpaced") as emu:
        truth = emu.scene.truth(60)
    guide = truth.object("guide")
    assert guide.target and guide.kind == "person" and guide.pixels > 2000
    assert truth.target is guide
    assert {o.kind for o in truth.objects} == {"floor", "wall", "box", "person"}


def test_builtin_scenes_length_people_and_holes():
    for name in BUILTIN_WORLDS:
        scene = load_scene(name, 1)
        spec = scene.spec
        assert spec.duration_s >= 60 and spec.source and spec.source.endswith(f"{name}.json")
        assert sum(p.target for p in spec.people) == (0 if name == "empty_room" else 1)
        cal = Calibration.for_seed(1)
        for k in (0, 450, 1100, 1790):
            holes = float(np.mean(scene.render("depth", k, cal) == 2047))
            assert 0.02 <= holes <= 0.30, f"{name} frame {k}: {holes:.1%} no-reading pixels"
        if name == "empty_room":
            continue
        # Someone is clearly in view within the first 2 s.
        seen = [max(o.pixels for o in scene.truth(k).objects if o.kind == "person") for k in range(0, 61, 6)]
        assert max(seen) > 5000, f"{name}: nobody in view in the first 2 s ({seen})"
    crossing = load_scene("crossing", 1)
    far = {k: crossing.truth(k).object("far").pixels for k in range(18, 91, 6)}
    hidden = min(crossing.truth(k).object("far").pixels for k in range(50, 59, 2))
    assert hidden < 0.35 * float(np.median(list(far.values()))), "the near person hides the far one near 1.8 s"


def test_emulator_runs_every_builtin_scene():
    for name in BUILTIN_WORLDS:
        with Emulator(scene=name, seed=1) as emu:
            assert emu.scene.name == name
        with Emulator.from_url(f"emu://{name}?seed=2&pace=unpaced") as emu:
            assert emu.scene.name == name and emu.seed == 2


# -- rendering -----------------------------------------------------------------------------------


def test_shadow_falls_left_of_a_near_object():
    scene = scene_from_mapping(BOX_SCENE, 1)
    cal = Calibration.for_seed(1)
    z, labels, shadow = scene.geometry(0, cal)
    raw = scene.render("depth", 0, cal)
    rows = slice(200, 300)
    box_cols = np.flatnonzero((labels[rows] == 3).all(axis=0))
    left, right = int(box_cols[0]), int(box_cols[-1])
    f = cal.reference_distance / (2 * cal.reference_pixel_size)
    width = f * cal.dcmos_emitter_dist / 100 * (1 / 1.35 - 1 / 3.0)  # geometric shadow of the box front
    holes = raw[rows] == 2047
    assert holes[:, left - int(width) + 2:left - 1].all(), "the projector's shadow is a hole band left of the box"
    assert not holes[:, right + 1:right + 40].any(), "nothing is shadowed on the right"
    assert abs(int(shadow[250, :left].sum()) - width) <= 2
    assert (labels[250, left - int(width):left] == 2).all(), "shadowed pixels keep the wall's label"


def test_quantisation_matches_the_drivers_conversion():
    """Noise off: the driver, reading the calibration the emulator reports, recovers the true depth
    to within half a quantisation step (+1 mm for its whole-millimetre table)."""
    scene = scene_from_mapping(BOX_SCENE, 4)
    with Emulator(scene=scene, seed=4) as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("mm") as depth:
            frame = depth.read(timeout=5.0)
        table = dev.depth_calibration.raw_to_mm_table.astype(np.float64)
        k = frame_index("depth", frame.timestamp)
        true_mm = scene.geometry(k, emu._calibration)[0] * 1000.0
    got = frame.data.astype(np.float64)
    valid = got > 0
    assert valid.mean() > 0.8
    codes = np.arange(2047)
    ok = (table[1:2047] > table[:2046])
    step = np.interp(got[valid], table[:2046][ok], (table[1:2047] - table[:2046])[ok])
    err = np.abs(got[valid] - true_mm[valid])
    assert np.all(err <= step / 2 + 1.0), f"max error {err.max():.2f} mm"
    assert codes.size == 2047


def test_labels_agree_with_rendered_depth():
    scene = load_scene("chase", 2)
    cal = Calibration.for_seed(2)
    for k in (20, 400):
        z, labels, _ = scene.geometry(k, cal)
        truth = scene.truth(k)
        raw = scene.render("depth", k, cal)
        assert np.array_equal(truth.labels, labels) and truth.labels.dtype == np.int32
        mm = mm_of(raw, 2)
        inner = np.ones(labels.shape, dtype=bool)  # away from label boundaries (edge noise, fattening)
        for dy in range(-4, 5):
            for dx in range(-4, 5):
                inner &= np.roll(labels, (dy, dx), axis=(0, 1)) == labels
        valid = (mm > 0) & inner & (labels > 0)
        rel = np.abs(mm[valid] - 1000.0 * z[valid]) / (1000.0 * z[valid])
        assert np.percentile(rel, 99.9) < 0.05, "measured depth is the labelled surface's depth"
        for obj in truth.objects:
            mask = truth.labels == obj.id
            assert obj.pixels == int(mask.sum())
            if not obj.pixels:
                assert obj.bbox is None and obj.centroid_m is None
                continue
            ys, xs = np.nonzero(mask)
            assert obj.bbox == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1] == obj["bbox"]
            seen = mask & (raw != 2047)
            if not seen.any():  # the window: labelled, but it never returns a reading
                assert obj.centroid_m is None and obj.depth_mm is None
                continue
            assert abs(obj.centroid_m[2] - float(np.mean(mm[seen])) / 1000.0) < 1e-6
            if obj.kind == "person":
                assert set(obj.joints) == set(JOINTS)
                assert abs(obj.body_center_m[2] - obj.centroid_m[2]) < 0.35
                x0, y0, x1, y1 = obj.bbox
                f = cal.reference_distance / (2 * cal.reference_pixel_size)
                u = 320 + f * obj.joints["neck"][0] / obj.joints["neck"][2]
                assert x0 - 5 <= u <= x1 + 5 or obj.pixels < 3000


def test_ir_frames():
    scene = scene_from_mapping(BOX_SCENE, 1)
    cal = Calibration.for_seed(1)
    ir = scene.render("ir", 0, cal)
    z, labels, shadow = scene.geometry(0, cal)
    assert ir.shape == (488, 640) and ir.dtype == np.uint16 and ir.max() <= 1023
    body = ir[4:484]
    assert body[shadow].max() <= 6, "dark in the projector's shadow"
    near = body[labels == 3]
    far = body[(labels == 2) & ~shadow]
    assert np.percentile(near, 95) > 2 * np.percentile(far, 95), "falls off with distance"
    assert (near > 100).mean() > 0.05, "the dot pattern"


def test_region_update_equals_full_frame():
    """Frames re-measure only around people; the result equals measuring the whole frame."""
    scene = load_scene("crossing", 5)
    cal = Calibration.for_seed(5)
    raw = scene.render("depth", 50, cal)
    ir = scene.render("ir", 50, cal)
    unit = scene._unit(cal)
    frame = scene._cached(50, cal, None)
    static = frame.static
    cosi = static.layer.cosi
    full = unit.measure.prepare(frame.z, frame.label, cosi, scene._dropout, scene._grazing)
    boxes = [(y0, y1, x0, x1) for y0, y1, x0, x1 in frame.changed]
    assert boxes, "people are in view"
    people = frame.label > len(scene.spec.planes) + len(scene.spec.boxes)
    ys, xs = np.nonzero(people)
    region = [(int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)]
    part, _ = unit.measure.update(static.maps, frame.z, frame.label, cosi, scene._dropout, scene._grazing, region)
    for name in ("inv", "rawx", "sigma", "p", "in_range", "shadow", "edge"):
        assert np.array_equal(getattr(full, name), getattr(part, name)), name
    assert np.array_equal(full.shadow, frame.shadow)
    assert np.array_equal(unit.measure.measure(full, 50).raw, raw)
    assert np.array_equal(unit.ir.render(frame.z, frame.label, full.shadow, scene._albedo), ir)


def test_noise_off_has_only_geometric_holes():
    scene = scene_from_mapping(BOX_SCENE, 1)
    cal = Calibration.for_seed(1)
    z, _, shadow = scene.geometry(0, cal)
    holes = scene.render("depth", 0, cal) == 2047
    out = (z * 1000 < MIN_MM) | (z * 1000 > MAX_MM)
    assert np.array_equal(holes, shadow | out)
    assert isinstance(scene.render_mm(0), np.ndarray)
    assert isinstance(DepthMeasure, type)


# -- determinism and the sensor state --------------------------------------------------------------


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def test_frames_are_the_same_in_another_process():
    code = ("import hashlib, numpy as np\n"
            "from kinect_driver.emulator import frame_for\n"
            "for stream, mode in (('depth', '11bit'), ('ir', 'ir'), ('depth', '10bit')):\n"
            "    a = frame_for('walk', 2, stream, mode, 37)\n"
            "    print(hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    here = [_digest(frame_for("walk", 2, s, m, 37)) for s, m in (("depth", "11bit"), ("ir", "ir"), ("depth", "10bit"))]
    assert out == here
    assert _digest(frame_for("walk", 3, "depth", "11bit", 37)) != here[0], "the seed varies the noise"


def test_seed_varies_details_not_the_script():
    a, b = load_scene("chase", 1).truth(300), load_scene("chase", 9).truth(300)
    for oa, ob in zip(a.objects, b.objects):
        assert oa.name == ob.name and oa.kind == ob.kind
        if oa.kind == "person":
            assert np.allclose(oa.body_center_m, ob.body_center_m, atol=0.05)  # gait details only
    assert load_scene("walk", 1).truth(0).labels.max() == load_scene("walk", 8).truth(0).labels.max()


def test_sent_frames_and_truth_through_the_driver():
    with Emulator(scene="walk", seed=6, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("11bit") as depth:
            frames = [depth.read(timeout=5.0) for _ in range(3)]
        for frame in frames:
            k = (frame.timestamp - T0["depth"]) // 2_000_000
            assert np.array_equal(frame.data, emu.sent("depth", frame.timestamp))
            assert np.array_equal(frame.data, frame_for("walk", 6, "depth", "11bit", k))
            truth = emu.truth(frame.timestamp)
            assert truth.labels.shape == (480, 640)
            walker = truth.target
            assert walker is not None and walker.name == "walker" and walker["kind"] == "person"
        record = emu.history("depth")[-1]
        assert record.sensor.tilt_deg == 0.0 and record.sensor.robot_pose == (0.0, 0.0, 0.0)


def test_frames_follow_the_motor_and_the_robot_pose():
    with Emulator(scene="walk", seed=1, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("11bit") as depth:
            before = depth.read(timeout=5.0)
            dev.set_tilt(-20.0)
            deadline = time.monotonic() + 5.0
            while emu.tilt_state().status == "moving" and time.monotonic() < deadline:
                time.sleep(0.05)
            emu.set_robot_pose(0.5, 0.2, 10.0)
            for _ in range(8):  # frames already queued were started from the old state
                after = depth.read(timeout=5.0)
        sensor = next(r.sensor for r in emu.history("depth") if r.timestamp == after.timestamp)
        assert sensor.tilt_deg == pytest.approx(-20.0) and sensor.robot_pose == (0.5, 0.2, 10.0)
        k = (after.timestamp - T0["depth"]) // 2_000_000
        assert np.array_equal(after.data, frame_for("walk", 1, "depth", "11bit", k, sensor=sensor))
        assert not np.array_equal(after.data, frame_for("walk", 1, "depth", "11bit", k))
        floor = emu.truth(after.timestamp).object("floor")
        assert floor.pixels > emu.truth(before.timestamp).object("floor").pixels, "tilted down: more floor"
    with pytest.raises(ValueError):
        Emulator(scene="walk").set_robot_pose(float("nan"), 0, 0)


def test_realtime_worker_sends_the_same_frames():
    """At realtime pace a worker process renders ahead; what arrives is still frame_for's frame."""
    with Emulator(scene="crossing", seed=2, pace="realtime") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("11bit") as depth, dev.start_ir() as ir:
            time.sleep(1.2)
            got = [depth.read(timeout=5.0) for _ in range(6)]
            got_ir = ir.read(timeout=5.0)
        assert emu.render_cpu_seconds() > 0.0, "the worker rendered"
    for frame in got[-2:]:
        k = (frame.timestamp - T0["depth"]) // 2_000_000
        assert np.array_equal(frame.data, frame_for("crossing", 2, "depth", "11bit", k))
    k = (got_ir.timestamp - T0["ir"]) // 2_000_000
    assert np.array_equal(got_ir.data, frame_for("crossing", 2, "ir", "ir", k))


def test_scene_spec_round_trips_through_pickle():
    import pickle

    scene = load_scene("chase", 3)
    clone = pickle.loads(pickle.dumps(scene))
    cal = Calibration.for_seed(3)
    assert np.array_equal(clone.render("depth", 12, cal), scene.render("depth", 12, cal))
    assert copy.deepcopy(scene.spec) == scene.spec
