"""The ``kinect/<dev>/clusters`` payload: clusters → JSON text → observations, and malformed payloads."""

from __future__ import annotations

import base64
import copy
import json
import math

import numpy as np
import pytest

from kinect_driver.depth import Calibration
from kinect_service.perception.clusters import MASK_SIZE, Cluster, DetectionParams, Intrinsics, detect
from kinect_service.perception.payload import (
    Observation,
    PayloadError,
    clusters_json,
    decode_mask32,
    encode_mask32,
    parse_clusters,
)


def random_clusters(rng: np.random.Generator, n: int) -> list[Cluster]:
    out = []
    for label in range(1, n + 1):
        x0, y0 = int(rng.integers(0, 600)), int(rng.integers(0, 440))
        x1, y1 = x0 + int(rng.integers(1, 640 - x0 + 1)), y0 + int(rng.integers(1, 480 - y0 + 1))
        mask = rng.random((MASK_SIZE, MASK_SIZE)) < rng.uniform(0.05, 0.95)
        mask[int(rng.integers(0, MASK_SIZE)), int(rng.integers(0, MASK_SIZE))] = True
        # centroids at the payload's precision (0.01 px, 0.1 mm), so the round trip is exact
        centroid_px = (round(float(rng.uniform(x0, x1)), 2), round(float(rng.uniform(y0, y1)), 2))
        centroid_m = tuple(round(float(c), 4) for c in rng.uniform([-3, -2, 0.5], [3, 2, 8]))
        out.append(Cluster((x0, y0, x1, y1), int(rng.integers(1, (x1 - x0) * (y1 - y0) + 1)), centroid_px,
                           centroid_m, mask, label))
    return out


def assert_same(observations: list[Observation], clusters: list[Cluster]) -> None:
    assert len(observations) == len(clusters)
    for o, c in zip(observations, clusters):
        assert o.bbox == tuple(c.bbox) and all(type(v) is int for v in o.bbox)
        assert o.area == c.area and type(o.area) is int
        assert o.centroid_px == tuple(c.centroid_px)
        assert o.centroid_m == tuple(c.centroid_m)
        assert o.mask.dtype == bool and o.mask.shape == (MASK_SIZE, MASK_SIZE)
        assert np.array_equal(o.mask, c.mask32)


@pytest.mark.parametrize("seed", range(5))
def test_clusters_round_trip_through_the_json_text(seed):
    rng = np.random.default_rng(seed)
    clusters = random_clusters(rng, int(rng.integers(0, 12)))
    text = json.dumps({"v": 1, "seq": 3, "timestamp": 12345, "host_time_ns": 1, "worker": "clusters/a",
                       **clusters_json(clusters)})
    assert_same(parse_clusters(json.loads(text)), clusters)


def test_detected_clusters_round_trip_within_the_payloads_precision():
    m = np.full((480, 640), 3.0, np.float32)
    m[100:300, 80:200] = 1.7
    m[200:420, 380:600] = 2.2
    m[150:160, 420:430] = np.nan
    clusters = detect(m, Intrinsics.from_calibration(Calibration()), DetectionParams()).clusters
    assert len(clusters) >= 2
    observations = parse_clusters(json.loads(json.dumps(clusters_json(clusters))))
    for o, c in zip(observations, clusters, strict=True):
        assert o.bbox == c.bbox and o.area == c.area and np.array_equal(o.mask, c.mask32)
        assert o.centroid_px == pytest.approx(c.centroid_px, abs=0.005)
        assert o.centroid_m == pytest.approx(c.centroid_m, abs=5e-5)


def test_mask32_is_packbits_row_major_msb_first():
    mask = np.zeros((MASK_SIZE, MASK_SIZE), bool)
    mask[0, 0] = True  # the first byte's most significant bit
    mask[0, 15] = True  # the second byte's least significant bit
    mask[31, 31] = True  # the last byte's least significant bit
    raw = base64.b64decode(encode_mask32(mask))
    assert len(raw) == 128
    assert raw[0] == 0x80 and raw[1] == 0x01 and raw[127] == 0x01 and sum(raw) == 0x82
    assert np.array_equal(decode_mask32(encode_mask32(mask)), mask)


# --- malformed payloads ---------------------------------------------------------------------------
GOOD_MASK = encode_mask32(np.ones((MASK_SIZE, MASK_SIZE), bool))


def good_item() -> dict:
    return {"bbox": [10, 20, 110, 220], "area": 5000, "centroid_px": [60.5, 120.25],
            "centroid_m": [0.1, -0.2, 2.5], "mask32": GOOD_MASK}


def with_item(**changes) -> dict:
    item = good_item()
    for key, value in changes.items():
        if value is DELETE:
            del item[key]
        else:
            item[key] = value
    return {"clusters": [good_item(), item]}


DELETE = object()
HUGE = list(range(200_000))

BAD_ITEMS = [
    # (changes, words the message must name)
    ({"bbox": DELETE}, ["clusters[1]", "bbox"]),
    ({"area": DELETE}, ["clusters[1]", "area"]),
    ({"centroid_px": DELETE}, ["clusters[1]", "centroid_px"]),
    ({"centroid_m": DELETE}, ["clusters[1]", "centroid_m"]),
    ({"mask32": DELETE}, ["clusters[1]", "mask32"]),
    ({"bbox": "10,20,110,220"}, ["clusters[1].bbox"]),
    ({"bbox": [10, 20, 110]}, ["clusters[1].bbox"]),
    ({"bbox": [10, 20, 110, 220, 5]}, ["clusters[1].bbox"]),
    ({"bbox": [10.5, 20, 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [10, "20", 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [True, 20, 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [None, 20, 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [-5, 20, 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [10, -1, 110, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [110, 20, 10, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [10, 220, 110, 20]}, ["clusters[1].bbox"]),
    ({"bbox": [10, 20, 10, 220]}, ["clusters[1].bbox"]),
    ({"bbox": [10, 20, 10 ** 400, 220]}, ["clusters[1].bbox"]),
    ({"bbox": HUGE}, ["clusters[1].bbox"]),
    ({"bbox": [10, 20, 10 ** 5000, 220]}, ["clusters[1].bbox"]),
    ({"area": 10 ** 5000 * -1}, ["clusters[1].area"]),
    ({"area": 0}, ["clusters[1].area"]),
    ({"area": -3}, ["clusters[1].area"]),
    ({"area": 50.5}, ["clusters[1].area"]),
    ({"area": "5000"}, ["clusters[1].area"]),
    ({"area": True}, ["clusters[1].area"]),
    ({"area": None}, ["clusters[1].area"]),
    ({"centroid_px": [60.5]}, ["clusters[1].centroid_px"]),
    ({"centroid_px": [60.5, math.nan]}, ["clusters[1].centroid_px"]),
    ({"centroid_px": [math.inf, 1.0]}, ["clusters[1].centroid_px"]),
    ({"centroid_px": {"u": 1, "v": 2}}, ["clusters[1].centroid_px"]),
    ({"centroid_px": HUGE}, ["clusters[1].centroid_px"]),
    ({"centroid_m": [0.1, math.nan, 2.5]}, ["clusters[1].centroid_m"]),
    ({"centroid_m": [0.1, -0.2, -math.inf]}, ["clusters[1].centroid_m"]),
    ({"centroid_m": [0.1, -0.2]}, ["clusters[1].centroid_m"]),
    ({"centroid_m": [0.1, -0.2, "2.5"]}, ["clusters[1].centroid_m"]),
    ({"centroid_m": [0.1, -0.2, 10 ** 400]}, ["clusters[1].centroid_m"]),
    ({"centroid_m": HUGE}, ["clusters[1].centroid_m"]),
    ({"mask32": 12}, ["clusters[1].mask32"]),
    ({"mask32": None}, ["clusters[1].mask32"]),
    ({"mask32": list(base64.b64decode(GOOD_MASK))}, ["clusters[1].mask32"]),
    ({"mask32": "not base64 at all!"}, ["clusters[1].mask32", "base64"]),
    ({"mask32": GOOD_MASK[:-4]}, ["clusters[1].mask32"]),
    ({"mask32": GOOD_MASK[:-1]}, ["clusters[1].mask32"]),
    ({"mask32": base64.b64encode(b"\xff" * 127).decode()}, ["clusters[1].mask32", "128"]),
    ({"mask32": base64.b64encode(b"\xff" * 129).decode()}, ["clusters[1].mask32", "128"]),
    ({"mask32": base64.b64encode(b"\xff" * 100_000).decode()}, ["clusters[1].mask32", "128"]),
    ({"mask32": ""}, ["clusters[1].mask32"]),
    ({"mask32": "é" * 172}, ["clusters[1].mask32"]),
    ({"mask32": base64.b64encode(bytes(128)).decode()}, ["clusters[1].mask32", "empty"]),
]


@pytest.mark.parametrize(("changes", "words"), BAD_ITEMS, ids=[f"{i}-{next(iter(c))}" for i, (c, _) in enumerate(BAD_ITEMS)])
def test_a_malformed_cluster_raises_payload_error_naming_it(changes, words):
    payload = with_item(**changes)
    before = copy.deepcopy(payload) if changes.get("bbox") is not HUGE else None
    with pytest.raises(PayloadError) as err:
        parse_clusters(payload)
    message = str(err.value)
    for word in words:
        assert word in message, message
    assert len(message) < 600, "the message carries the whole malformed value"
    if before is not None:
        assert payload == before  # not modified
    # and the same through JSON text (what the tracker receives), where JSON allows the value
    try:
        text = json.dumps(payload, allow_nan=True)
        json.loads(text)
    except (TypeError, ValueError):
        return
    with pytest.raises(PayloadError):
        parse_clusters(json.loads(text))


@pytest.mark.parametrize("payload", [
    {}, {"clusters": None}, {"clusters": "[]"}, {"clusters": {"0": good_item()}}, {"clusters": 3},
    {"cluster": [good_item()]},
])
def test_a_payload_without_a_clusters_list_raises_payload_error(payload):
    with pytest.raises(PayloadError, match="clusters"):
        parse_clusters(payload)


@pytest.mark.parametrize("item", [None, 3, "cluster", [good_item()], [1, 2, 3, 4]])
def test_a_cluster_that_is_not_an_object_raises_payload_error(item):
    with pytest.raises(PayloadError, match=r"clusters\[0\]"):
        parse_clusters({"clusters": [item]})


@pytest.mark.parametrize("payload", [None, [], [good_item()], "clusters", 42, b"{}"])
def test_a_payload_that_is_not_an_object_raises_payload_error(payload):
    with pytest.raises(PayloadError):
        parse_clusters(payload)


def test_a_huge_clusters_list_raises_payload_error():
    item = good_item()
    with pytest.raises(PayloadError, match="clusters"):
        parse_clusters({"clusters": [item] * 100_000})


def test_an_empty_clusters_list_is_no_clusters():
    assert parse_clusters({"v": 1, "seq": 1, "clusters": []}) == []
