"""The deployment's access rules (docs/deploy/robot.json5), enforced by a real `kinectd serve`:
workers may take work and calibration and publish results, never control; operators may control."""

from __future__ import annotations

import json
import re
import time

import pytest
import zenoh

from kinect_service.keys import Keys
from kinect_service.worker import find_service

from .procs import ROOT, Proc, free_endpoint, processes

pytestmark = pytest.mark.timeout(120)

PASSWORDS = {"worker": "w-secret", "tracker": "t-secret", "viewer": "v-secret", "operator": "o-secret"}


def _robot_config(tmp_path, endpoint: str) -> str:
    credentials = tmp_path / "credentials.txt"
    credentials.write_text("".join(f"{user}:{password}\n" for user, password in PASSWORDS.items()))
    text = (ROOT / "docs" / "deploy" / "robot.json5").read_text()
    text = text.replace("tcp/ROBOT_ADDRESS:7460", endpoint).replace("/etc/kinectd/credentials.txt", str(credentials))
    path = tmp_path / "robot.json5"
    path.write_text(text)
    return str(path)


def _session(tmp_path, endpoint: str, user: str, password: str) -> zenoh.Session:
    text = (ROOT / "docs" / "deploy" / ("operator.json5" if user == "operator" else "worker.json5")).read_text()
    text = text.replace("tcp/ROBOT_ADDRESS:7460", endpoint)
    text = re.sub(r'user: "\w+", password: "[^"]*"', f'user: "{user}", password: "{password}"', text)
    path = tmp_path / f"{user}.json5"
    path.write_text(text)
    return zenoh.open(zenoh.Config.from_file(str(path)))


def _answers(session: zenoh.Session, key: str, payload: bytes | None = None) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, payload=payload, timeout=2.0) if r.ok is not None]


def test_workers_get_work_and_publish_results_but_cannot_control(tmp_path):
    endpoint = free_endpoint()
    with processes() as procs:
        procs.append(Proc("serve", "--device", "emu://pattern?seed=8", "--zenoh-config", _robot_config(tmp_path, endpoint)))
        operator = None
        deadline = time.monotonic() + 30
        while operator is None:
            try:
                operator = _session(tmp_path, endpoint, "operator", PASSWORDS["operator"])
            except zenoh.ZError:
                assert time.monotonic() < deadline, procs[0].output
                time.sleep(0.5)
        keys = Keys(find_service(operator, None, 30))
        worker = _session(tmp_path, endpoint, "worker", PASSWORDS["worker"])
        try:
            # allowed: find the service, take a frame, read the calibration, publish a result
            assert find_service(worker, None, 10) == keys.serial
            frames = _answers(worker, f"{keys.work_depth}?worker=clusters/acl;deadline_ms=2000")
            assert len(frames) == 1 and frames[0][:4] == b"KDC1"
            assert json.loads(_answers(worker, keys.calibration)[0])["source"] == "device"
            seen = []
            sub = operator.declare_subscriber(keys.results("clusters"), lambda s: seen.append(s.payload.to_bytes()))
            time.sleep(0.3)
            worker.put(keys.results("clusters"), b'{"v":1,"seq":1}')
            time.sleep(0.5)
            assert seen == [b'{"v":1,"seq":1}']
            # denied: control, and subscribing to frames
            assert _answers(worker, keys.control("tilt"), b'{"degrees": 5}') == []
            assert _answers(worker, keys.control("led"), b'{"color": "red"}') == []
            frames_seen = []
            worker.declare_subscriber(keys.depth, lambda s: frames_seen.append(1))
            operator.declare_subscriber(keys.depth, lambda s: None)  # someone allowed listens: frames flow
            time.sleep(1.0)
            assert frames_seen == []
            # the operator may control
            reply = json.loads(_answers(operator, keys.control("led"), b'{"color": "red"}')[0])
            assert reply["ok"] is True and reply["color"] == "red"
            sub.undeclare()
        finally:
            worker.close()
            operator.close()
        # a wrong password does not even connect
        with pytest.raises(zenoh.ZError):
            _session(tmp_path, endpoint, "worker", "not-the-password")
        assert procs[0].interrupt() == 0, procs[0].output
