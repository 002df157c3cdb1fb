"""kinectd serve with workers and clients, each in its own process, over real Zenoh on loopback."""

from __future__ import annotations

import collections
import itertools
import json
import time

import numpy as np
import pytest

import depth_codecs
from kinect_driver.emulator import T0, frame_for
from kinect_service.client import RemoteKinect
from kinect_service.messages import ControlError

from .procs import (
    Collector,
    Proc,
    client,
    free_endpoint,
    processes,
    serve,
    wait_for_service,
    wait_for_workers,
    worker,
)

pytestmark = pytest.mark.timeout(240)


def test_frames_arrive_as_sent_and_three_workers_share_them_with_none_lost():
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://pattern?seed=4"))
        session = client(endpoint)
        keys = wait_for_service(session)
        for i in range(3):
            procs.append(worker(endpoint, f"w{i}", 45))  # 3 x 22 fps of capacity for 30 fps: a steady load
        wait_for_workers(session, keys, 3)
        results = Collector(session, keys.results("sleep"))
        statuses = Collector(session, keys.status)
        with RemoteKinect(connect=(endpoint,)) as kinect:
            frames = [kinect.read(timeout=5.0) for _ in range(30)]
        for f in frames:  # what the emulator sent, recomputed here from (scene, seed, stream, index)
            k = (f.timestamp - T0["depth"]) // 2_000_000
            assert np.array_equal(f.array, frame_for("pattern", 4, "depth", "11bit", k)), f"frame seq {f.seq} differs"
            assert f.units == "disparity" and f.codec == "kdz"
        time.sleep(1.0)  # warm-up
        start = time.monotonic()
        before_status = statuses.values()[-1]
        work_before = before_status["work"]
        time.sleep(8.0)
        steady = results.values(since=start)
        end = time.monotonic()
        # the count of unclaimed frames from a status published after the window (status comes once
        # a second: the one before the window's end would miss frames unclaimed in its last second)
        deadline = end + 5.0
        while not statuses.values(since=end) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert statuses.values(since=end), "no status after the window"
        work_after = statuses.values(since=end)[0]["work"]
        by_seq = collections.defaultdict(list)
        for r in steady:
            by_seq[r["seq"]].append(r["worker"])
        assert all(len(w) == 1 for w in by_seq.values()), "a frame was processed by two workers"
        seqs = sorted(by_seq)
        assert len(seqs) >= 200
        # a frame no worker was waiting for is dropped by design (unclaimed), and so is one that a newer
        # frame replaced before the publisher thread sent it or that the driver's queue dropped (latest
        # wins; both counted): every other one must arrive
        missing = sorted(set(range(seqs[0], seqs[-1] + 1)) - set(seqs))
        unclaimed = work_after["unclaimed"] - work_before["unclaimed"]
        replaced = work_after["replaced"] - work_before["replaced"]
        dropped = statuses.values(since=end)[0]["frames_dropped"]["depth"] - before_status["frames_dropped"]["depth"]
        assert len(missing) <= unclaimed + replaced + dropped + 1, \
            f"frames lost between the service and the workers: {missing} (unclaimed {unclaimed}, replaced {replaced}, dropped {dropped})"
        assert replaced + dropped <= 0.02 * len(seqs), f"{replaced} frames replaced and {dropped} dropped under a steady load"
        assert unclaimed <= 0.02 * len(seqs), f"{unclaimed} frames found no waiting worker under a steady load"
        shares = collections.Counter(w[0] for w in by_seq.values())
        assert set(shares) == {"sleep/w0", "sleep/w1", "sleep/w2"}
        for name, count in shares.items():
            assert abs(count / len(seqs) - 1 / 3) <= 0.15 / 3, f"{name} took {count} of {len(seqs)}"
        # one worker dies: the others carry on, losing at most the frame it held
        work_at_kill = statuses.values()[-1]["work"]
        procs[1].kill()
        killed_at = time.monotonic()
        time.sleep(4.0)
        after = sorted({r["seq"] for r in results.values(since=killed_at)})
        assert after, "nothing was processed after the kill"
        gaps = [b - a - 1 for a, b in itertools.pairwise(after) if b - a > 1]
        # two workers at 22 fps each still take 30 fps, but on a loaded machine a frame can find both
        # busy: such a frame is unclaimed (dropped by design, and counted); any other is lost
        unclaimed_after = statuses.values()[-1]["work"]["unclaimed"] - work_at_kill["unclaimed"]
        assert sum(gaps) <= 1 + unclaimed_after, f"frames lost after the kill: {gaps} ({unclaimed_after} unclaimed)"
        assert unclaimed_after <= 0.05 * len(after), f"{unclaimed_after} of {len(after)} frames found no worker"
        assert {r["worker"] for r in results.values(since=killed_at + 0.5)} == {"sleep/w1", "sleep/w2"}
        lost_at_kill = (after[0] - seqs[-1] - 1) if after[0] > seqs[-1] else 0
        assert lost_at_kill <= 40  # the frames between the window's end and the kill, nothing more
        results.close()
        statuses.close()
        session.close()
        assert procs[0].interrupt() == 0, procs[0].output


def test_control_requests_are_validated_and_carried_out():
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://pattern?seed=5"))
        with RemoteKinect(connect=(endpoint,), wait=30) as kinect:
            assert kinect.tilt(12)["degrees"] == 12.0
            assert kinect.led("red") == {"v": 1, "ok": True, "color": "red"}
            codec_before = kinect.status()["codec"]
            bad = [("tilt", {"degrees": 31}, "degrees"), ("tilt", {"deg": 3}, "deg"), ("led", {"color": "pink"}, "color"),
                   ("mode", {"depth": "42bit"}, "depth"), ("codec", {"depth": "gif"}, "depth")]
            for verb, request, field in bad:
                with pytest.raises(ControlError) as err:
                    kinect._control(verb, request)
                assert err.value.reply["field"] == field and err.value.reply["v"] == 1
            assert kinect.status()["codec"] == codec_before  # nothing changed
            assert kinect.codec(depth="png16")["depth"] == "png16"
            time.sleep(0.3)
            assert kinect.read(timeout=5.0).codec == "png16"
            assert kinect.mode(depth="mm")["depth"] == "mm"
            deadline = time.monotonic() + 10
            while kinect.read(timeout=5.0).units != "mm":
                assert time.monotonic() < deadline
            deadline = time.monotonic() + 10
            while abs((kinect.status()["tilt"]["angle_deg"] or 0) - 12) > 1:
                assert time.monotonic() < deadline, "the tilt never reached 12 degrees"
        assert procs[0].interrupt() == 0, procs[0].output


def test_an_unplugged_kinect_shows_disconnected_and_streaming_resumes_by_itself():
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://pattern?seed=6&unplug_at_s=5&replug_at_s=8"))
        session = client(endpoint)
        keys = wait_for_service(session)
        statuses = Collector(session, keys.status)
        with RemoteKinect(connect=(endpoint,)) as kinect:
            before = kinect.read(timeout=10.0)
            deadline = time.monotonic() + 25
            states: list[str] = []
            while time.monotonic() < deadline:
                states = [s["state"] for s in statuses.values()]
                if "disconnected" in states and states[-1] == "streaming" and states.index("disconnected") < len(states) - 1:
                    break
                time.sleep(0.2)
            assert "disconnected" in states, states
            assert states[-1] == "streaming", states
            after = kinect.read(timeout=10.0)
            assert after.seq > before.seq and after.timestamp > before.timestamp  # monotonic across the replug
        statuses.close()
        session.close()
        assert procs[0].interrupt() == 0, procs[0].output


def test_a_garbage_payload_on_the_work_path_does_not_stop_a_worker():
    """The test is the service here: it answers the worker's first requests with garbage."""
    import zenoh

    from kinect_service.keys import Keys
    from kinect_service.zenoh_setup import ZenohOptions, open_service

    endpoint = free_endpoint()
    session = open_service(ZenohOptions(listen=(endpoint,)))
    keys = Keys("FAKE0000FAKE0000")
    token = session.liveliness().declare_token(keys.alive)
    answered = collections.Counter()
    frame = depth_codecs.encode(np.full((480, 640), 700, np.uint16), "kdz", units="disparity", meta={"seq": 1})
    good = depth_codecs.encode(np.full((480, 640), 800, np.uint16), "kdz", units="disparity", meta={"seq": 2})

    def on_work(query: zenoh.Query) -> None:
        with query:
            n = answered["n"]
            answered["n"] += 1
            if n < 3:
                query.reply(keys.work_depth, b"\x00garbage" * 10)
            elif n < 6:
                damaged = bytearray(frame)
                damaged[200:220] = b"\xff" * 20
                query.reply(keys.work_depth, bytes(damaged))
            else:
                query.reply(keys.work_depth, good)
            time.sleep(0.02)

    queryable = session.declare_queryable(keys.work_depth, on_work, complete=True)
    results = Collector(session, keys.results("sleep"))
    statuses = Collector(session, keys.worker_status("sleep", "g1"))
    with processes() as procs:
        procs.append(worker(endpoint, "g1", 1))
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (results.values() and statuses.values()):
            time.sleep(0.2)
        assert results.values(), procs[0].output
        assert all(r["seq"] == 2 for r in results.values())
        time.sleep(1.5)
        assert statuses.values()[-1]["decode_errors"] == 6
        assert procs[0].popen.poll() is None  # still running
        assert procs[0].interrupt() == 0
    queryable.undeclare()
    token.undeclare()
    session.close()


def test_recording_then_serving_it_again_gives_the_same_frames(tmp_path):
    endpoint = free_endpoint()
    path = tmp_path / "run.mcap"
    with processes() as procs:
        procs.append(serve(endpoint, "emu://pattern?seed=7"))
        session = client(endpoint)
        wait_for_service(session)
        with RemoteKinect(connect=(endpoint,)) as kinect:
            kinect.read(timeout=10.0)  # someone subscribes: frames are published
            recorder = Proc("record", str(path), "--duration", "3", "--connect", endpoint)
            procs.append(recorder)
            assert recorder.popen.wait(30) == 0, recorder.output
        session.close()
        assert procs[0].interrupt() == 0

    from kinect_service.record import FRAME_ENCODING, read_recording

    recorded = {}
    for message in read_recording(path):
        if message.encoding == FRAME_ENCODING and message.key.endswith("/depth"):
            recorded[depth_codecs.decode(message.data).seq] = message.data
    assert len(recorded) >= 60
    assert any(m.key.endswith("/calibration") for m in read_recording(path))

    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(Proc("serve", "--from-recording", str(path), "--listen", endpoint, "--status-every", "1"))
        with RemoteKinect(connect=(endpoint,), wait=30) as kinect:
            replayed = [kinect.read(timeout=5.0) for _ in range(20)]
            assert json.dumps(kinect.calibration)  # answered from the recording
        for frame in replayed:
            assert np.array_equal(frame.array, depth_codecs.decode(recorded[frame.seq]).array)
        assert procs[0].interrupt() == 0, procs[0].output


def test_status_lists_services_and_workers_and_tilt_goes_through_the_service():
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(serve(endpoint, "emu://pattern?seed=9"))
        session = client(endpoint)
        keys = wait_for_service(session)
        procs.append(worker(endpoint, "s1", 5))
        wait_for_workers(session, keys, 1)
        time.sleep(1.5)  # a worker status message
        status = Proc("status", "--connect", endpoint)
        assert status.popen.wait(30) == 0, status.output
        text = status.output
        assert f"kinect {keys.serial} (1414): streaming" in text
        assert f"worker sleep/s1 on {keys.serial}" in text
        tilt = Proc("tilt", "7", "--connect", endpoint)
        assert tilt.popen.wait(30) == 0, tilt.output
        assert "through the service" in tilt.output
        statuses = Collector(session, keys.status)
        deadline = time.monotonic() + 10
        while not any(abs((s["tilt"]["angle_deg"] or 0) - 7) <= 1 for s in statuses.values()):
            assert time.monotonic() < deadline
            time.sleep(0.2)
        bad = Proc("tilt", "70", "--connect", endpoint)
        assert bad.popen.wait(30) == 1 and "-27..+27" in bad.output
        statuses.close()
        session.close()
        for proc in procs:
            assert proc.interrupt() == 0, proc.output


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_serve_waits_for_a_kinect_that_is_not_there_and_stops_cleanly_on_a_signal(sig):
    import signal as signals

    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(Proc("serve", "--device", "usb://0000ABSENT0000", "--listen", endpoint, "--status-every", "1"))
        session = client(endpoint)
        keys = wait_for_service(session)
        assert keys.serial == "0000ABSENT0000"
        statuses = Collector(session, keys.status)
        time.sleep(3.0)
        states = {s["state"] for s in statuses.values()}
        assert states == {"starting"}, states
        assert procs[0].popen.poll() is None  # still waiting, not exited
        statuses.close()
        session.close()
        procs[0].popen.send_signal(getattr(signals, sig))
        assert procs[0].popen.wait(15) == 0, procs[0].output


def test_a_stream_the_usb_controller_has_no_bandwidth_for_is_reported_and_the_others_stream():
    endpoint = free_endpoint()
    # 3000 of the controller's 6000 bytes per microframe are held by something else: depth fits, IR not
    with processes() as started:
        started.append(serve(endpoint, "emu://pattern?usb_used=3000", "--ir"))
        session = client(endpoint)
        try:
            keys = wait_for_service(session)
            status = Collector(session, keys.status)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                values = [v for v in status.values() if v.get("fps", {}).get("depth", 0) > 5]
                if values:
                    break
                time.sleep(0.2)
            assert values, started[0].output
            last = values[-1]
            assert last["state"] == "streaming" and last["fps"]["ir"] == 0.0
            assert "bandwidth" in last["errors"]["ir"] and "another USB controller" in last["errors"]["ir"]
            assert "depth" not in last["errors"]
            status.close()
        finally:
            session.close()
        assert any("ir refused:" in line for line in started[0].lines)


def test_serve_with_the_emulator_in_another_process_and_that_process_killed_and_restarted(tmp_path):
    """kinectd emulate + kinectd serve --device emu+unix://: frames as sent; the emulator process
    killed is an unplug (status "disconnected"), started again a replug (streaming resumes)."""
    endpoint, sock = free_endpoint(), tmp_path / "kinect.sock"
    with processes() as procs:
        emulate = ("emulate", "emu://pattern?seed=8", "--socket", str(sock))
        procs.append(Proc(*emulate))
        deadline = time.monotonic() + 30
        while not sock.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        procs.append(serve(endpoint, f"emu+unix://{sock}"))
        session = client(endpoint)
        keys = wait_for_service(session)
        statuses = Collector(session, keys.status)
        with RemoteKinect(connect=(endpoint,)) as kinect:
            frames = [kinect.read(timeout=10.0) for _ in range(5)]
            for f in frames:
                k = (f.timestamp - T0["depth"]) // 2_000_000
                assert np.array_equal(f.array, frame_for("pattern", 8, "depth", "11bit", k)), f"frame seq {f.seq} differs"
            procs[0].kill()
            killed = time.monotonic()
            while time.monotonic() - killed < 20 and "disconnected" not in [s["state"] for s in statuses.values(killed)]:
                time.sleep(0.1)
            assert "disconnected" in [s["state"] for s in statuses.values(killed)], procs[1].output
            procs.append(Proc(*emulate))  # the same socket: a replug
            restarted = time.monotonic()
            after = kinect.read(timeout=30.0)
            while after.host_time_ns / 1e9 < time.time() - (time.monotonic() - restarted):
                after = kinect.read(timeout=30.0)  # a frame of the new emulator
            assert after.seq > frames[-1].seq and after.timestamp > frames[-1].timestamp  # monotonic across
            time.sleep(1.5)
            assert statuses.values()[-1]["state"] == "streaming", statuses.values()[-1]
        statuses.close()
        session.close()
        assert procs[1].interrupt() == 0, procs[1].output
