"""``kinectd serve``: one Kinect on Zenoh — frames, pull-based work, calibration, status, control.

Threads: the capture thread and one reader per stream (``capture.py``) hand frames to the publisher
thread, which encodes each stream once (only if anyone subscribes or waits for work) and publishes it
with congestion control DROP, off the capture path; the status thread puts ``status`` once a second;
a control thread carries out control requests one at a time (FIFO), answering each when accepted.
Zenoh's own threads only park work queries and queue control requests.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

import depth_codecs
import kinect_driver as kd

from .capture import Capture, CapturedFrame, device_opener
from .keys import CONTROL_VERBS, Keys
from .messages import (
    RequestError,
    encode_json,
    error_payload,
    parse_codec,
    parse_led,
    parse_mode,
    parse_tilt,
)
from .record import EncodedFrame, RecordingPlayer
from .work import WorkQueue, parse_work_parameters
from .zenoh_setup import ZenohOptions, open_service

__all__ = ["DEFAULT_CODECS", "Service", "ServiceOptions", "units_for"]

log = logging.getLogger(__name__)

#: per stream, the lossless codec measured best on its content (docs/codecs.md): kdz on depth, zsplit on
#: the IR speckle (kdz there: 1.5× the bytes at 3× the time)
DEFAULT_CODECS = {"depth": "kdz", "ir": "zsplit"}


def codecs_for(units: str) -> list[str]:
    return [name for name in depth_codecs.codecs() if units in depth_codecs.codec_info(name)["units"]]


def units_for(frame_mode: str, stream: str) -> str:
    if stream == "ir":
        return "ir10"
    return "mm" if frame_mode == "mm" else "disparity"


@dataclass(frozen=True)
class ServiceOptions:
    device: str | None = None  # usb://, usb://SERIAL, emu://...
    ir: bool = False
    depth_mode: str = "11bit"
    depth_codec: str | None = None
    ir_codec: str | None = None
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    recording: Path | None = None  # republish this recording instead of a device


class _Latest:
    """The newest captured frame per stream, for the publisher thread (overflow rule: latest wins)."""

    def __init__(self) -> None:
        self._frames: dict[str, CapturedFrame | EncodedFrame] = {}
        self._cond = threading.Condition()
        self.replaced = {"depth": 0, "ir": 0}

    def put(self, frame: CapturedFrame | EncodedFrame) -> None:
        with self._cond:
            if frame.stream in self._frames:
                self.replaced[frame.stream] += 1
            self._frames[frame.stream] = frame
            self._cond.notify()

    def take(self, timeout: float) -> list[CapturedFrame | EncodedFrame]:
        with self._cond:
            if not self._frames:
                self._cond.wait(timeout)
            frames, self._frames = list(self._frames.values()), {}
            return frames


class _Rate:
    """Events per second over the last second."""

    def __init__(self) -> None:
        self._times: deque[float] = deque(maxlen=1000)

    def tick(self) -> None:
        self._times.append(time.monotonic())

    def per_second(self) -> float:
        now = time.monotonic()
        while self._times and now - self._times[0] > 1.0:
            self._times.popleft()
        return float(len(self._times))


class Service:
    """The service for one Kinect. ``run()`` blocks until ``stop()`` (or SIGINT/SIGTERM in the CLI)."""

    def __init__(self, options: ServiceOptions) -> None:
        self.options = options
        self.codecs = {"depth": options.depth_codec or DEFAULT_CODECS["depth"], "ir": options.ir_codec or DEFAULT_CODECS["ir"]}
        for stream, codec in self.codecs.items():
            if codec not in depth_codecs.codecs():
                raise ValueError(f"unknown {stream} codec {codec!r}; choose one of {', '.join(depth_codecs.codecs())}")
        self._latest = _Latest()
        self._emulator = None
        self.player: RecordingPlayer | None = None
        self.capture: Capture | None = None
        self._recorded_status: bytes | None = None
        if options.recording is not None:
            self.player = RecordingPlayer(options.recording, self._latest.put, self._on_recorded_status)
        else:
            opener, self._emulator = device_opener(options.device)
            self.capture = Capture(opener, self._on_captured, depth_mode=options.depth_mode, ir=options.ir)
        self.work = WorkQueue()
        self._stop = threading.Event()
        self._session: zenoh.Session | None = None
        self._keys: Keys | None = None
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._control: queue.Queue = queue.Queue()  # FIFO: control requests in arrival order
        self._workers: set[str] = set()
        self._threads: list[threading.Thread] = []
        self._started = time.monotonic()
        self._rates = {"depth": _Rate(), "ir": _Rate()}
        self.published = {"depth": 0, "ir": 0}
        self.skipped = {"depth": 0, "ir": 0}  # not encoded: nobody listening or waiting
        self.unclaimed = 0  # depth frames no worker was waiting for
        self.encode_errors = 0

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self, wait_for_device: float | None = None) -> None:
        """Open zenoh, start capturing; the keys are declared once the device's serial is known."""
        self._session = open_service(self.options.zenoh)
        if self.player is not None:
            self._declare(Keys(self.player.serial))
            self.player.start()
            self._start_threads()
            return
        self.capture.start()
        threading.Thread(target=self._declare_when_known, name="kinect-declare", daemon=True).start()
        if wait_for_device is not None and not self.capture.wait_for_device(wait_for_device):
            log.warning("no Kinect yet; the service keeps waiting for one")

    def _expected_serial(self) -> str | None:
        """The serial the device will have, when the URL says so (usb://SERIAL, emu://)."""
        if self._emulator is not None:
            return self._emulator.serial
        return (self.options.device or "usb://")[len("usb://"):].strip("/") or None

    def _declare_when_known(self) -> None:
        """Declare the keys as soon as the serial is known: at once for usb://SERIAL and emu:// (status
        then says "starting" while the Kinect is awaited), else when the first Kinect opens."""
        serial = self._expected_serial()
        while serial is None and not self._stop.is_set():
            if self.capture.wait_for_device(0.2):
                serial = self.capture.serial
        if self._stop.is_set():
            return
        self._declare(Keys(serial))
        self._start_threads()

    def _start_threads(self) -> None:
        for target, name in ((self._publish_loop, "publish"), (self._status_loop, "status"),
                             (self._control_loop, "control")):
            thread = threading.Thread(target=target, name=f"kinect-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _declare(self, keys: Keys) -> None:
        s = self._session
        self._keys = keys
        for stream in ("depth", "ir"):
            self._publishers[stream] = s.declare_publisher(
                keys.stream(stream), congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA,
            )
        self._status_pub = s.declare_publisher(keys.status, congestion_control=zenoh.CongestionControl.BLOCK)
        self._declared += [
            s.declare_queryable(keys.work_depth, self._on_work, complete=True),
            s.declare_queryable(keys.calibration, self._on_calibration, complete=True),
            *(s.declare_queryable(keys.control(verb), self._on_control, complete=True) for verb in CONTROL_VERBS),
            s.liveliness().declare_subscriber(keys.workers_alive, self._on_worker, history=True),
        ]
        self._alive = s.liveliness().declare_token(keys.alive)
        source = f"recording {self.player.path}" if self.player else f"Kinect {self.capture.model}"
        log.info("serving %s as %s", source, keys.prefix)

    @property
    def keys(self) -> Keys | None:
        return self._keys

    def run(self) -> None:
        while not self._stop.wait(0.5):
            pass

    def stop(self) -> None:
        """Stop streams, release USB, close the session. Safe to call twice."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._control.put(None)
        (self.player or self.capture).stop()
        for thread in self._threads:
            thread.join(2.0)
        self.work.clear()
        if self._session is not None:
            for entity in self._declared:
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()
            self._session.close()
        if self._emulator is not None:
            self._emulator.close()

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self._stop.set())

    # --- frames ------------------------------------------------------------------------------------
    def _publish_loop(self) -> None:
        while not self._stop.is_set():
            self.work.purge()
            for frame in self._latest.take(0.1):
                self._publish(frame)

    def _on_captured(self, frame: CapturedFrame) -> None:
        """On the stream's reader thread: encode the frame at once when anyone will take it (a
        subscriber, or for depth a waiting worker), so that each stream encodes on its own thread —
        depth never waits behind IR — while its pixels are still in cache. The publisher thread then
        only sends it. Overload: a reader that falls behind lets the driver's queue drop its oldest
        frame (counted in ``frames_dropped``)."""
        stream = frame.stream
        publisher = self._publishers.get(stream)
        if publisher is not None and (publisher.matching_status.matching or (stream == "depth" and self.work.waiting())):
            data = self._encode(frame)
            if data is not None:
                self._latest.put(EncodedFrame(stream, data))
        else:
            self._latest.put(frame)  # nobody yet: the publisher thread counts it skipped

    def _encode(self, frame: CapturedFrame) -> bytes | None:
        """The frame in its stream's codec; None (counted and logged) when the codec refuses it."""
        stream = frame.stream
        try:
            return depth_codecs.encode(
                frame.data, self.codecs[stream], units=units_for(frame.mode, stream),
                meta={"seq": frame.seq, "timestamp": frame.timestamp, "host_time_ns": frame.host_time_ns},
            )
        except (ValueError, depth_codecs.DecodeError) as err:
            self.encode_errors += 1
            log.error("encoding the %s frame failed: %s", stream, err)
            return None

    def _publish(self, frame: CapturedFrame | EncodedFrame) -> None:
        stream = frame.stream
        self._rates[stream].tick()
        publisher = self._publishers[stream]
        subscribed = publisher.matching_status.matching
        parked = self.work.take() if stream == "depth" else None
        if not subscribed and parked is None:
            self.skipped[stream] += 1
            if stream == "depth":
                self.unclaimed += 1
            return
        # encoded on capture, or a recording's frame republished as recorded; else (a worker came
        # since the frame was captured) encoded now
        data = frame.data if isinstance(frame, EncodedFrame) else self._encode(frame)
        if data is None:
            if parked is not None:
                parked.query.drop()
            return
        if parked is not None:
            try:
                parked.query.reply(self._keys.work_depth, data)
            except zenoh.ZError as err:
                log.debug("work reply to %s failed: %s", parked.worker, err)
            finally:
                parked.query.drop()
        elif stream == "depth":
            self.unclaimed += 1
        if subscribed:
            publisher.put(data)
        self.published[stream] += 1

    # --- queries -----------------------------------------------------------------------------------
    def _on_work(self, query: zenoh.Query) -> None:
        worker, deadline_ms = parse_work_parameters(query.parameters)
        self.work.park(query, worker, deadline_ms)

    def _on_worker(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 5:  # kinect/<dev>/workers/<group>/<id>
            return
        worker = f"{parts[3]}/{parts[4]}"
        if sample.kind == zenoh.SampleKind.DELETE:
            self._workers.discard(worker)
            dropped = self.work.forget(worker)
            log.info("worker %s left (%d parked requests dropped)", worker, dropped)
        else:
            self._workers.add(worker)
            log.info("worker %s joined", worker)

    def _on_calibration(self, query: zenoh.Query) -> None:
        with query:
            calibration = (self.player or self.capture).calibration
            if calibration is None:
                query.reply_err(error_payload(RequestError("no device opened yet", None)))
            else:
                query.reply(self._keys.calibration, encode_json(calibration))

    def _on_control(self, query: zenoh.Query) -> None:
        self._control.put(query)  # carried out in order on the control thread

    def _control_loop(self) -> None:
        while True:
            query = self._control.get()
            if query is None:
                return
            with query:
                verb = str(query.key_expr).rsplit("/", 1)[-1]
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    reply = self._apply_control(verb, payload)
                except RequestError as err:
                    query.reply_err(error_payload(err))
                except kd.KinectError as err:
                    query.reply_err(error_payload(RequestError(str(err), None)))
                else:
                    query.reply(query.key_expr, encode_json({"ok": True, **reply}))

    def _apply_control(self, verb: str, payload: bytes) -> dict[str, Any]:
        if self.player is not None:
            raise RequestError("this service replays a recording: it has no device to control", None)
        if verb == "tilt":
            degrees = parse_tilt(payload)
            self.capture.call(lambda dev: dev.set_tilt(degrees))
            return {"degrees": degrees}
        if verb == "led":
            color = parse_led(payload)
            try:
                self.capture.call(lambda dev: dev.set_led(color))
            except ValueError as err:  # a colour this model cannot show
                raise RequestError(str(err), "color") from err
            return {"color": color}
        if verb == "mode":
            mode = parse_mode(payload)
            self.capture.set_mode(mode.depth, mode.ir)
            return {"depth": self.capture.depth_mode, "ir": self.capture.ir}
        if verb == "codec":
            allowed = {s: codecs_for(units_for(self.capture.depth_mode, s)) for s in ("depth", "ir")}
            self.codecs.update(parse_codec(payload, allowed))
            return dict(self.codecs)
        raise RequestError(f"unknown control verb {verb!r}", None)

    # --- status ------------------------------------------------------------------------------------
    def _on_recorded_status(self, data: bytes) -> None:
        self._recorded_status = data

    def status(self) -> dict[str, Any]:
        if self.player is not None:
            recorded = json.loads(self._recorded_status) if self._recorded_status else {}
            return {**recorded, "state": self.player.state, "workers": len(self._workers),
                    "uptime_s": round(time.monotonic() - self._started, 3)}
        stats = self.capture.stats()
        tilt = {"angle_deg": None, "status": None}
        if self.capture.device is not None:
            try:
                state = self.capture.call(lambda dev: dev.get_tilt_state())
                tilt = {"angle_deg": state.angle_deg, "status": state.status}
            except kd.KinectError:
                pass
        totals = {s: self.capture.totals(s) for s in ("depth", "ir")}
        return {
            "state": self.capture.state,
            "model": self.capture.model,
            "fps": {s: (self._rates[s].per_second() if s in stats else 0.0) for s in ("depth", "ir")},
            "frames_dropped": {s: totals[s]["frames_dropped"] for s in ("depth", "ir")},
            "packets_lost": {s: totals[s]["packets_lost"] for s in ("depth", "ir")},
            "tilt": tilt,
            "codec": dict(self.codecs),
            "workers": len(self._workers),
            "uptime_s": round(time.monotonic() - self._started, 3),
            # beyond the fixed schema: streams the USB controller has no bandwidth for, the work path's counters
            "errors": dict(self.capture.refused),
            "work": {"waiting": self.work.waiting(), "answered": self.work.answered, "unclaimed": self.unclaimed,
                     "expired": self.work.expired, "replaced": self._latest.replaced["depth"]},
        }

    def _status_loop(self) -> None:
        while not self._stop.wait(1.0 - (time.monotonic() - self._started) % 1.0):
            try:
                self._status_pub.put(encode_json(self.status()))
            except zenoh.ZError:
                return

