"""``kinectd demo``: the whole pipeline on one machine, on loopback, with one live status line.

``kinectd serve`` on an emulated Kinect walking the ``chase`` scene, two ``kinectd worker clusters``,
``kinectd tracker`` and ``kinectd view`` (its URL is printed), each its own process, exactly as they
would run on a robot and two PCs. The demo itself is a client that watches: frame rate, each worker's
share, the end-to-end latency (a frame's capture host time → its worker's receipt, same clock on one
machine) and the target. Ctrl-C (or ``--duration``) stops everything cleanly.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter, deque
from typing import Any

import zenoh

from .keys import Keys
from .worker import find_service
from .zenoh_setup import ZenohOptions, open_client

__all__ = ["Demo"]

PERSON_F_PX = 580.0  # the Kinect depth camera's focal length, roughly: pixels → metres at a depth


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Demo:
    def __init__(self, scene: str = "chase", workers: int = 2, worker_kind: str = "clusters",
                 endpoint: str | None = None, seed: int = 1, view_port: int | None = 8080, ir: bool = False,
                 view_bind: str = "127.0.0.1") -> None:
        self.scene, self.workers, self.worker_kind, self.seed = scene, workers, worker_kind, seed
        self.view_port, self.view_bind, self.ir = view_port, view_bind, ir
        self.view_url: str | None = None
        self.endpoint = endpoint or _free_endpoint()
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self._latency: deque[float] = deque(maxlen=300)
        self._shares: Counter[str] = Counter()
        self._target: dict[str, Any] | None = None
        self._status: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._tracks: list[dict[str, Any]] = []
        self.picked: int | None = None  # the track the demo picked as the target (None: not yet)
        self._lost_since: float | None = None

    def _spawn(self, name: str, *args: str, stdout: int = subprocess.DEVNULL) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-m", "kinect_service.cli", *args], stdout=stdout,
                                stderr=subprocess.PIPE, text=True)
        self.procs.append((name, proc))
        return proc

    def _start_view(self, timeout: float = 30.0) -> None:
        """Start ``kinectd view`` and read the URL it prints (it binds before it says so)."""
        proc = self._spawn("view", "view", "--port", str(self.view_port), "--bind", self.view_bind,
                           "--connect", self.endpoint, "--wait", str(timeout), stdout=subprocess.PIPE)
        found: list[str] = []
        ready = threading.Event()

        def read() -> None:
            for line in proc.stdout:
                if not found and "open http" in line:
                    found.append(line.split("open ", 1)[1].split()[0])
                    ready.set()
            ready.set()

        threading.Thread(target=read, name="demo-view-stdout", daemon=True).start()
        ready.wait(timeout)
        self.view_url = found[0] if found else None

    def start(self) -> Keys:
        ep = self.endpoint
        self._spawn("serve", "serve", "--device", f"emu://{self.scene}?seed={self.seed}", "--listen", ep, "--quiet",
                    "--status-every", "3600", *(["--ir"] if self.ir else []))
        session = open_client(ZenohOptions(connect=(ep,)), wait=30, what="kinectd demo")
        self.session = session
        keys = Keys(find_service(session, None, 30))
        for i in range(self.workers):
            args = ["worker", self.worker_kind, "--id", f"demo{i}", "--connect", ep]
            self._spawn(f"worker {i}", *args)
        if self.worker_kind == "clusters":
            self._spawn("tracker", "tracker", "--connect", ep)
        if self.view_port is not None:
            self._start_view()
        self._subs = [
            session.declare_subscriber(keys.results(self.worker_kind), self._on_result),
            session.declare_subscriber(keys.status, self._on_status),
            session.declare_subscriber(keys.target, self._on_target),
            session.declare_subscriber(keys.tracks, self._on_tracks),
        ]
        self.keys = keys
        return keys

    def _on_result(self, sample: zenoh.Sample) -> None:
        r = json.loads(sample.payload.to_bytes())
        with self._lock:
            self._shares[r["worker"]] += 1
            if r.get("received_ns") and r.get("host_time_ns"):
                self._latency.append((r["received_ns"] - r["host_time_ns"]) / 1e6)

    def _on_status(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._status = json.loads(sample.payload.to_bytes())

    def _on_tracks(self, sample: zenoh.Sample) -> None:
        tracks = json.loads(sample.payload.to_bytes()).get("tracks", [])
        with self._lock:
            self._tracks = tracks

    def pick_target(self) -> int | None:
        """When nobody has chosen a target, or the target has been gone for 3 s: select the nearest person-sized track (its box
        1.3–2.1 m tall and 0.25–1.2 m wide at its depth, seen ≥ 30 times) so the status line has a
        position to show. A click in the viewer changes it."""
        if self.worker_kind != "clusters":
            return None
        with self._lock:
            tracks, target = list(self._tracks), self._target
        if target and target.get("track") is not None:
            self.picked = target["track"]
            self._lost_since = None
            return None
        if self.picked is not None:  # the target was lost (or cleared): pick again after 3 s
            now = time.monotonic()
            self._lost_since = self._lost_since or now
            if now - self._lost_since < 3.0:
                return None
        def size_m(t: dict[str, Any]) -> tuple[float, float]:
            x0, y0, x1, y1 = t["bbox"]
            z = t["position_m"][2]
            return (x1 - x0) * z / PERSON_F_PX, (y1 - y0) * z / PERSON_F_PX

        people = [t for t in tracks if t.get("seen", 0) >= 30 and 0.25 <= size_m(t)[0] <= 1.2
                  and 1.3 <= size_m(t)[1] <= 2.1]
        if not people:
            return None
        best = min(people, key=lambda t: t["position_m"][2])
        for reply in self.session.get(self.keys.tracker_select, payload=json.dumps({"track": best["id"]}), timeout=5.0):
            if reply.ok is not None:
                self.picked = best["id"]
                self._lost_since = None
                return self.picked
        return None

    def _on_target(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._target = json.loads(sample.payload.to_bytes())

    def line(self) -> str:
        with self._lock:
            latencies = sorted(self._latency)
            shares, total = dict(self._shares), sum(self._shares.values())
            status, target = dict(self._status), self._target
            self._shares.clear()
        fps = status.get("fps", {}).get("depth", 0.0)
        share_text = ", ".join(f"{w.split('/')[-1]} {100 * n / total:.0f}%" for w, n in sorted(shares.items())) or "-"
        if latencies:
            p50 = latencies[len(latencies) // 2]
            p99 = latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]
            latency = f"latency p50 {p50:.1f} ms p99 {p99:.1f} ms"
        else:
            latency = "latency -"
        if target and target.get("position_m"):
            x, y, z = target["position_m"]
            target_text = f"target {target.get('track')} at ({x:+.2f}, {y:+.2f}, {z:.2f}) m"
        else:
            target_text = "target -"
        return (f"{status.get('state', '?')}: depth {fps:.1f} fps | workers {status.get('workers', 0)}: {share_text} | "
                f"{latency} | {target_text}")

    def failed(self) -> str | None:
        for name, proc in self.procs:
            if proc.poll() is not None:
                return f"{name} exited with {proc.returncode}: {proc.stderr.read()[-2000:]}"
        return None

    def stop(self) -> None:
        for sub in getattr(self, "_subs", []):
            sub.undeclare()
        if hasattr(self, "session"):
            self.session.close()
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10
        for _, proc in self.procs:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def run(scene: str, duration: float | None, workers: int, worker_kind: str, view_port: int | None = 8080,
        ir: bool = False, view_bind: str = "127.0.0.1") -> int:
    demo = Demo(scene=scene, workers=workers, worker_kind=worker_kind, view_port=view_port, ir=ir, view_bind=view_bind)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"kinectd demo: serve on emu://{scene}, {workers} {worker_kind} workers"
          f"{' and the tracker' if worker_kind == 'clusters' else ''}, on {demo.endpoint}; Ctrl-C to stop", flush=True)
    code = 0
    try:
        demo.start()
        if demo.view_port is not None:
            if demo.view_url:
                print(f"kinectd demo: the viewer is at {demo.view_url} — open it in a browser", flush=True)
            else:
                print("kinectd demo: the viewer did not start (is the port taken? try --view-port 0)",
                      file=sys.stderr, flush=True)
        started = time.monotonic()
        while not stop.wait(1.0):
            problem = demo.failed()
            if problem:
                print(f"kinectd demo: {problem}", file=sys.stderr)
                code = 1
                break
            picked = demo.pick_target()
            if picked is not None:
                print(f"kinectd demo: following track {picked} (the nearest person in view, as no target was "
                      f"selected or it was lost; click one in the viewer to choose)", flush=True)
            print(demo.line(), flush=True)
            if duration is not None and time.monotonic() - started >= duration:
                break
    finally:
        demo.stop()
    print("kinectd demo: stopped", flush=True)
    return code
