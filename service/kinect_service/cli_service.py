"""The ``kinectd`` commands of the Zenoh side: serve, worker, status, record (and tilt/led via a service)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from .keys import Keys
from .zenoh_setup import ZenohOptions, add_zenoh_arguments, open_client

__all__ = ["add_parsers", "control_via_service"]

log = logging.getLogger("kinectd")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def _device_url(args: argparse.Namespace) -> str | None:
    if getattr(args, "emulate", None):
        return f"emu://{args.emulate}"
    return getattr(args, "device", None)


def _stop_on_signals(stop: threading.Event) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())


# --- serve -----------------------------------------------------------------------------------------
def cmd_serve(args: argparse.Namespace) -> int:
    from .serve import Service, ServiceOptions

    _setup_logging(not args.quiet)
    options = ServiceOptions(device=_device_url(args), ir=args.ir, depth_mode=args.depth_mode,
                             depth_codec=args.depth_codec, ir_codec=args.ir_codec,
                             zenoh=ZenohOptions.from_args(args), recording=args.from_recording)
    service = Service(options)
    stop = threading.Event()
    _stop_on_signals(stop)
    service.start()
    try:
        while not stop.wait(args.status_every):
            status = service.status()
            fps = status["fps"]
            print(f"{status['state']}: depth {fps['depth']:.1f} fps, ir {fps['ir']:.1f} fps, workers {status['workers']}, "
                  f"dropped {status['frames_dropped']['depth']}/{status['frames_dropped']['ir']}, "
                  f"published {service.published['depth']}, unclaimed {service.unclaimed}"
                  + "".join(f"; {name} refused: {why}" for name, why in status.get("errors", {}).items()), flush=True)
    finally:
        service.stop()
    return 0


# --- workers ---------------------------------------------------------------------------------------
def cmd_worker(args: argparse.Namespace) -> int:
    from .worker import SleepProcessor, Worker, WorkerOptions

    _setup_logging(args.verbose)
    if args.kind == "sleep":
        process = SleepProcessor(args.cost_ms, "cpu" if args.cpu else "sleep")
    else:
        from .perception import clusters_process

        process = clusters_process()
    defaults = WorkerOptions(group=args.group or args.kind)
    options = WorkerOptions(group=args.group or args.kind, worker_id=args.id or defaults.worker_id,
                            serial=args.serial, zenoh=ZenohOptions.from_args(args))
    worker = Worker(options, process)
    stop = threading.Event()
    _stop_on_signals(stop)
    thread = threading.Thread(target=worker.run, name="worker", daemon=True)
    thread.start()
    while not stop.wait(0.2) and thread.is_alive():
        pass
    worker.stop()
    thread.join(5.0)
    return 0


# --- tracker ---------------------------------------------------------------------------------------
def cmd_tracker(args: argparse.Namespace) -> int:
    from .eval import parse_overrides
    from .perception import TrackingParams
    from .tracker import TrackerOptions, run_tracker

    _setup_logging(args.verbose)
    options = TrackerOptions(serial=args.serial, input=args.input, max_wait_s=args.reorder_ms / 1000.0,
                             params=TrackingParams.from_mapping(parse_overrides(args.track, "track")),
                             zenoh=ZenohOptions.from_args(args))
    stop = threading.Event()
    _stop_on_signals(stop)
    run_tracker(options, stop)
    return 0


# --- status ----------------------------------------------------------------------------------------
def cmd_status(args: argparse.Namespace) -> int:
    session = open_client(ZenohOptions.from_args(args), wait=args.wait, what="kinectd status")
    seen: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            value = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with lock:
            seen[str(sample.key_expr)] = value

    subs = [session.declare_subscriber("kinect/*/status", on_sample),
            session.declare_subscriber("kinect/*/workers/*/*/status", on_sample)]
    try:
        while True:
            time.sleep(1.2)
            with lock:
                snapshot = dict(sorted(seen.items()))
                seen.clear()
            if not snapshot:
                print("no kinectd service or worker is publishing status")
            for key, value in snapshot.items():
                print(_status_line(key, value))
            if not args.watch:
                return 0 if snapshot else 1
            print(flush=True)
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()


def _status_line(key: str, value: dict[str, Any]) -> str:
    parts = key.split("/")
    if parts[2] == "status":
        fps, dropped = value.get("fps", {}), value.get("frames_dropped", {})
        tilt = value.get("tilt") or {}
        angle = tilt.get("angle_deg")
        return (f"kinect {parts[1]} ({value.get('model')}): {value.get('state')}, depth {fps.get('depth', 0):.1f} fps, "
                f"ir {fps.get('ir', 0):.1f} fps, dropped {dropped.get('depth', 0)}/{dropped.get('ir', 0)}, "
                f"codec {value.get('codec', {}).get('depth')}, workers {value.get('workers')}, "
                f"tilt {'-' if angle is None else f'{angle:+.1f}'}, up {value.get('uptime_s', 0):.0f} s"
                + "".join(f"\n  {name} refused: {why}" for name, why in (value.get("errors") or {}).items()))
    return (f"  worker {parts[3]}/{parts[4]} on {parts[1]}: {value.get('frames')} frames, "
            f"mean {value.get('mean_ms')} ms, p99 {value.get('p99_ms')} ms, decode errors {value.get('decode_errors')}")


# --- record ----------------------------------------------------------------------------------------
def cmd_record(args: argparse.Namespace) -> int:
    from .record import Recorder
    from .worker import find_service

    session = open_client(ZenohOptions.from_args(args), wait=None, what="kinectd record")
    try:
        keys = Keys(find_service(session, args.serial, args.wait))
        recorder = Recorder(session, keys, args.file)
        stop = threading.Event()
        _stop_on_signals(stop)
        start = time.monotonic()
        try:
            while not stop.wait(1.0):
                elapsed = time.monotonic() - start
                print(f"\rrecording {keys.prefix}: {elapsed:6.1f} s, {recorder.messages} messages, "
                      f"{recorder.bytes / 1e6:7.1f} MB", end="", file=sys.stderr, flush=True)
                if args.duration is not None and elapsed >= args.duration:
                    break
        finally:
            recorder.stop()
            print(f"\nwrote {recorder.messages} messages ({recorder.bytes / 1e6:.1f} MB) to {args.file}", file=sys.stderr)
    finally:
        session.close()
    return 0


# --- tilt / led through a service --------------------------------------------------------------------
def control_via_service(args: argparse.Namespace, verb: str, request: dict[str, Any]) -> dict[str, Any] | None:
    """Send a control request to the service if one answers within a moment; None if none does."""
    from .client import RemoteKinect

    try:
        kinect = RemoteKinect(getattr(args, "serial", None), connect=args.connect or (), zenoh_config=args.zenoh_config,
                              wait=args.service_wait)
    except (ConnectionError, LookupError):
        return None
    with kinect:
        return kinect._control(verb, request)


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run

    return run(args.emulate, args.duration, args.workers, args.worker_kind,
               view_port=None if args.no_view else args.view_port, ir=args.ir, view_bind=args.view_bind)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole pipeline on this machine: serve, workers, tracker, live status")
    p.add_argument("--emulate", default="chase", metavar="SCENE", help="the emulator's scene (default chase)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="how many workers (default 2)")
    p.add_argument("--worker-kind", default="clusters", choices=["clusters", "sleep"],
                   help="clusters (with the tracker) or sleep (the distribution alone)")
    p.add_argument("--ir", action="store_true", help="stream IR too (for the viewer's IR switch)")
    p.add_argument("--view-port", type=int, default=8080, metavar="P", help="the viewer's port (default 8080; 0: any)")
    p.add_argument("--view-bind", default="127.0.0.1", metavar="ADDR",
                   help="the viewer's address (default 127.0.0.1; 0.0.0.0 to open it from a phone)")
    p.add_argument("--no-view", action="store_true", help="do not start the browser viewer")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("serve", help="serve a Kinect on Zenoh: frames, work for workers, status, control")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--device", metavar="URL", help="usb:// (default: the first Kinect), usb://SERIAL or emu://...")
    group.add_argument("--emulate", metavar="SCENE", help="short for --device emu://SCENE")
    group.add_argument("--from-recording", metavar="FILE", type=Path, help="republish a recording (FILE.mcap)")
    p.add_argument("--ir", action="store_true", help="stream IR too")
    p.add_argument("--depth-mode", default="11bit", choices=["11bit", "mm"], help="depth units on the wire")
    p.add_argument("--depth-codec", metavar="C", help="depth codec (default: the fastest lossless)")
    p.add_argument("--ir-codec", metavar="C", help="IR codec")
    p.add_argument("--status-every", type=float, default=5.0, metavar="S", help="print a status line every S s")
    p.add_argument("--quiet", action="store_true", help="warnings only")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("worker", help="a remote worker: take frames from the service, publish results")
    p.add_argument("kind", choices=["sleep", "clusters"])
    p.add_argument("--serial", metavar="S", help="the service's device serial (default: the only one)")
    p.add_argument("--group", metavar="G", help="worker group (default: the kind)")
    p.add_argument("--id", metavar="I", help="worker id (default: hostname-pid)")
    p.add_argument("--cost-ms", type=float, default=20.0, metavar="N", help="sleep worker: cost per frame")
    p.add_argument("--cpu", action="store_true", help="sleep worker: spin the CPU instead of sleeping")
    p.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser("tracker", help="track the clusters of a worker group: publish tracks and the target")
    p.add_argument("--serial", metavar="S", help="the service's device serial (default: the only one)")
    p.add_argument("--input", default="clusters", metavar="GROUP", help="the worker group to track (default clusters)")
    p.add_argument("--reorder-ms", type=float, default=150.0, metavar="MS",
                   help="longest wait for a missing frame's result before moving on (default 150)")
    p.add_argument("--track", action="append", metavar="NAME=VALUE", help="a tracking parameter (repeatable)")
    p.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_tracker)

    p = sub.add_parser("eval", help="score detection and tracking: emulated scenes against their ground truth, real frames")
    from .eval import add_arguments as add_eval_arguments

    add_eval_arguments(p)

    p = sub.add_parser("status", help="the live status of every service and worker")
    p.add_argument("--watch", action="store_true", help="keep printing")
    p.add_argument("--wait", type=float, default=5.0, metavar="S", help="seconds to wait for a service to answer")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("record", help="record everything a service publishes to MCAP")
    p.add_argument("file", type=Path, metavar="FILE.mcap")
    p.add_argument("--duration", type=float, metavar="S")
    p.add_argument("--serial", metavar="S")
    p.add_argument("--wait", type=float, default=None, metavar="S", help="give up if no service appears in S s")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_record)
