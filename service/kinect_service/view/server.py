"""``kinectd view``: one static page and one WebSocket showing what the robot sees.

The viewer is a Zenoh client of the service. It keeps the newest depth and IR frame, the clusters and
tracks of recent frames, the target, and every status; an asyncio task turns the newest frame of the
stream a browser watches into a JPEG (depth colour-mapped near = warm, holes black; IR scaled grey)
and sends it with its JSON overlay in one binary message::

    [u32 little-endian length of the JSON][JSON overlay][JPEG]

Every browser has a latest-frame slot: a slow one gets fewer frames, never a growing queue. From the
page come ``{"type": "stream"}``, ``{"type": "select", "pixel": [u, v], "seq": N, "overlay_seq": M}``
(resolved against the clusters and tracks drawn on frame N, those of frame M: the smallest cluster
whose mask covers the pixel → its track, background → clear) forwarded to
``kinect/<dev>/tracker/select``, and ``{"type":
"control"}`` forwarded to ``kinect/<dev>/control/<verb>``, whose answer — or the service's error
text — goes back to that page.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import struct
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zenoh
from aiohttp import WSMsgType, web

import depth_codecs
from kinect_driver.depth import Calibration

from ..keys import Keys
from ..perception.clusters import MASK_SIZE
from ..perception.payload import decode_mask32
from ..worker import find_service
from ..zenoh_setup import ZenohOptions, open_client

__all__ = ["Viewer"]

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent / "static"
DEPTH_RANGE_MM = (500.0, 5000.0)
JPEG_QUALITY = 80
RECENT = 120  # frames of clusters/tracks kept for resolving clicks against what the user saw
CONTROL_VERBS = ("tilt", "led", "mode", "codec")
BACKGROUND_SHARE = 0.4  # a cluster whose box covers more of the image than this is background to a click


class _Sources:
    """What the viewer knows, filled from zenoh's callback threads (each update: latest wins)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.frames: dict[str, tuple[bytes, int]] = {}  # stream -> (encoded frame, arrival count)
        self.clusters: OrderedDict[int, list[dict]] = OrderedDict()
        self.tracks: OrderedDict[int, list[dict]] = OrderedDict()
        self.cluster_tracks: OrderedDict[int, list[int]] = OrderedDict()  # seq -> each cluster's track id
        self.target: dict[str, Any] | None = None
        self.status: dict[str, Any] | None = None
        self.workers: dict[str, dict[str, Any]] = {}
        self.latency: dict[str, list[float]] = {}  # worker -> recent capture→worker ms
        self.arrivals = 0

    def overlay_at(self, seq: int | None) -> tuple[list[dict], list[dict] | None, int | None]:
        """The clusters and tracks drawn on frame ``seq`` (and a click on it resolved against): those of
        the newest frame at or before it that has tracks, else the newest clusters alone; and that
        frame's seq (None when there are no tracks). Hold ``lock``."""
        table = self.tracks
        candidates = [s for s in table if seq is None or s <= seq]
        if candidates:
            at = max(candidates)
            clusters = self.clusters.get(at)
            if clusters is not None:
                return clusters, table[at], at
        return _at_or_before(self.clusters, seq) or [], None, None

    def remember(self, table: OrderedDict[int, Any], seq: int, items: list[Any]) -> None:
        table[seq] = items
        while len(table) > RECENT:
            table.popitem(last=False)


class Viewer:
    def __init__(self, serial: str | None = None, zenoh_options: ZenohOptions | None = None,
                 bind: str = "127.0.0.1", port: int = 8080, wait: float | None = None) -> None:
        self.bind, self.port = bind, port
        self._zenoh_options = zenoh_options or ZenohOptions()
        self._serial_wanted, self._wait = serial, wait
        self.sources = _Sources()
        self.session: zenoh.Session | None = None
        self.keys: Keys | None = None
        self._calibration: Calibration | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._new_frame: asyncio.Event | None = None
        self._clients: set[_Client] = set()
        self.selections: list[dict[str, Any]] = []  # what clicks were turned into (for tests and /api/state)
        self.sent_frames = 0
        self.encode_ms: list[float] = []
        self._runner: web.AppRunner | None = None
        self._subs: list[Any] = []
        self._stopping = threading.Event()
        self._luts: dict[str, np.ndarray] = {}

    # --- zenoh side --------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the client session and find the service, giving up after ``wait`` s or on ``stop()``."""
        self.session = open_client(self._zenoh_options, wait=self._wait, what="kinectd view", cancel=self._stopping)
        self.keys = Keys(find_service(self.session, self._serial_wanted, self._wait, cancel=self._stopping))
        k, s = self.keys, self.session
        self._subs = [
            s.declare_subscriber(k.depth, lambda x: self._on_frame("depth", x)),
            s.declare_subscriber(k.ir, lambda x: self._on_frame("ir", x)),
            s.declare_subscriber(k.results("clusters"), self._on_clusters),
            s.declare_subscriber(k.tracks, self._on_tracks),
            s.declare_subscriber(k.target, self._on_target),
            s.declare_subscriber(k.status, self._on_status),
            s.declare_subscriber(f"{k.prefix}/workers/*/*/status", self._on_worker_status),
        ]

    def _notify(self) -> None:
        if self._loop is not None and self._new_frame is not None:
            self._loop.call_soon_threadsafe(self._new_frame.set)

    def _on_frame(self, stream: str, sample: zenoh.Sample) -> None:
        with self.sources.lock:
            self.sources.arrivals += 1
            self.sources.frames[stream] = (sample.payload.to_bytes(), self.sources.arrivals)
        self._notify()

    def _on_clusters(self, sample: zenoh.Sample) -> None:
        r = json.loads(sample.payload.to_bytes())
        with self.sources.lock:
            self.sources.remember(self.sources.clusters, int(r.get("seq", -1)), r.get("clusters", []))
            if r.get("received_ns") and r.get("host_time_ns"):
                lat = self.sources.latency.setdefault(r.get("worker", "?"), [])
                lat.append((r["received_ns"] - r["host_time_ns"]) / 1e6)
                del lat[:-100]

    def _on_tracks(self, sample: zenoh.Sample) -> None:
        r = json.loads(sample.payload.to_bytes())
        with self.sources.lock:
            self.sources.remember(self.sources.tracks, int(r.get("seq", -1)), r.get("tracks", []))
            if isinstance(r.get("cluster_tracks"), list):
                self.sources.remember(self.sources.cluster_tracks, int(r.get("seq", -1)), r["cluster_tracks"])

    def _on_target(self, sample: zenoh.Sample) -> None:
        with self.sources.lock:
            self.sources.target = json.loads(sample.payload.to_bytes())

    def _on_status(self, sample: zenoh.Sample) -> None:
        with self.sources.lock:
            self.sources.status = json.loads(sample.payload.to_bytes())

    def _on_worker_status(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        with self.sources.lock:
            self.sources.workers[f"{parts[3]}/{parts[4]}"] = json.loads(sample.payload.to_bytes())

    def _query(self, key: str, request: dict[str, Any] | None, timeout: float = 3.0) -> tuple[bool, dict[str, Any]]:
        payload = json.dumps(request).encode() if request is not None else None
        for reply in self.session.get(key, payload=payload, timeout=timeout, priority=zenoh.Priority.INTERACTIVE_HIGH):
            if reply.ok is not None:
                return True, json.loads(reply.ok.payload.to_bytes())
            return False, json.loads(reply.err.payload.to_bytes())
        return False, {"v": 1, "error": f"no answer from {key} (is it running?)", "field": None}

    def calibration(self) -> Calibration:
        if self._calibration is None:
            ok, reply = self._query(self.keys.calibration, None)
            data = {k: v for k, v in reply.items() if k != "v"} if ok else {}
            self._calibration = Calibration.from_dict(data) if data else Calibration()
        return self._calibration

    # --- frames → JPEG + overlay -------------------------------------------------------------------
    def arrival(self, stream: str) -> int:
        with self.sources.lock:
            entry = self.sources.frames.get(stream)
        return entry[1] if entry else 0

    def render(self, stream: str) -> bytes | None:
        with self.sources.lock:
            entry = self.sources.frames.get(stream)
        if entry is None:
            return None
        started = time.perf_counter()
        try:
            frame = depth_codecs.decode(entry[0])
        except depth_codecs.DecodeError as err:
            log.warning("undecodable %s frame: %s", stream, err)
            return None
        image = self._image(frame)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            log.warning("JPEG encoding failed for a %s frame %s", stream, image.shape)
            return None
        overlay = self._overlay(stream, frame)
        overlay["render_ms"] = round((time.perf_counter() - started) * 1000, 2)
        self.encode_ms.append(overlay["render_ms"])
        del self.encode_ms[:-300]
        head = json.dumps(overlay, separators=(",", ":")).encode()
        return struct.pack("<I", len(head)) + head + jpeg.tobytes()

    def _image(self, frame: depth_codecs.Decoded) -> np.ndarray:
        a = frame.array
        if frame.units == "ir10":
            top = max(float(np.percentile(a[::4, ::4], 99.5)), 1.0)
            return cv2.convertScaleAbs(a, alpha=255.0 / top)
        if frame.units == "disparity":
            lut = self._colour_lut("disparity")
            index = np.minimum(a, 2047)
        else:
            lut = self._colour_lut("mm")
            index = a if frame.units == "mm" else np.nan_to_num(a * 1000.0, nan=0.0).clip(0, 65535).astype(np.uint16)
        packed = np.take(lut, index)  # one gather: depth → BGR0 packed in a uint32 (3x faster than colormap)
        return cv2.cvtColor(packed.view(np.uint8).reshape(*a.shape, 4), cv2.COLOR_BGRA2BGR)

    def _colour_lut(self, units: str) -> np.ndarray:
        """Depth value → colour (near = warm, holes black), as BGR packed in uint32, made once per unit."""
        if units not in self._luts:
            mm = (self.calibration().raw_to_mm_table[:2048] if units == "disparity"
                  else np.arange(65536)).astype(np.float32)
            lo, hi = DEPTH_RANGE_MM
            scaled = np.clip((hi - mm) * 255.0 / (hi - lo), 0, 255).astype(np.uint8)
            bgr = cv2.applyColorMap(scaled.reshape(-1, 1), cv2.COLORMAP_TURBO).reshape(-1, 3).astype(np.uint32)
            packed = bgr[:, 0] | (bgr[:, 1] << 8) | (bgr[:, 2] << 16)
            packed[mm == 0] = 0
            self._luts[units] = packed
        return self._luts[units]

    def _overlay(self, stream: str, frame: depth_codecs.Decoded) -> dict[str, Any]:
        src = self.sources
        with src.lock:
            clusters, tracks, overlay_seq = src.overlay_at(frame.seq)
            workers = dict(src.workers)
            latency = {w: _median(v) for w, v in src.latency.items() if v}
            status, target = src.status, src.target
        return {
            "seq": frame.seq, "overlay_seq": overlay_seq, "timestamp": frame.timestamp, "stream": stream,
            "units": frame.units,
            "w": int(frame.array.shape[1]), "h": int(frame.array.shape[0]),
            "t_capture_ms": (frame.host_time_ns or 0) / 1e6, "t_send_ms": time.time() * 1000,
            "clusters": [{"bbox": c.get("bbox"), "area": c.get("area"), "centroid_px": c.get("centroid_px"),
                          "mask32": c.get("mask32")} for c in clusters or []],
            "tracks": [{"id": t.get("id"), "bbox": t.get("bbox")} for t in tracks or []],
            "target": target, "status": status, "workers": workers, "latency_ms": latency,
        }

    # --- clicks and controls -----------------------------------------------------------------------
    def resolve_click(self, u: float, v: float, seq: int | None, overlay_seq: int | None = None) -> dict[str, Any]:
        """The selection a click means, judged against the frame the user saw.

        Of the clusters of that frame whose 32×32 mask covers the pixel (their box when the mask is
        missing), the smallest wins; clusters whose box covers more than ``BACKGROUND_SHARE`` of
        the image (walls, the floor) count as background. A hit whose track is known for that frame
        selects the track, one without selects by pixel; background clears the target.
        """
        with self.sources.lock:
            # exactly the overlay that was drawn when the page says which it was; else judged by seq
            if overlay_seq is not None and overlay_seq in self.sources.tracks and overlay_seq in self.sources.clusters:
                clusters, tracks, at = self.sources.clusters[overlay_seq], self.sources.tracks[overlay_seq], overlay_seq
            else:
                clusters, tracks, at = self.sources.overlay_at(seq)
            per_cluster = self.sources.cluster_tracks.get(at) if at is not None else None
        image_area = 640 * 480
        best, best_area = None, math.inf
        for i, cluster in enumerate(clusters):
            bbox = cluster.get("bbox")
            if not _inside(bbox, u, v):
                continue
            area = (bbox[2] - bbox[0]) * (bbox[3] - bbox[1])
            if area > BACKGROUND_SHARE * image_area or not _on_mask(cluster, u, v):
                continue
            if area < best_area:
                best, best_area = i, area
        if best is None:
            return {"none": True}
        if per_cluster is not None and len(per_cluster) == len(clusters):  # the track of each cluster
            return {"track": per_cluster[best]}
        if tracks is not None and len(tracks) == len(clusters):  # older trackers: tracks[i] is clusters[i]'s
            return {"track": tracks[best]["id"]}
        return {"pixel": [int(u), int(v)]}

    def select(self, u: float, v: float, seq: int | None, overlay_seq: int | None = None) -> dict[str, Any]:
        request = self.resolve_click(u, v, seq, overlay_seq)
        ok, reply = self._query(self.keys.tracker_select, request)
        record = {"pixel": [u, v], "seq": seq, "request": request, "ok": ok, "reply": reply}
        self.selections.append(record)
        return record

    def control(self, verb: str, request: dict[str, Any]) -> dict[str, Any]:
        if verb not in CONTROL_VERBS:
            return {"ok": False, "reply": {"v": 1, "error": f"unknown control {verb!r}", "field": None}}
        ok, reply = self._query(self.keys.control(verb), request)
        return {"ok": ok, "reply": reply}

    # --- web side ----------------------------------------------------------------------------------
    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/state", self._state)
        app.router.add_static("/static", STATIC)
        return app

    async def _index(self, request: web.Request) -> web.Response:
        return web.FileResponse(STATIC / "index.html")

    async def _state(self, request: web.Request) -> web.Response:
        with self.sources.lock:
            state = {"serial": self.keys.serial if self.keys else None, "clients": len(self._clients),
                     "sent_frames": self.sent_frames, "selections": self.selections[-20:],
                     "target": self.sources.target, "status": self.sources.status,
                     "render_ms_median": _median(self.encode_ms)}
        return web.json_response(state)

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        client = _Client(ws)
        self._clients.add(client)
        pump = asyncio.create_task(client.pump())
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                try:
                    message = json.loads(msg.data)
                except ValueError:
                    continue
                try:
                    await self._handle(client, message)
                except Exception as err:  # one bad message must not end the page's connection
                    log.exception("viewer: message %r failed", message)
                    await client.send_json({"type": "notice", "text": f"the viewer failed on that: {err}"})
        finally:
            self._clients.discard(client)
            pump.cancel()
        return ws

    async def _handle(self, client: _Client, message: dict[str, Any]) -> None:
        kind = message.get("type")
        loop = asyncio.get_running_loop()
        if kind == "stream" and message.get("stream") in ("depth", "ir"):
            client.stream = message["stream"]
            self._new_frame.set()
            if self.arrival(client.stream) == 0:
                hint = " (serve --ir; kinectd demo --ir)" if client.stream == "ir" else ""
                await client.send_json({"type": "notice", "text": f"no {client.stream} frames from the service yet{hint}"})
        elif kind == "select":
            u, v = message.get("pixel", [None, None])
            if isinstance(u, int | float) and isinstance(v, int | float):
                overlay = message.get("overlay_seq")
                record = await loop.run_in_executor(None, self.select, float(u), float(v), message.get("seq"),
                                                    overlay if isinstance(overlay, int) else None)
                await client.send_json({"type": "selected", **record})
        elif kind == "control":
            verb, request = message.get("verb"), message.get("request") or {}
            result = await loop.run_in_executor(None, self.control, str(verb), request)
            await client.send_json({"type": "control_reply", "verb": verb, **result})

    async def _produce(self) -> None:
        """Render each watched stream's newest frame once, and offer it to its watchers."""
        loop = asyncio.get_running_loop()
        rendered = {"depth": 0, "ir": 0}
        while True:
            await self._new_frame.wait()
            self._new_frame.clear()
            for stream in {c.stream for c in self._clients}:
                arrival = self.arrival(stream)
                if arrival == rendered[stream]:
                    continue
                rendered[stream] = arrival
                message = await loop.run_in_executor(None, self.render, stream)
                if message is None:
                    continue
                for client in list(self._clients):
                    if client.stream == stream:
                        client.offer(message)
                        self.sent_frames += 1

    async def start(self) -> str:
        """Serve; returns the URL."""
        self._loop = asyncio.get_running_loop()
        self._new_frame = asyncio.Event()
        await self._loop.run_in_executor(None, self.connect)
        self._producer = asyncio.create_task(self._produce())
        self._runner = web.AppRunner(self.app())
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.bind, self.port)
        await site.start()
        port = site._server.sockets[0].getsockname()[1]
        self.port = port
        return f"http://{self.bind}:{port}/"

    async def stop(self) -> None:
        self._stopping.set()
        if getattr(self, "_producer", None) is not None:
            self._producer.cancel()
        for client in list(self._clients):
            await client.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
        for sub in self._subs:
            sub.undeclare()
        if self.session is not None:
            self.session.close()


class _Client:
    """One browser: the newest message waits for it; an older one it did not take yet is dropped."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.stream = "depth"
        self._slot: bytes | None = None
        self._ready = asyncio.Event()
        self.dropped = 0

    def offer(self, message: bytes) -> None:
        if self._slot is not None:
            self.dropped += 1
        self._slot = message
        self._ready.set()

    async def pump(self) -> None:
        while not self.ws.closed:
            await self._ready.wait()
            self._ready.clear()
            message, self._slot = self._slot, None
            if message is not None:
                await self.ws.send_bytes(message)

    async def send_json(self, value: dict[str, Any]) -> None:
        if not self.ws.closed:
            await self.ws.send_str(json.dumps(value))


def _inside(bbox: Any, u: float, v: float) -> bool:
    return bool(bbox) and bbox[0] <= u < bbox[2] and bbox[1] <= v < bbox[3]


def _on_mask(cluster: dict[str, Any], u: float, v: float) -> bool:
    """Whether pixel (u, v), inside the cluster's box, falls on a set cell of its mask32 (True
    when the cluster carries no readable mask)."""
    try:
        mask = decode_mask32(cluster["mask32"])
    except (KeyError, TypeError, ValueError):
        return True
    x0, y0, x1, y1 = cluster["bbox"]
    if not _inside(cluster["bbox"], u, v):
        return False
    col = min(int((u - x0) * MASK_SIZE / max(x1 - x0, 1)), MASK_SIZE - 1)
    row = min(int((v - y0) * MASK_SIZE / max(y1 - y0, 1)), MASK_SIZE - 1)
    return bool(mask[row, col])


def _at_or_before(table: OrderedDict[int, list[dict]], seq: int | None) -> list[dict] | None:
    if not table:
        return None
    if seq is None:
        return table[next(reversed(table))]
    candidates = [s for s in table if s <= seq]
    return table[max(candidates)] if candidates else table[next(iter(table))]


def _median(values: list[float]) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return round(ordered[len(ordered) // 2], 2)
