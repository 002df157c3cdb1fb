"""Viewer: frames drawn per second in headless chromium, send→draw latency, the viewer's CPU.

``kinectd bench viewer [--quick]``: serve (emulated Kinect, the chase scene), clusters workers and the
tracker when the perception is installed, and ``kinectd view`` run as subprocesses on loopback; a
headless chromium (Debian's, through playwright) opens the page. Over a window after warm-up:

* fps: frames drawn on the canvas per second (the page's own counter);
* send→draw: the viewer stamps each message just before sending it, the page subtracts that from the
  wall clock when it has drawn the frame (one host, one clock);
* cpu: the viewer process's CPU time over the window / wall time (100 % = one core).
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import threading
import time

from . import emit

CHROMIUM = ("/usr/bin/chromium", "/usr/bin/chromium-headless-shell", "/usr/lib/chromium/chromium")
FLAGS = ["--disable-gpu", "--disable-quic", "--gaia-url=http://127.0.0.1:9",
         "--component-updater=url-source=http://127.0.0.1:9"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="a 4 s window instead of 15 s")
    parser.add_argument("--scene", default="chase", help="the emulator's scene (default chase)")


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Proc:
    def __init__(self, *args: str) -> None:
        self.popen = subprocess.Popen([sys.executable, "-m", "kinect_service.cli", *args], stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(line.rstrip() for line in self.popen.stdout), daemon=True).start()

    def wait_for(self, pattern: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if found := re.search(pattern, line):
                    return found.group(1)
            if self.popen.poll() is not None:
                break
            time.sleep(0.1)
        raise RuntimeError(f"no {pattern!r} from the process:\n" + "\n".join(self.lines[-20:]))

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.terminate()
        try:
            self.popen.wait(10)
        except subprocess.TimeoutExpired:
            self.popen.kill()


def _perception_available() -> bool:
    from importlib.util import find_spec

    return find_spec("kinect_service.perception") is not None and find_spec("kinect_service.tracker") is not None


def run(args: argparse.Namespace) -> int:
    from playwright.sync_api import sync_playwright

    chromium = next((c for c in CHROMIUM if os.path.exists(c)), None)
    if chromium is None:
        print("bench viewer: no chromium (apt-get install --no-install-recommends chromium)", file=sys.stderr)
        return 1
    window = 4.0 if args.quick else 15.0
    endpoint = _free_endpoint()
    procs = [_Proc("serve", "--device", f"emu://{args.scene}", "--ir", "--listen", endpoint, "--quiet")]
    pipeline = "serve+view"
    if _perception_available():
        procs += [_Proc("worker", "clusters", "--id", f"bench{i}", "--connect", endpoint) for i in range(2)]
        procs.append(_Proc("tracker", "--connect", endpoint))
        pipeline = "serve+2 clusters workers+tracker+view"
    view = _Proc("view", "--port", "0", "--connect", endpoint, "--wait", "60")
    procs.append(view)
    try:
        url = view.wait_for(r"open (http://\S+)")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
            page = browser.new_page(viewport={"width": 1100, "height": 700})
            page.goto(url)
            page.wait_for_function("viewerStats.drawn >= 30", timeout=60_000)
            time.sleep(1.0)
            drawn0, cpu0, t0 = page.evaluate("viewerStats.drawn"), _cpu_seconds(view.popen.pid), time.monotonic()
            page.evaluate("viewerStats.latencies = []")
            latencies: list[float] = []
            while (left := window - (time.monotonic() - t0)) > 0:  # the page keeps only its last 300
                time.sleep(min(2.0, left))
                latencies += page.evaluate("viewerStats.latencies.splice(0)")
            drawn1, cpu1, t1 = page.evaluate("viewerStats.drawn"), _cpu_seconds(view.popen.pid), time.monotonic()
            received = page.evaluate("viewerStats.received")
            skipped = page.evaluate("viewerStats.skipped")
            browser.close()
    finally:
        for proc in reversed(procs):
            proc.stop()
    wall = t1 - t0
    latencies.sort()
    tags = {"pipeline": pipeline, "scene": args.scene, "window_s": round(wall, 1)}
    emit("viewer", "fps_drawn", (drawn1 - drawn0) / wall, **tags)
    emit("viewer", "send_to_draw_p50_ms", statistics.median(latencies), **tags)
    emit("viewer", "send_to_draw_p95_ms", latencies[int(0.95 * (len(latencies) - 1))], **tags)
    emit("viewer", "server_cpu_percent", 100.0 * (cpu1 - cpu0) / wall, **tags)
    emit("viewer", "skipped_in_page", skipped, received=received, **tags)
    return 0
