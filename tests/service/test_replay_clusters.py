"""Record a live run with a clusters worker, replay it to a fresh worker: the same clusters per seq.

The acceptance of the service issue: ``kinectd record`` then ``kinectd serve --from-recording`` with
fresh workers gives identical clusters for every seq processed in both runs (the recording carries
the frames' exact bytes and the calibration; detection is a pure function of them).
"""

from __future__ import annotations

import json
import time

import pytest

from kinect_service.record import read_recording

from .procs import (
    Collector,
    Proc,
    client,
    free_endpoint,
    processes,
    serve,
    wait_for_service,
    wait_for_workers,
)

pytestmark = pytest.mark.timeout(240)

TIMING_FIELDS = ("worker", "received_ns", "published_ns", "process_ms", "host_time_ns")


def comparable(result: dict) -> str:
    """A clusters result without what legitimately differs between runs (who, when)."""
    return json.dumps({k: v for k, v in result.items() if k not in TIMING_FIELDS}, sort_keys=True)


def test_replaying_a_recording_to_fresh_workers_gives_identical_clusters(tmp_path):
    path = tmp_path / "walk.mcap"
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://walk?seed=3"))
        session = client(endpoint)
        keys = wait_for_service(session)
        procs.append(Proc("worker", "clusters", "--id", "live", "--connect", endpoint))
        wait_for_workers(session, keys, 1, timeout=60)
        live = Collector(session, keys.results("clusters"))
        deadline = time.monotonic() + 60
        while not live.values() and time.monotonic() < deadline:  # the worker has its calibration and works
            time.sleep(0.2)
        assert live.values(), "the live worker published nothing"
        recorder = Proc("record", str(path), "--duration", "6", "--connect", endpoint)
        procs.append(recorder)
        assert recorder.popen.wait(60) == 0, recorder.output
        live.close()
        session.close()

    recorded_frames, recorded_clusters = set(), {}
    for message in read_recording(path):
        if message.key.endswith("/clusters"):
            result = json.loads(message.data)
            recorded_clusters[result["seq"]] = result
        elif message.key.endswith("/depth"):
            recorded_frames.add(message.key)
    assert recorded_frames and len(recorded_clusters) >= 15, len(recorded_clusters)
    assert any(r["clusters"] for r in recorded_clusters.values())  # the walker is in them

    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(Proc("serve", "--from-recording", str(path), "--listen", endpoint, "--status-every", "1"))
        session = client(endpoint, wait=30)
        keys = wait_for_service(session)
        replayed = Collector(session, keys.results("clusters"))
        procs.append(Proc("worker", "clusters", "--id", "fresh", "--connect", endpoint))
        deadline = time.monotonic() + 90
        count, grew = 0, time.monotonic()
        while time.monotonic() < deadline:  # until the replay is over: no new common seq for 5 s
            common = {r["seq"] for r in replayed.values()} & set(recorded_clusters)
            if len(common) > count:
                count, grew = len(common), time.monotonic()
            elif count and time.monotonic() - grew > 5.0:
                break
            time.sleep(0.5)
        results = {r["seq"]: r for r in replayed.values()}
        replayed.close()
        session.close()
        assert procs[0].interrupt() == 0, procs[0].output

    common = sorted(set(results) & set(recorded_clusters))
    assert len(common) >= 15, f"only {len(common)} seqs processed in both runs"
    different = [seq for seq in common if comparable(results[seq]) != comparable(recorded_clusters[seq])]
    assert not different, (f"{len(different)} of {len(common)} seqs differ, e.g. seq {different[0]}:\n"
                           f"{comparable(recorded_clusters[different[0]])[:800]}\n{comparable(results[different[0]])[:800]}")
