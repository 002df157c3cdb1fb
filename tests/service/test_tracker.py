"""``kinectd serve`` on the emulated ``walk`` scene, one ``kinectd worker clusters`` and ``kinectd tracker``,
each its own process, over real Zenoh on loopback; this test is a client of all three.

One set of processes serves the whole module (starting them is most of the time). Everything waits by
polling with generous deadlines, so a loaded 2-vCPU machine only makes it slower, not flaky.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest
import zenoh

from kinect_service.keys import Keys
from kinect_service.perception import parse_clusters
from kinect_service.perception.payload import decode_mask32

from .procs import Collector, Proc, client, free_endpoint, processes, serve, wait_for_service

pytestmark = pytest.mark.timeout(180)

DEADLINE_S = 40.0
CLUSTER_KEYS = {"bbox", "area", "centroid_px", "centroid_m", "mask32"}
HEADER_KEYS = {"v", "seq", "timestamp", "host_time_ns"}
TRACK_KEYS = {"id", "bbox", "position_m", "age_s", "seen"}
SELECT_SIZE_PX = 0.05  # tracking.select_pixel's score per pixel of box side (a documented rule)


@dataclass
class Pipeline:
    session: zenoh.Session
    keys: Keys
    clusters: Collector
    tracks: Collector
    target: Collector
    procs: list[Proc]
    timings: dict[str, float]


def poll(what: str, check: Callable[[], Any], timeout: float = DEADLINE_S, procs: list[Proc] | None = None) -> Any:
    """``check()`` until it returns something truthy; fails with the processes' output after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            outputs = "\n".join(f"--- {' '.join(p.args[:2])}\n{p.output}" for p in procs or [])
            pytest.fail(f"{what} within {timeout:g} s\n{outputs}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def pipeline() -> Iterator[Pipeline]:
    endpoint = free_endpoint()
    timings: dict[str, float] = {}
    start = time.monotonic()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://walk?seed=1", "--quiet"))
        procs.append(Proc("worker", "clusters", "--id", "c0", "--connect", endpoint))
        procs.append(Proc("tracker", "--connect", endpoint))
        session = client(endpoint, wait=DEADLINE_S)
        keys = wait_for_service(session, timeout=DEADLINE_S)
        timings["service_s"] = time.monotonic() - start
        collectors = [Collector(session, keys.results("clusters")), Collector(session, keys.tracks),
                      Collector(session, keys.target)]
        pipe = Pipeline(session, keys, *collectors, procs, timings)
        poll("no clusters result", lambda: pipe.clusters.values(), procs=procs)
        timings["first_clusters_s"] = time.monotonic() - start
        poll("no tracks", lambda: [t for t in pipe.tracks.values() if t["tracks"]], procs=procs)
        timings["first_tracks_s"] = time.monotonic() - start
        yield pipe
        for c in collectors:
            c.close()
        session.close()
        for proc in reversed(procs):  # tracker, worker, then serve: each ends cleanly on SIGINT
            assert proc.interrupt(timeout=20) == 0, proc.output
        timings["total_s"] = time.monotonic() - start
        print("\ntracker pipeline timings:", {k: round(v, 2) for k, v in timings.items()})


def select(pipe: Pipeline, payload: bytes | None) -> tuple[bool, dict[str, Any]]:
    """One ``tracker/select`` query: (ok, the reply's JSON)."""
    for reply in pipe.session.get(pipe.keys.tracker_select, payload=payload, timeout=15.0):
        if reply.ok is not None:
            return True, json.loads(reply.ok.payload.to_bytes())
        return False, json.loads(reply.err.payload.to_bytes())
    pytest.fail(f"no reply to tracker/select {payload!r}")


def select_json(pipe: Pipeline, request: dict[str, Any]) -> tuple[bool, dict[str, Any]]:
    return select(pipe, json.dumps(request).encode())


def target_after(pipe: Pipeline, since: float, want: Callable[[dict], bool], what: str) -> dict:
    return poll(what, lambda: next((t for t in reversed(pipe.target.values(since)) if want(t)), None), procs=pipe.procs)


def latest_pair(pipe: Pipeline) -> tuple[dict, dict]:
    """The newest frame seen on both ``clusters`` and ``tracks`` (cluster_tracks[i] is clusters[i]'s track)."""
    def find():
        clusters = {c["seq"]: c for c in pipe.clusters.values()}
        return next(((clusters[t["seq"]], t) for t in reversed(pipe.tracks.values())
                     if t["seq"] in clusters and t["tracks"]), None)
    return poll("no frame on both clusters and tracks", find, procs=pipe.procs)


def _box_distance(u: float, v: float, bbox: list[int]) -> float:
    x0, y0, x1, y1 = bbox
    return math.hypot(max(x0 - u, 0, u - x1), max(y0 - v, 0, v - y1))


def _size(bbox: list[int]) -> float:
    return SELECT_SIZE_PX * math.sqrt((bbox[2] - bbox[0]) * (bbox[3] - bbox[1]))


def pick_pixel(clusters: dict, tracks: dict) -> tuple[list[float], int] | None:
    """A cluster's centroid that lies on its own mask and that no other cluster can take (a bound:
    another cluster scores at least its box distance plus its size term), with its track id; of
    those the longest-seen track."""
    best = None
    for i, c in enumerate(clusters["clusters"]):
        x0, y0, x1, y1 = c["bbox"]
        u, v = c["centroid_px"]
        mask = decode_mask32(c["mask32"])
        col, row = int((u + 0.5 - x0) * 32 / (x1 - x0)), int((v + 0.5 - y0) * 32 / (y1 - y0))
        if not (0 <= col < 32 and 0 <= row < 32 and mask[row, col]):
            continue
        own = _size(c["bbox"])
        if any(_box_distance(u + 0.5, v + 0.5, o["bbox"]) + _size(o["bbox"]) <= own + 1.0
               for j, o in enumerate(clusters["clusters"]) if j != i):
            continue
        track = next(t for t in tracks["tracks"] if t["id"] == tracks["cluster_tracks"][i])
        if best is None or track["seen"] > best[2]:
            best = ([u, v], track["id"], track["seen"])
    return None if best is None else (best[0], best[1])


# --- what is published ------------------------------------------------------------------------------
def test_clusters_arrive_with_mask32_and_the_fixed_fields(pipeline):
    results = poll("fewer than 10 clusters results", lambda: len(pipeline.clusters.values()) >= 10 and
                   pipeline.clusters.values(), procs=pipeline.procs)
    assert any(r["clusters"] for r in results)
    for r in results:
        assert set(r) >= HEADER_KEYS | {"worker", "clusters"}
        assert r["v"] == 1 and r["worker"] == "clusters/c0"
        assert isinstance(r["seq"], int) and isinstance(r["timestamp"], int) and isinstance(r["host_time_ns"], int)
        for c in r["clusters"]:
            assert set(c) == CLUSTER_KEYS
            x0, y0, x1, y1 = c["bbox"]
            assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 480
            assert 1 <= c["area"] <= (x1 - x0) * (y1 - y0)
            assert len(c["centroid_m"]) == 3 and c["centroid_m"][2] > 0
            assert decode_mask32(c["mask32"]).any()
        observations = parse_clusters(r)  # what the tracker makes of it
        assert len(observations) == len(r["clusters"])


def test_tracks_carry_ids_in_frame_order(pipeline):
    tracks = poll("fewer than 20 tracks messages", lambda: len(pipeline.tracks.values()) >= 20 and
                  pipeline.tracks.values(), procs=pipeline.procs)
    seqs = [t["seq"] for t in tracks]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # reordered by seq, one message per frame
    clusters = {c["seq"]: c for c in pipeline.clusters.values()}
    for t in tracks:
        assert set(t) == HEADER_KEYS | {"tracks", "cluster_tracks"} and t["v"] == 1
        ids = [x["id"] for x in t["tracks"]]
        assert len(set(ids)) == len(ids)  # one entry per track
        assert set(t["cluster_tracks"]) == set(ids)
        for x in t["tracks"]:
            assert set(x) == TRACK_KEYS
            assert isinstance(x["id"], int) and not isinstance(x["id"], bool)
            assert isinstance(x["seen"], int) and x["seen"] >= 1 and x["age_s"] >= 0
            assert len(x["position_m"]) == 3
        if t["seq"] in clusters:  # each cluster's track, in the clusters' order; a track's box holds its clusters
            c = clusters[t["seq"]]
            assert t["timestamp"] == c["timestamp"] and len(t["cluster_tracks"]) == len(c["clusters"])
            for x in t["tracks"]:
                mine = [k["bbox"] for k, i in zip(c["clusters"], t["cluster_tracks"]) if i == x["id"]]
                assert x["bbox"] == [min(b[0] for b in mine), min(b[1] for b in mine),
                                     max(b[2] for b in mine), max(b[3] for b in mine)]
    # the same objects keep their ids from frame to frame
    assert max(x["seen"] for t in tracks for x in t["tracks"]) >= 10
    for t in pipeline.target.values():
        assert set(t) == HEADER_KEYS | {"track", "position_m"} and t["v"] == 1


# --- selection --------------------------------------------------------------------------------------
def test_select_a_track_then_the_target_names_it_with_a_3d_position(pipeline):
    _, tracks = latest_pair(pipeline)
    track = max(tracks["tracks"], key=lambda x: x["seen"])["id"]
    since = time.monotonic()
    ok, reply = select_json(pipeline, {"track": track})
    assert ok, reply
    assert reply == {"v": 1, "ok": True, "track": track}
    target = target_after(pipeline, since, lambda t: t["track"] == track and t["position_m"] is not None,
                          f"no target message naming track {track} with a position")
    assert len(target["position_m"]) == 3 and all(math.isfinite(c) for c in target["position_m"])
    assert target["position_m"][2] > 0
    # it is the position of that track in the same frame
    frame = next((t for t in pipeline.tracks.values() if t["seq"] == target["seq"]), None)
    if frame is not None:
        assert [x["position_m"] for x in frame["tracks"] if x["id"] == track] == [target["position_m"]]


def test_select_a_pixel_on_a_clusters_centroid_selects_its_track(pipeline):
    attempts = 0
    while True:  # the tracker may have moved on a frame; a stable cluster's track is the same there
        attempts += 1
        clusters, tracks = latest_pair(pipeline)
        picked = pick_pixel(clusters, tracks)
        if picked is None:
            assert attempts < 40, "no cluster centroid on its own mask, clear of the others"
            time.sleep(0.2)
            continue
        pixel, track = picked
        since = time.monotonic()
        ok, reply = select_json(pipeline, {"pixel": pixel})
        assert ok, reply
        if reply["track"] == track or attempts >= 5:
            break
    assert reply == {"v": 1, "ok": True, "track": track}, f"pixel {pixel} of frame {clusters['seq']}"
    pipeline.timings["pixel_attempts"] = attempts
    target_after(pipeline, since, lambda t: t["track"] == track, f"no target message naming track {track}")


def test_select_none_clears_the_target(pipeline):
    _, tracks = latest_pair(pipeline)
    assert select_json(pipeline, {"track": tracks["tracks"][0]["id"]})[0]
    since = time.monotonic()
    ok, reply = select_json(pipeline, {"none": True})
    assert ok and reply == {"v": 1, "ok": True, "track": None}
    target_after(pipeline, since, lambda t: t["track"] is None and t["position_m"] is None,
                 "no target message without a track")
    time.sleep(0.3)
    assert all(t["track"] is None for t in pipeline.target.values(since + 0.2))


@pytest.mark.parametrize(("payload", "field"), [
    (b'{"track": "x"}', "track"),
    (b'{"track": 1.5}', "track"),
    (b'{"track": true}', "track"),
    (b'{"track": 987654321}', "track"),  # no such track
    (b'{"pixel": [1]}', "pixel"),
    (b'{"pixel": [1, 2, 3]}', "pixel"),
    (b'{"pixel": "1,2"}', "pixel"),
    (b'{"pixel": [1, NaN]}', "pixel"),
    (b'{"none": false}', "none"),
    (b'{"track": 1, "none": true}', ("track", "none")),
    (b'{"pixel": [1, 2], "track": 3}', ("track", "pixel")),
    (b"{}", ("track", "pixel", "none")),
    (b'{"colour": "red"}', "colour"),
    (b'{"v": 2, "none": true}', "v"),
    (b"not json", None),
    (b"[1, 2]", None),
    (b"", None),
])
def test_bad_select_requests_get_the_fixed_error_json_naming_the_field(pipeline, payload, field):
    _, tracks = latest_pair(pipeline)
    track = max(tracks["tracks"], key=lambda x: x["seen"])["id"]
    assert select_json(pipeline, {"track": track})[0]
    ok, reply = select(pipeline, payload)
    assert not ok, reply
    assert set(reply) == {"v", "error", "field"} and reply["v"] == 1
    assert isinstance(reply["error"], str) and reply["error"]
    if isinstance(field, tuple):
        assert reply["field"] in field, reply
    else:
        assert reply["field"] == field, reply
    # nothing changed: the frames after it still name the track selected before
    since = time.monotonic()
    after = poll("fewer than 3 target messages after a bad request",
                 lambda: len(pipeline.target.values(since)) >= 3 and pipeline.target.values(since), procs=pipeline.procs)
    assert {t["track"] for t in after} == {track}


def test_the_processes_are_still_running(pipeline):
    for proc in pipeline.procs:
        assert proc.popen.poll() is None, proc.output
