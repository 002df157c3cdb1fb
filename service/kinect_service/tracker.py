"""``kinectd tracker``: the one stateful stage — clusters in, tracks and the target out.

A Zenoh client of the service. It subscribes to a worker group's results (``kinect/<dev>/clusters``
by default), puts them back in frame order with a :class:`~.reorder.ReorderWindow` (several workers
finish frames out of order), feeds :class:`~.perception.tracking.Tracker` in that order, and per frame
publishes ``kinect/<dev>/tracks`` and ``kinect/<dev>/target`` with the frame's seq and timestamps. It
answers ``kinect/<dev>/tracker/select`` (``{"track": id}``, ``{"pixel": [u, v]}`` or ``{"none": true}``)
with ``{"v": 1, "ok": true, "track": id or null}``, or ``reply_err`` ``{"v": 1, "error", "field"}``.

Zenoh's callback thread only queues results; the tracker's own thread does the work. A result that
does not parse is counted and skipped.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
from dataclasses import dataclass, field
from typing import Any

import zenoh

from .keys import Keys
from .messages import RequestError, encode_json, error_payload, parse_request
from .perception import PayloadError, SelectionError, Tracker, TrackingParams, parse_clusters
from .reorder import ReorderWindow
from .worker import find_service
from .zenoh_setup import ZenohOptions, open_client

__all__ = ["TrackerOptions", "TrackerService", "parse_select", "run_tracker"]

log = logging.getLogger(__name__)

QUEUE_DEPTH = 256  # results waiting for the tracker thread (at 30 fps, 8 s)


@dataclass(frozen=True)
class TrackerOptions:
    """``input``: the worker group whose results are tracked. ``window``, ``max_wait_s``: the
    reordering bounds (results held at most, seconds a missing seq is waited for)."""

    serial: str | None = None
    input: str = "clusters"
    window: int = 8
    max_wait_s: float = 0.15
    params: TrackingParams = field(default_factory=TrackingParams)
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)


def parse_select(data: bytes | None) -> dict[str, Any]:
    """A ``tracker/select`` request: exactly one of ``track`` (int), ``pixel`` ([u, v]), ``none`` (true).

    Raises:
        RequestError: naming the field that is wrong.
    """
    request = parse_request(data, ("track", "pixel", "none"))
    if len(request) != 1:
        raise RequestError("give exactly one of track, pixel, none", next(iter(request), "track"))
    if "track" in request:
        track = request["track"]
        if isinstance(track, bool) or not isinstance(track, int):
            raise RequestError(f"track must be an integer id, got {track!r}", "track")
    elif "pixel" in request:
        pixel = request["pixel"]
        if (not isinstance(pixel, list) or len(pixel) != 2
                or any(isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c) for c in pixel)):
            raise RequestError(f"pixel must be [u, v], two numbers, got {pixel!r}", "pixel")
    elif request["none"] is not True:
        raise RequestError(f"none must be true, got {request['none']!r}", "none")
    return request


class TrackerService:
    """The tracker process's loop. ``run()`` returns when ``stop()`` is called."""

    def __init__(self, options: TrackerOptions) -> None:
        self.options = options
        self.tracker = Tracker(options.params)
        self.reorder = ReorderWindow(options.window, options.max_wait_s)
        self.frames = 0
        self.bad_results = 0
        self._lock = threading.Lock()  # the tracker: this thread's updates against selections
        self._queue: queue.Queue[bytes] = queue.Queue(maxsize=QUEUE_DEPTH)
        self.dropped = 0  # results that found the queue full
        self._stop = threading.Event()
        self._last_header: dict[str, Any] | None = None
        self.ready = threading.Event()
        self.keys: Keys | None = None

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        session = open_client(self.options.zenoh, what="tracker")
        try:
            self.keys = keys = Keys(find_service(session, self.options.serial, None))
            self._tracks = session.declare_publisher(keys.tracks, congestion_control=zenoh.CongestionControl.BLOCK)
            self._target = session.declare_publisher(keys.target, congestion_control=zenoh.CongestionControl.BLOCK)
            declared = [
                session.declare_subscriber(keys.results(self.options.input), self._on_result),
                session.declare_queryable(keys.tracker_select, self._on_select, complete=True),
            ]
            log.info("tracker on %s: %s → tracks, target", keys.serial, keys.results(self.options.input))
            self.ready.set()
            while not self._stop.is_set():
                try:
                    data = self._queue.get(timeout=0.02)
                except queue.Empty:
                    released = self.reorder.due()
                else:
                    released = self._push(data)
                for result in released:
                    self._track(result)
            for entity in declared:
                entity.undeclare()
            log.info("tracker stopping: %d frames, %d bad results, %d late, %d skipped, %d dropped",
                     self.frames, self.bad_results, self.reorder.late, self.reorder.skipped, self.dropped)
        finally:
            session.close()

    def _on_result(self, sample: zenoh.Sample) -> None:  # zenoh's callback thread: queue, nothing else
        try:
            self._queue.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            self.dropped += 1

    def _push(self, data: bytes) -> list[dict[str, Any]]:
        try:
            result = json.loads(data)
            seq = result["seq"]
            if isinstance(seq, bool) or not isinstance(seq, int) or not isinstance(result.get("timestamp"), int):
                raise ValueError("seq and timestamp must be integers")
        except (ValueError, KeyError, TypeError) as err:
            self.bad_results += 1
            log.warning("tracker: skipped a result without seq/timestamp: %s", err)
            return []
        return self.reorder.push(seq, result)

    def _track(self, result: dict[str, Any]) -> None:
        try:
            observations = parse_clusters(result)
        except PayloadError as err:
            self.bad_results += 1
            log.warning("tracker: skipped result seq %s: %s", result.get("seq"), err)
            return
        header = {"seq": result["seq"], "timestamp": result["timestamp"], "host_time_ns": result.get("host_time_ns")}
        with self._lock:
            frame = self.tracker.update(observations, result["timestamp"])
            target = self.tracker.target_json()
            self._last_header = header
        self.frames += 1
        # one entry per track (pieces of one thing share a track); cluster_tracks[i] is clusters[i]'s
        self._tracks.put(encode_json({**header, "tracks": frame.tracks, "cluster_tracks": frame.ids}))
        self._target.put(encode_json({**header, **target}))

    def _on_select(self, query: zenoh.Query) -> None:
        with query:
            try:
                request = parse_select(query.payload.to_bytes() if query.payload is not None else b"")
                with self._lock:
                    track = self.select(request)
                    target = self.tracker.target_json()
                    header = self._last_header
            except RequestError as err:
                query.reply_err(error_payload(err))
                return
            except SelectionError as err:
                query.reply_err(error_payload(RequestError(str(err), err.field)))
                return
            query.reply(query.key_expr, encode_json({"ok": True, "track": track}))
            if header is not None:  # the new target at once, on the last frame's seq
                self._target.put(encode_json({**header, **target}))

    def select(self, request: dict[str, Any]) -> int | None:
        """Apply a parsed selection (caller holds the lock); SelectionError if it names nothing."""
        if "track" in request:
            return self.tracker.select_track(request["track"])
        if "pixel" in request:
            u, v = request["pixel"]
            return self.tracker.select_pixel(u, v)
        self.tracker.select_none()
        return None


def run_tracker(options: TrackerOptions, stop: threading.Event) -> None:
    """Run the tracker until ``stop`` is set (the CLI's loop)."""
    service = TrackerService(options)
    thread = threading.Thread(target=service.run, name="tracker", daemon=True)
    thread.start()
    while not stop.wait(0.2) and thread.is_alive():
        pass
    service.stop()
    thread.join(5.0)

