"""Service: end-to-end latency per codec, serve's own CPU at 30 fps, throughput with 1–3 workers.

``kinectd bench service [--quick]`` prints one JSON line per figure. Everything runs on loopback with
real Zenoh sessions: the service in this process, workers, the listening client and (for the CPU
figure) the emulated Kinect in their own processes.

* latency: a frame's capture host time (its last packet's arrival) → the worker's receipt of it, over
  ≥ 15 s at 30 fps after 1 s of warm-up, for each codec.
* cpu: the service at 30 fps depth + IR, both encoded and published to a subscriber, with the
  emulated Kinect in its own process (``kinectd emulate``, reached as ``emu+unix://``).
* throughput: frames processed per second with 1, 2 and 3 workers, for a sleeping and a spinning
  cost per frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from typing import Any

import zenoh

from kinect_service.serve import Service, ServiceOptions
from kinect_service.zenoh_setup import ZenohOptions, open_client

from . import emit

WARMUP_S = 1.0


def _free_endpoint() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _start_service(endpoint: str, *, ir: bool = False, depth_mode: str = "11bit", codec: str | None = None,
                   device: str = "emu://pattern?seed=1") -> Service:
    service = Service(ServiceOptions(device=device, ir=ir, depth_mode=depth_mode, depth_codec=codec,
                                     zenoh=ZenohOptions(listen=(endpoint,))))
    service.start(wait_for_device=20)
    deadline = time.monotonic() + 20
    while service.keys is None:
        if time.monotonic() > deadline:
            raise RuntimeError("the service did not come up")
        time.sleep(0.05)
    return service


def _workers(endpoint: str, count: int, cost_ms: float, cpu: bool) -> list[subprocess.Popen]:
    args = [sys.executable, "-m", "kinect_service.cli", "worker", "sleep", "--cost-ms", str(cost_ms), "--connect", endpoint]
    if cpu:
        args.append("--cpu")
    return [subprocess.Popen([*args, "--id", f"bench{i}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for i in range(count)]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


class _Results:
    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.items: list[tuple[float, dict[str, Any]]] = []
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.items.append((time.monotonic(), json.loads(sample.payload.to_bytes())))

    def since(self, t: float) -> list[dict[str, Any]]:
        return [v for at, v in self.items if at >= t]

    def close(self) -> None:
        self._sub.undeclare()


def _wait_workers(service: Service, count: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while len(service._workers) < count:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{count} workers did not join")
        time.sleep(0.1)


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def bench_latency(seconds: float) -> None:
    cases = [("kdz", "11bit"), ("png16", "11bit"), ("rvl", "11bit"), ("raw", "11bit"), ("png8", "mm"), ("jpeg8", "mm")]
    for codec, mode in cases:
        endpoint = _free_endpoint()
        service = _start_service(endpoint, depth_mode=mode, codec=codec)
        procs = _workers(endpoint, 1, 1.0, False)
        session = open_client(ZenohOptions(connect=(endpoint,)), wait=20)
        try:
            _wait_workers(service, 1)
            results = _Results(session, service.keys.results("sleep"))
            time.sleep(WARMUP_S)
            start = time.monotonic()
            time.sleep(seconds)
            latencies = [(r["received_ns"] - r["host_time_ns"]) / 1e6 for r in results.since(start)]
            results.close()
            emit("latency", f"capture_to_worker_ms_{codec}", statistics.median(latencies), unit="ms",
                 p95=round(_percentile(latencies, 0.95), 3), p99=round(_percentile(latencies, 0.99), 3),
                 max=round(max(latencies), 3), frames=len(latencies), seconds=seconds, depth_mode=mode,
                 note="capture host time = the frame's last packet's arrival; loopback; 1 worker")
        finally:
            session.close()
            _stop(procs)
            service.stop()


_LISTENER = """
import sys, time, zenoh
from kinect_service.zenoh_setup import ZenohOptions, open_client
s = open_client(ZenohOptions(connect=(sys.argv[1],)), wait=20)
n = [0]
subs = [s.declare_subscriber(f"kinect/{sys.argv[2]}/{k}", lambda x: n.__setitem__(0, n[0] + 1)) for k in ("depth", "ir")]
time.sleep(float(sys.argv[3]))
for sub in subs:
    sub.undeclare()
s.close()
print(n[0], flush=True)
"""


def bench_cpu(seconds: float, runs: int) -> None:
    """serve's own CPU at 30 fps depth + IR, both encoded and published to a listener, with the
    emulated Kinect in another process (``kinectd emulate``, reached as ``emu+unix://``).

    serve's process still does the link's side of the USB stand-in (submitting transfers over the
    socket, receiving their data): on a real Kinect that is libusb's C and the kernel's, so it is
    measured on thread clocks and reported apart; the headline figure leaves it out."""
    figures = [_serve_cpu_once(seconds) for _ in range(runs)]
    serve = [f["serve"] for f in figures]
    last = figures[-1]
    emit("cpu", "serve_cpu_percent_of_one_core", statistics.median(serve), unit="%", runs=runs,
         range=[round(min(serve), 1), round(max(serve), 1)], seconds_each=round(last["wall"], 1),
         depth_fps=last["depth_fps"], ir_fps=last["ir_fps"], codec=last["codec"],
         with_usb_stand_in_percent=[f["process"] for f in figures], usb_stand_in_percent=[f["libusb"] for f in figures],
         emulator_process_percent=[f["emulator"] for f in figures], listener_received=last["received"],
         how="median over runs; the emulator in its own process (emu+unix://); serve's process CPU less the "
             "link's libusb stand-in (iso calls on the driver's threads, callbacks excluded, and the link's "
             "reader thread; thread clocks)")


def _process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of another process (Linux /proc)."""
    import os
    from pathlib import Path

    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _serve_cpu_once(seconds: float) -> dict[str, Any]:
    import tempfile

    with tempfile.TemporaryDirectory(prefix="kinectd-bench-") as tmp:
        socket_path = f"{tmp}/kinect.sock"
        emulator = subprocess.Popen([sys.executable, "-m", "kinect_service.cli", "emulate", "emu://pattern?seed=1",
                                     "--socket", socket_path, "--status-every", "3600"],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            emulator.stdout.readline()  # "emulating Kinect …": the socket is up
            endpoint = _free_endpoint()
            service = _start_service(endpoint, ir=True, device=f"emu+unix://{socket_path}")
            client = service._emulator
            listener = subprocess.Popen([sys.executable, "-c", _LISTENER, endpoint, service.keys.serial,
                                         str(seconds + 4)], stdout=subprocess.PIPE, text=True)
            try:
                time.sleep(3.0)  # the listener connects and subscribes; encoding starts
                published0 = dict(service.published)
                cpu0, wall0 = time.process_time(), time.monotonic()
                lib0, emu0 = client.libusb_cpu_seconds(), _process_cpu_s(emulator.pid)
                time.sleep(seconds)
                wall = time.monotonic() - wall0
                process = time.process_time() - cpu0
                lib, emu = client.libusb_cpu_seconds() - lib0, _process_cpu_s(emulator.pid) - emu0
                rates = {s: (service.published[s] - published0[s]) / wall for s in ("depth", "ir")}
                received = int(listener.communicate(timeout=30)[0].strip() or 0)
            finally:
                listener.kill()
                service.stop()
        finally:
            emulator.terminate()
            try:
                emulator.wait(10)
            except subprocess.TimeoutExpired:
                emulator.kill()
    return {"serve": round((process - lib) / wall * 100, 1), "process": round(process / wall * 100, 1),
            "libusb": round(lib / wall * 100, 1), "emulator": round(emu / wall * 100, 1), "wall": wall,
            "depth_fps": round(rates["depth"], 1), "ir_fps": round(rates["ir"], 1), "codec": dict(service.codecs),
            "received": received}


def bench_throughput(seconds: float, cost_ms: float) -> None:
    for cpu in (False, True):
        for count in (1, 2, 3):
            endpoint = _free_endpoint()
            service = _start_service(endpoint)
            procs = _workers(endpoint, count, cost_ms, cpu)
            session = open_client(ZenohOptions(connect=(endpoint,)), wait=20)
            try:
                _wait_workers(service, count)
                results = _Results(session, service.keys.results("sleep"))
                time.sleep(WARMUP_S + 1.0)
                start = time.monotonic()
                time.sleep(seconds)
                done = results.since(start)
                results.close()
                shares = {}
                for r in done:
                    shares[r["worker"]] = shares.get(r["worker"], 0) + 1
                emit("throughput", f"frames_per_s_{'cpu' if cpu else 'sleep'}_{count}_workers", len(done) / seconds,
                     unit="fps", cost_ms=cost_ms, offered_fps=30, shares=sorted(shares.values()),
                     note="2 cores shared by the service, the emulator and the workers" if cpu else "")
            finally:
                session.close()
                _stop(procs)
                service.stop()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke check)")
    parser.add_argument("--cost-ms", type=float, default=50.0, help="worker cost per frame for the throughput runs")


def run(args: argparse.Namespace) -> int:
    q = args.quick
    bench_latency(3.0 if q else 15.0)
    bench_cpu(3.0 if q else 10.0, 1 if q else 5)
    bench_throughput(3.0 if q else 8.0, args.cost_ms)
    return 0
