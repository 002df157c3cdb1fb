"""Cluster detection on small synthetic depth images."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from depth_codecs.holes import propagate
from kinect_driver.depth import Calibration, depth_to_points
from kinect_service.perception.clusters import (
    MASK_SIZE,
    STAGES,
    DetectionParams,
    Intrinsics,
    components,
    detect,
    floor_band,
    horizontal_surfaces,
    mask32,
    propagate_bytes,
)

CAL = Calibration()
K = Intrinsics.from_calibration(CAL)
H, W = 480, 640
PLAIN = {"floor_deg": None, "floor_band_m": None, "merge_m": None, "jump_m": None, "attach_m": None}  # the paper's pipeline, nothing more


def wall(z: float = 3.0) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def cluster_at(det, u: int, v: int):
    label = det.labels[v, u]
    return next((c for c in det.clusters if c.label == label), None)


def test_nan_pixels_are_never_inside_a_cluster():
    rng = np.random.default_rng(3)
    for _ in range(8):
        m = wall(rng.uniform(2.5, 6.0)) + rng.normal(0, 0.003, (H, W)).astype(np.float32)
        for _ in range(5):
            x, y = rng.integers(0, W - 80), rng.integers(0, H - 80)
            m[y:y + rng.integers(20, 80), x:x + rng.integers(20, 80)] = rng.uniform(0.8, 2.4)
        holes = rng.random((H // 8, W // 8)) < 0.15
        holes = np.kron(holes, np.ones((8, 8), bool)) | (rng.random((H, W)) < 0.02)
        m[holes] = np.nan
        for params in (DetectionParams(**PLAIN), DetectionParams()):
            det = detect(m, K, params)
            assert det.clusters
            for c in det.clusters:
                assert np.isfinite(m[det.labels == c.label]).all()


def test_a_clusters_3d_centroid_is_the_mean_of_its_back_projected_points():
    mm = np.full((H, W), 3200, np.uint16)
    mm[100:260, 50:200] = 1800
    mm[300:420, 400:600] = np.linspace(1200, 1500, 200, dtype=np.uint16)[None, :]  # a slanted board
    mm[120:140, 60:90] = 0  # a hole inside the first box
    metres = np.where(mm > 0, mm / 1000.0, np.nan).astype(np.float32)
    det = detect(metres, K, DetectionParams(**PLAIN))
    points = depth_to_points(mm, CAL)
    assert len(det.clusters) == 3
    for c in det.clusters:
        inside = det.labels == c.label
        assert np.allclose(c.centroid_m, points[inside].astype(np.float64).mean(axis=0), atol=1e-6)
        v, u = np.nonzero(inside)
        assert c.centroid_px == pytest.approx((u.mean(), v.mean()), abs=1e-3)
        assert c.area == inside.sum()
        x0, y0, x1, y1 = c.bbox
        assert (u.min(), v.min(), u.max() + 1, v.max() + 1) == (x0, y0, x1, y1)  # x1, y1 exclusive


def test_edge_thresholds_are_depth_jumps_whatever_the_frames_depth_range():
    params = DetectionParams(edge_low_m=0.1, edge_high_m=0.2, **PLAIN)
    base = wall(3.0)
    base[150:300, 100:250] = 2.7  # a box 0.3 m in front: an edge
    base[150:300, 380:540] = 2.95  # a plate 5 cm proud of the wall: no edge
    wide = base.copy()
    wide[:, 620:] = 9.0  # a far strip and a near one stretch the remap's range ~28x
    wide[:, :20] = 0.6
    results = []
    for m in (base, wide):
        det = detect(m, K, params, keep_stages=True)
        box, plate, rest = cluster_at(det, 170, 220), cluster_at(det, 450, 220), cluster_at(det, 320, 400)
        assert box is not None and plate is not None and rest is not None
        assert box.label != rest.label, f"alpha {det.alpha:.0f}: the 0.3 m step was not an edge"
        assert plate.label == rest.label, f"alpha {det.alpha:.0f}: the 5 cm step was taken for an edge"
        results.append((det.alpha, det.stages["edges"][:, 40:600] > 0))
    (alpha_a, edges_a), (alpha_b, edges_b) = results
    assert alpha_a / alpha_b > 20
    assert np.array_equal(edges_a, edges_b)  # the same edges in the part both frames share


def test_byte_propagation_is_depth_codecs_propagate():
    rng = np.random.default_rng(4)
    for i in range(100):
        h, w = rng.integers(1, 40, 2)
        if i % 10 == 0:  # tall ones too
            h = rng.integers(65, 200)
        a = rng.integers(0, 256, (h, w)).astype(np.uint8)
        a[rng.random((h, w)) < rng.random()] = 0
        assert np.array_equal(propagate_bytes(a), propagate(a, hole=0))
    with pytest.raises(ValueError):
        propagate_bytes(np.zeros((4, 4), np.uint16))


def test_components_are_opencvs_with_stats():
    """Labels, boxes, areas and centroids as ``cv2.connectedComponentsWithStats`` gives them."""
    rng = np.random.default_rng(7)
    images = [np.ones((5, 7), np.uint8), np.zeros((5, 7), np.uint8), np.eye(6, dtype=np.uint8) * 9]
    for _ in range(60):
        h, w = rng.integers(1, 60, 2)
        noise = rng.random((h, w)).astype(np.float32)
        blobs = cv2.GaussianBlur(noise, (0, 0), rng.uniform(0.5, 3)) if min(h, w) > 2 else noise
        images.append(((blobs > np.median(blobs)) * rng.integers(1, 256, (h, w))).astype(np.uint8))
    for image in images:
        for connectivity in (4, 8):
            count, labels, stats, centroids = cv2.connectedComponentsWithStats(image, connectivity=connectivity,
                                                                               ltype=cv2.CV_32S)
            ours_labels, ours_stats, ours_centroids = components(image, connectivity)
            assert np.array_equal(ours_labels, labels)
            assert ours_stats.shape == (count, 5) and ours_centroids.shape == (count, 2)
            seen = stats[:, cv2.CC_STAT_AREA] > 0  # OpenCV fills a label without pixels with sentinels
            assert np.array_equal(ours_stats[seen], stats[seen]) and not ours_stats[~seen].any()
            assert np.array_equal(ours_centroids[seen], centroids[seen])


def test_small_components_are_dropped():
    m = wall(3.0)
    m[100:110, 100:110] = 1.5  # 100 px
    m[200:260, 300:360] = 1.5  # 3600 px
    det = detect(m, K, DetectionParams(min_area=400, **PLAIN))
    assert cluster_at(det, 105, 105) is None
    assert cluster_at(det, 330, 230) is not None


def test_a_small_piece_near_a_cluster_at_its_depth_joins_it():
    """A foot beside the box someone walks behind joins their body; a piece 1 m behind, one too far
    away, one too small or one too large does not."""
    m = wall(5.0)
    m[100:250, 300:340] = 2.5  # the body, above
    m[250:330, 250:330] = 2.0  # the box in front of their legs
    m[300:314, 330:344] = 2.55  # a foot beside the box: 50 rows below the body (0.22 m at 2.5 m)
    m[300:314, 380:394] = 3.5  # a piece as near, 1 m behind
    far = 340 + int(0.5 * K.fx / 2.5)  # 0.5 m right of the body
    m[120:134, far:far + 14] = 2.5
    m[196:203, 276:283] = 2.5  # 15 px inside the edges
    attach = {**PLAIN, "attach_m": 0.2, "attach_gap_m": 0.35, "attach_min_area": 20}
    plain = detect(m, K, DetectionParams(**PLAIN))
    joined = detect(m, K, DetectionParams(**attach))
    body, alone = cluster_at(joined, 320, 150), cluster_at(plain, 320, 150)
    assert cluster_at(plain, 337, 307) is None and alone.bbox[3] <= 250
    assert joined.labels[307, 337] == body.label
    assert body.bbox[3] >= 311 and body.area > alone.area + 80
    assert len(joined.clusters) == len(plain.clusters)
    for u, v in ((387, 307), (far + 7, 127), (279, 199)):
        assert joined.labels[v, u] != body.label and cluster_at(joined, u, v) is None
    # the body's 3-D centroid is the mean of all its points, the foot's included
    v, u = np.nonzero(joined.labels == body.label)
    z = m[v, u].astype(np.float64)
    assert np.allclose(body.centroid_m, ((z * (u - K.cx) / K.fx).mean(), (z * (v - K.cy) / K.fy).mean(), z.mean()),
                       atol=1e-9)
    assert detect(m, K, DetectionParams(**{**attach, "attach_m": 1.5})).labels[307, 387] == body.label
    assert detect(m, K, DetectionParams(**{**attach, "attach_gap_m": 0.6})).labels[127, far + 7] == body.label
    assert detect(m, K, DetectionParams(**{**attach, "attach_min_area": 5})).labels[199, 279] == body.label
    assert detect(m, K, DetectionParams(**{**attach, "attach_max_area": 50})).labels[307, 337] != body.label


def test_mask32_is_the_box_scaled_to_32_by_32():
    full = np.ones((200, 50), bool)
    assert mask32(full).shape == (MASK_SIZE, MASK_SIZE) and mask32(full).all()
    left = np.zeros((64, 64), bool)
    left[:, :32] = True
    assert mask32(left)[:, :16].all() and not mask32(left)[:, 16:].any()
    thin = np.zeros((300, 300), bool)
    thin[np.arange(300), np.arange(300)] = True  # a diagonal line: under half of every cell
    assert mask32(thin).any()


def pitched_floor(pitch_deg: float, camera_m: float = 0.9, wall_m: float = 6.0) -> np.ndarray:
    """Depth of an endless floor seen by a camera ``camera_m`` above it, pitched by ``pitch_deg``
    (positive up), with a wall ``wall_m`` away."""
    t = np.radians(pitch_deg)
    v = (np.arange(H, dtype=np.float32)[:, None] - K.cy) / K.fy
    along_up = -np.cos(t) * v + np.sin(t)  # a ray's component along the vertical, per unit depth
    with np.errstate(divide="ignore"):
        floor = np.where(along_up < 0, -camera_m / along_up, np.inf) * np.ones((1, W))
    return np.minimum(floor, wall_m).astype(np.float32)


def floor_scene(box: bool = True) -> np.ndarray:
    """A level camera 0.9 m above an endless floor, a wall at 5 m and a box standing at 2.5 m."""
    f, h = K.fy, 0.9
    m = pitched_floor(0.0, h, wall_m=5.0)
    if box:  # 0.5 m wide, 1.2 m tall, its front face 2.5 m away
        top, bottom = int(K.cy + (h - 1.2) * f / 2.5), int(K.cy + h * f / 2.5)
        left, right = int(K.cx - 0.25 * f / 2.5), int(K.cx + 0.25 * f / 2.5)
        m[top:bottom, left:right] = np.minimum(m[top:bottom, left:right], 2.5)
    return m


def test_the_floor_is_background_and_a_box_standing_on_it_one_cluster():
    m = floor_scene()
    det = detect(m, K, DetectionParams(**{**PLAIN, "floor_deg": 25.0}))
    box = cluster_at(det, int(K.cx), int(K.cy + 100))
    assert box is not None
    left, right = int(K.cx - 0.25 * K.fx / 2.5), int(K.cx + 0.25 * K.fx / 2.5)
    assert box.bbox[0] >= left - 2 and box.bbox[2] <= right + 2  # not spread along the floor
    floor_rows = det.labels[int(K.cy + 0.9 * K.fy / 2.0):, :]
    assert not np.isin(floor_rows, [c.label for c in det.clusters if c.area > 5000 and c is not box]).any()
    # without the floor test the box's foot touches the floor: they are one component (the paper's way)
    plain = detect(m, K, DetectionParams(**PLAIN))
    joined = cluster_at(plain, int(K.cx), int(K.cy + 100))
    assert joined is not None and joined.bbox[2] - joined.bbox[0] > 2 * (right - left)


def test_the_floor_band_parts_two_things_that_touch_only_at_the_floor():
    # two boxes at 2.5 m with a 20 cm gap, joined by a 3 cm slab on the floor at their depth: a foot
    # against a cabinet's base. The slab's face is vertical, so the normal test keeps it.
    f, h = K.fy, 0.9
    m = floor_scene(box=False)
    row = lambda height: int(K.cy + (h - height) * f / 2.5)  # noqa: E731 - the image row of a height at 2.5 m
    col = lambda x: int(K.cx + x * f / 2.5)  # noqa: E731
    m[row(1.2):row(0.0), col(-0.5):col(-0.1)] = 2.5
    m[row(1.2):row(0.0), col(0.1):col(0.5)] = 2.5
    m[row(0.03):row(0.0), col(-0.5):col(0.5)] = 2.5
    params = {**PLAIN, "floor_deg": 25.0}
    joined = detect(m, K, DetectionParams(**params))
    assert cluster_at(joined, col(-0.3), row(0.6)).label == cluster_at(joined, col(0.3), row(0.6)).label
    parted = detect(m, K, DetectionParams(**{**params, "floor_band_m": 0.05}))
    left, right = cluster_at(parted, col(-0.3), row(0.6)), cluster_at(parted, col(0.3), row(0.6))
    assert left is not None and right is not None and left.label != right.label
    assert left.bbox[2] <= col(-0.1) + 2 and right.bbox[0] >= col(0.1) - 2
    assert left.bbox[3] >= row(0.06)  # each keeps all but its lowest 5 cm


@pytest.mark.parametrize("pitch_deg", [0.0, -12.0, 8.0])
def test_the_floor_band_follows_the_floor_whatever_the_cameras_pitch(pitch_deg):
    t = np.radians(pitch_deg)
    v = (np.arange(H)[:, None] - K.cy) / K.fy
    m = pitched_floor(pitch_deg)
    # a post 0.3 m wide standing 4.5 m ahead (its foot in view at every pitch)
    height_at_post = 0.9 + 4.5 * (-np.cos(t) * v + np.sin(t)) * np.ones((1, W))
    post = (height_at_post > 0) & (height_at_post < 1.5) & (np.abs(np.arange(W) - K.cx)[None, :] < 0.15 * K.fx / 4.5)
    m[post] = 4.5
    height = 0.9 + m * (-np.cos(t) * v + np.sin(t))  # of every point (floor, wall, post), metres
    band = floor_band(m, horizontal_surfaces(m, K, 25.0), K, 0.05)  # not told the pitch
    assert band is not None
    assert band[height < 0.04].all()
    assert not band[height > 0.06].any()
    assert band[post & (height < 0.04)].any() and not band[post & (height > 0.06)].any()


def test_detection_times_each_stage_without_changing_what_it_finds():
    m = floor_scene()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    timed = detect(m, K, timings=timings)
    wall_s = time.perf_counter() - t0
    assert set(timings) == set(STAGES)
    assert all(v >= 0 for v in timings.values()) and sum(timings.values()) <= wall_s
    plain = detect(m, K)
    assert np.array_equal(timed.labels, plain.labels) and [c.bbox for c in timed.clusters] == [c.bbox for c in plain.clusters]
    first = dict(timings)
    detect(m, K, timings=timings)  # a second frame adds to the same dict
    assert all(timings[k] >= first[k] for k in STAGES) and sum(timings.values()) > sum(first.values())
    without_floor = {}
    detect(m, K, DetectionParams(floor_deg=None), timings=without_floor)
    assert set(without_floor) == set(STAGES) - {"horizontal", "floor_band"}


@pytest.mark.parametrize("pitch_deg", [-20.0, 12.0])
def test_horizontal_surfaces_are_level_along_the_cameras_pitch(pitch_deg):
    m = pitched_floor(pitch_deg)
    t = np.radians(pitch_deg)
    v = (np.arange(H)[:, None] - K.cy) / K.fy * np.ones((1, W))
    floor = (-np.cos(t) * v + np.sin(t) < 0) & (m < 5.5)  # rays that meet the floor before the wall
    floor[:, :3] = floor[:, -3:] = False
    wall = m > 6.0 - 1e-3
    wall[:3] = wall[-3:] = False
    told = horizontal_surfaces(m, K, 8.0, tilt_deg=pitch_deg)
    assert told[floor].mean() > 0.95 and not told[wall].any()
    assert floor.sum() > 5000 and horizontal_surfaces(m, K, 8.0)[floor].mean() < 0.05  # a 12-20° slope


def test_a_desk_with_things_under_it_is_no_floor():
    # a level camera 0.2 m above a desk top that runs from 1 m to 3 m away, the desk's front face
    # (1 m away) below it and a wall at 3 m: the lowest horizontal surface in view is the desk, and
    # a band at its height would cut through everything standing beside the desk
    v = (np.arange(H, dtype=np.float32)[:, None] - K.cy) / K.fy * np.ones((1, W), np.float32)
    with np.errstate(divide="ignore"):
        top = np.where(v > 0, 0.2 / v, np.inf)
    m = np.where(top < 1.0, 1.0, np.minimum(top, 3.0)).astype(np.float32)
    flat = horizontal_surfaces(m, K, 25.0)
    assert flat[(top > 1.1) & (top < 2.5)].mean() > 0.9  # the desk top is horizontal
    assert floor_band(m, flat, K, 0.05) is None
    # with nothing under it, the same top is a floor
    level = np.minimum(top, 3.0).astype(np.float32)
    assert floor_band(level, horizontal_surfaces(level, K, 25.0), K, 0.05) is not None


def test_without_a_floor_there_is_no_band():
    m = wall(3.0)
    assert floor_band(m, horizontal_surfaces(m, K, 25.0), K, 0.05) is None
    m[100:300, 200:400] = 2.0
    plain = detect(m, K, DetectionParams(**{**PLAIN, "floor_deg": 25.0}))
    banded = detect(m, K, DetectionParams(**{**PLAIN, "floor_deg": 25.0, "floor_band_m": 0.05}))
    assert [c.bbox for c in plain.clusters] == [c.bbox for c in banded.clusters]


def test_merging_joins_parts_at_nearly_the_same_depth_only():
    m = wall(5.0)
    m[100:300, 200:260] = 2.5
    m[100:300, 260:320] = 2.8  # 0.3 m behind, touching: an edge between them
    m[100:300, 320:380] = 4.0  # 1.2 m behind that
    plain = detect(m, K, DetectionParams(edge_low_m=0.15, edge_high_m=0.25, **PLAIN))
    assert cluster_at(plain, 220, 200).label != cluster_at(plain, 290, 200).label
    merged = detect(m, K, DetectionParams(edge_low_m=0.15, edge_high_m=0.25, floor_deg=None, jump_m=None, merge_m=0.5))
    a, b, c = cluster_at(merged, 220, 200), cluster_at(merged, 290, 200), cluster_at(merged, 350, 200)
    assert a.label == b.label != c.label
    assert a.bbox[0] <= 202 and a.bbox[2] >= 318 and a.area == pytest.approx(200 * 120, rel=0.1)  # less the edges


@pytest.mark.parametrize(("mapping", "field"), [
    ({"edge_low": 0.1}, "edge_low"), ({"edge_low_m": -1.0}, "edge_low_m"), ({"thicken": 2}, "thicken"),
    ({"edge_low_m": 0.5, "edge_high_m": 0.2}, "edge_low_m"), ({"connectivity": 6}, "connectivity"),
    ({"floor_deg": 95}, "floor_deg"), ({"merge_m": 0}, "merge_m"), ({"min_area": 0}, "min_area"),
    ({"floor_band_m": 0}, "floor_band_m"), ({"floor_band_m": True}, "floor_band_m"),
    ({"attach_m": 0}, "attach_m"), ({"attach_gap_m": -1}, "attach_gap_m"), ({"attach_min_area": 0}, "attach_min_area"),
    ({"attach_min_area": 30, "attach_max_area": 20}, "attach_max_area"),
])
def test_parameters_are_checked(mapping, field):
    with pytest.raises(ValueError, match=field):
        DetectionParams.from_mapping(mapping)


def test_detection_refuses_integer_depth():
    with pytest.raises(ValueError, match="float"):
        detect(np.zeros((H, W), np.uint16), K)
