"""The ``kinectd`` command line."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import kinect_driver as kd

from . import bench
from .cli_service import add_parsers as add_service_parsers
from .cli_service import control_via_service
from .messages import ControlError
from .udev import rules_text
from .view.cli import add_parser as add_view_parser
from .zenoh_setup import add_zenoh_arguments

__all__ = ["entry", "main"]


def _device_url(args: argparse.Namespace) -> str | None:
    if getattr(args, "emulate", None):
        return f"emu://{args.emulate}"
    return getattr(args, "device", None)


def _add_device_options(p: argparse.ArgumentParser) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument("--device", metavar="URL", help="usb:// (first Kinect, the default), usb://SERIAL or emu://SCENE?...")
    group.add_argument("--emulate", metavar="SCENE", help="short for --device emu://SCENE (real-time emulator)")


def _add_service_options(p: argparse.ArgumentParser) -> None:
    """tilt/led go through a running service when one answers, else straight to USB."""
    p.add_argument("--serial", metavar="S", help="the service to use (default: the only one)")
    p.add_argument("--service-wait", type=float, default=1.5, metavar="S",
                   help="seconds to look for a service before using USB directly (default 1.5)")
    add_zenoh_arguments(p)


def cmd_devices(args: argparse.Namespace) -> int:
    backend = None
    if _device_url(args):
        from kinect_driver.emulator import Emulator

        backend = Emulator.from_url(_device_url(args))
    try:
        devices = kd.list_devices(backend)
    finally:
        if backend is not None:
            backend.close()
    if args.json:
        print(json.dumps([d.__dict__ for d in devices]))
        return 0
    if not devices:
        print("no Kinect v1 found (is it plugged in and powered by its own adapter?)")
        return 1
    for d in devices:
        where = f"bus {d.bus} address {d.address}"
        if d.problem:
            print(f"Kinect {d.model}  {where}  (cannot open: {d.problem})")
        else:
            print(f"Kinect {d.model}  serial {d.serial}  {where}")
    return 0


def cmd_tilt(args: argparse.Namespace) -> int:
    if not _device_url(args):
        reply = control_via_service(args, "tilt", {"degrees": args.degrees})
        if reply is not None:
            print(f"tilt {reply['degrees']:+.1f} deg requested through the service")
            return 0
    with kd.open(_device_url(args)) as dev:
        dev.set_tilt(args.degrees)
        if args.wait:
            deadline = time.monotonic() + args.wait
            state = dev.get_tilt_state()
            while state.status == "moving" and time.monotonic() < deadline:
                time.sleep(0.1)
                state = dev.get_tilt_state()
            print(f"tilt {state.angle_deg:+.1f} deg ({state.status})")
    return 0


def cmd_led(args: argparse.Namespace) -> int:
    if not _device_url(args):
        reply = control_via_service(args, "led", {"color": args.color})
        if reply is not None:
            print(f"led {reply['color']} set through the service")
            return 0
    with kd.open(_device_url(args)) as dev:
        dev.set_led(args.color)
    return 0


class _Reader(threading.Thread):
    """Reads one stream as fast as frames come, so the counters reflect the device, not the printer."""

    def __init__(self, stream: kd.FrameStream) -> None:
        super().__init__(name=f"read-{stream.stream}", daemon=True)
        self.stream = stream
        self.error: BaseException | None = None
        self.last: kd.Frame | None = None

    def run(self) -> None:
        try:
            for frame in self.stream.frames(timeout=5.0):
                self.last = frame
        except BaseException as err:
            self.error = err


def _line(elapsed: float, stats: list[kd.StreamStats], tilt: str) -> str:
    parts = [f"{elapsed:6.1f} s"]
    for s in stats:
        parts.append(
            f"{s.stream} {s.fps:4.1f} fps, {s.frames_delivered} frames, dropped {s.frames_dropped}, "
            f"lost {s.packets_lost} pkts"
        )
    if tilt:
        parts.append(tilt)
    return " | ".join(parts)


def _save_snapshots(folder: Path, frames: dict[str, kd.Frame]) -> None:
    """The latest frames as PNG: depth colour-mapped near (warm) to far (cool), holes black; IR scaled."""
    import cv2
    import numpy as np

    folder.mkdir(parents=True, exist_ok=True)
    for name, frame in frames.items():
        data = frame.data
        if frame.stream == "depth":
            valid = (data > 0) & (data < (1023 if frame.mode == "10bit" else 2047)) if frame.mode != "mm" else data > 0
            if valid.any():
                lo, hi = np.percentile(data[valid], (1, 99))
                scaled = np.clip((data.astype(np.float32) - lo) / max(hi - lo, 1.0) * 255, 0, 255).astype(np.uint8)
            else:
                scaled = np.zeros(data.shape, np.uint8)
            image = cv2.applyColorMap(255 - scaled, cv2.COLORMAP_TURBO)
            image[~valid] = 0
        else:
            top = max(float(np.percentile(data, 99.5)), 1.0)
            image = np.clip(data.astype(np.float32) * (255.0 / top), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"{name}.png"), image)


def cmd_stream(args: argparse.Namespace) -> int:
    url = _device_url(args) or "usb://"
    with kd.open(url) as dev:
        print(f"streaming from Kinect {dev.model} serial {dev.serial} ({url}); Ctrl-C to stop", flush=True)
        streams = [dev.start_depth(args.mode)]
        if not args.no_ir:
            streams.append(dev.start_ir())
        readers = [_Reader(s) for s in streams]
        for r in readers:
            r.start()
        start = time.monotonic()
        try:
            tick = 1
            while args.duration is None or tick <= args.duration:
                time.sleep(max(0.0, start + tick - time.monotonic()))
                tick += 1
                errors = [r.error for r in readers if r.error is not None]
                if errors:
                    raise errors[0]
                try:
                    t = dev.get_tilt_state()
                    tilt = f"tilt {t.angle_deg:+.1f} deg {t.status}"
                except kd.MotorUnavailableError:
                    tilt = ""
                print(_line(time.monotonic() - start, [s.stats for s in streams], tilt), flush=True)
                if args.snapshot:
                    _save_snapshots(args.snapshot, {r.stream.stream: r.last for r in readers if r.last})
            if args.duration is not None:
                time.sleep(max(0.0, start + args.duration - time.monotonic()))
        except KeyboardInterrupt:
            pass
        finally:
            for s in streams:
                s.stop()
        for r in readers:
            r.join(2.0)
        final = [s.stats for s in streams]
        summary = ", ".join(f"{s.stream}: {s.frames_delivered} frames, {s.frames_dropped} dropped" for s in final)
        print(f"stopped after {time.monotonic() - start:.1f} s; {summary}")
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    """``kinectd emulate``: an emulated Kinect in this process, for drivers in others (emu+unix://)."""
    import signal

    from kinect_driver.emulator import Emulator
    from kinect_driver.emulator.server import EmulatorServer

    url = args.scene if args.scene.startswith("emu://") else f"emu://{args.scene}"
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with Emulator.from_url(url) as emu, EmulatorServer(emu, args.socket) as server:
        print(f"emulating Kinect {emu.model} serial {emu.serial} ({url}) at {server.url}; Ctrl-C stops", flush=True)
        start, last = time.monotonic(), {s: emu.stats(s) for s in ("depth", "ir")}
        while not stop.wait(args.status_every):
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            now = {s: emu.stats(s) for s in ("depth", "ir")}
            rates = ", ".join(f"{s} {(now[s]['frames_sent'] - last[s]['frames_sent']) / args.status_every:.1f} fps"
                              f" ({now[s]['packets_lost_no_transfer']} packets lost)" for s in now)
            print(f"{'client connected' if server.connected else 'waiting for a client'}: {rates}", flush=True)
            last = now
    return 0


def cmd_laser_scan(args: argparse.Namespace) -> int:
    """``kinectd laser scan``: stream a Hokuyo (or its emulator) and print one summary line a second."""
    import laser_driver

    try:
        return _laser_scan(args)
    except laser_driver.LaserError as err:
        print(f"kinectd: error: {err}", file=sys.stderr)
        return 1


def _laser_scan(args: argparse.Namespace) -> int:
    import laser_driver
    import numpy as np

    port = f"emu://{args.emulate}" if args.emulate else args.port
    with laser_driver.open(port) as laser:
        v, p = laser.version, laser.params
        print(f"laser {p.model} serial {v.serial} on {laser.port}: {p.amax - p.amin + 1} steps, "
              f"{p.dmin_mm}-{p.dmax_mm} mm, {p.scan_rpm} rpm; Ctrl-C to stop", flush=True)
        start = last_print = time.monotonic()
        count, last = 0, None
        try:
            with laser.scans() as stream:
                while args.duration is None or time.monotonic() - start < args.duration:
                    last = stream.read()
                    count += 1
                    now = time.monotonic()
                    if now - last_print >= 1.0:
                        s = laser.stats
                        valid = last.valid
                        near = (f"nearest {np.nanmin(last.ranges_m):.2f} m at "
                                f"{np.degrees(last.angles_rad[np.nanargmin(last.ranges_m)]):+.0f} deg"
                                if valid.any() else "no valid range")
                        print(f"{now - start:6.1f} s  {count / (now - last_print):5.1f} scans/s  {len(last)} points, "
                              f"{100 * valid.mean():.0f}% valid, {near}; dropped {s.scans_dropped} "
                              f"({s.checksum_errors} bad-checksum lines, {s.malformed} malformed), "
                              f"missed {s.scans_missed}", flush=True)
                        count, last_print = 0, now
        except KeyboardInterrupt:
            pass
        s = laser.stats
        print(f"stopped after {time.monotonic() - start:.1f} s; {s.scans} scans delivered, {s.scans_dropped} dropped, "
              f"{s.scans_missed} missed")
    return 0


def cmd_udev_rules(args: argparse.Namespace) -> int:
    sys.stdout.write(rules_text())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kinectd", description="Kinect v1 driver and streaming service")
    parser.add_argument("--version", action="version", version=f"kinectd {kd.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("devices", help="list attached Kinects")
    _add_device_options(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_devices)

    p = sub.add_parser("stream", help="stream depth and IR, printing a status line per second")
    _add_device_options(p)
    p.add_argument("--mode", default="11bit", choices=["11bit", "mm", "10bit"], help="depth mode (default 11bit)")
    p.add_argument("--no-ir", action="store_true", help="depth only")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--snapshot", type=Path, metavar="DIR", help="save the latest depth.png and ir.png every second")
    p.set_defaults(func=cmd_stream)

    p = sub.add_parser("emulate", help="run an emulated Kinect for drivers in other processes (emu+unix://SOCKET)")
    p.add_argument("scene", nargs="?", default="pattern", metavar="SCENE|URL",
                   help="a scene name or file, or an emu:// URL (default: pattern)")
    p.add_argument("--socket", required=True, metavar="PATH", help="the Unix socket to serve on (mode 0600)")
    p.add_argument("--status-every", type=float, default=1.0, metavar="S", help="seconds between status lines")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(func=cmd_emulate)

    p = sub.add_parser("tilt", help="tilt the Kinect (degrees, -27..27)")
    _add_device_options(p)
    p.add_argument("degrees", type=float)
    _add_service_options(p)
    p.add_argument("--wait", type=float, default=0.0, metavar="S", help="wait up to S seconds for the motion to end")
    p.set_defaults(func=cmd_tilt)

    p = sub.add_parser("led", help="set the LED")
    _add_device_options(p)
    p.add_argument("color", choices=kd.LED_COLORS)
    _add_service_options(p)
    p.set_defaults(func=cmd_led)

    add_service_parsers(sub)
    add_view_parser(sub)

    p = sub.add_parser("laser", help="a Hokuyo laser range finder (SCIP 2.0)")
    laser_sub = p.add_subparsers(dest="laser_command", required=True, metavar="COMMAND")
    q = laser_sub.add_parser("scan", help="stream scans, printing a summary line per second")
    group = q.add_mutually_exclusive_group()
    group.add_argument("--port", metavar="P", help="serial port or pyserial URL (default: the first Hokuyo found)")
    group.add_argument("--emulate", metavar="SCENE", help="an emulated laser in SCENE (laser_room, walk, ...; "
                       "or SCENE?seed=1&corrupt=0.01&...)")
    q.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    q.set_defaults(func=cmd_laser_scan)

    p = sub.add_parser("udev-rules", help="print udev rules that let a normal user open the devices")
    p.set_defaults(func=cmd_udev_rules)

    p = sub.add_parser("bench", help="run a benchmark; prints JSON lines of figures")
    bench_sub = p.add_subparsers(dest="bench", required=True, metavar="NAME")
    for name in bench.NAMES:
        module = bench.load(name)
        if module is None:
            continue
        q = bench_sub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        module.add_arguments(q)
        q.set_defaults(func=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (kd.KinectError, ValueError, LookupError, ConnectionError, ControlError) as err:
        print(f"kinectd: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    """The console script: ``main`` and then exit, without interpreter finalization once Zenoh ran.

    Zenoh's Rust runtime threads outlive ``session.close()``; when one of them drops a Python
    callback during finalization it must take the GIL, CPython ends that thread with
    ``pthread_exit``, Rust's unwind guard catches the forced unwind and glibc aborts the process
    ("FATAL: exception not rethrown", exit -6) after an otherwise clean shutdown. Everything is
    closed by the time ``main`` returns, so the process flushes its output and leaves at once.
    """
    code = main()
    if "zenoh" not in sys.modules:
        sys.exit(code)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()
