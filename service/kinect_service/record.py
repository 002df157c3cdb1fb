"""Recording everything a service publishes to MCAP, and reading it back for ``serve --from-recording``.

One MCAP channel per key. Message encodings: ``kinectd/kdc1`` for encoded frames (``depth_codecs``'s
self-describing container, stored as published), ``json`` for every JSON payload (status, results,
tracks, calibration). ``log_time`` is the host time (ns) the sample arrived at the recorder;
``publish_time`` the frame's capture host time where the payload carries one. The recorder's
subscriber is a deep FIFO drained by its own thread, so nothing is dropped while the disk keeps up.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from .keys import Keys

__all__ = ["FRAME_ENCODING", "JSON_ENCODING", "RecordedMessage", "Recorder", "read_recording"]

log = logging.getLogger(__name__)

FRAME_ENCODING = "kinectd/kdc1"
JSON_ENCODING = "json"
FRAME_STREAMS = ("depth", "ir")
FIFO_DEPTH = 4096  # samples; at 30 fps depth + IR that is over a minute of frames


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    encoding: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


def _encoding_for(keys: Keys, key: str) -> str:
    return FRAME_ENCODING if key in (keys.depth, keys.ir) else JSON_ENCODING


class Recorder:
    """Writes every sample under ``kinect/<dev>/**`` to an MCAP file until stopped."""

    def __init__(self, session: zenoh.Session, keys: Keys, path: str | Path) -> None:
        self.session, self.keys, self.path = session, keys, Path(path)
        self.messages = 0
        self.bytes = 0
        self._stop = threading.Event()
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in stop()
        # frames are compressed by their codec already: chunk compression would only cost CPU
        self._writer = Writer(self._file, compression=CompressionType.NONE)
        self._writer.start(profile="", library="kinectd")
        self._channels: dict[str, int] = {}
        # zenoh's callback thread only queues; this recorder's own thread writes (a deep FIFO: nothing
        # is dropped while the disk keeps up)
        self._queue: queue.Queue[tuple[str, bytes] | None] = queue.Queue(maxsize=FIFO_DEPTH)
        self._subscriber = session.declare_subscriber(keys.everything, self._on_sample)
        self._thread = threading.Thread(target=self._drain, name="kinect-record", daemon=True)
        self._thread.start()
        self._record_calibration()

    def _channel(self, key: str) -> int:
        channel = self._channels.get(key)
        if channel is None:
            encoding = _encoding_for(self.keys, key)
            channel = self._writer.register_channel(topic=key, message_encoding=encoding, schema_id=0)
            self._channels[key] = channel
        return channel

    def _write(self, key: str, data: bytes, publish_ns: int | None = None) -> None:
        now = time.time_ns()
        self._writer.add_message(self._channel(key), log_time=now, data=data, publish_time=publish_ns or now,
                                 sequence=self.messages)
        self.messages += 1
        self.bytes += len(data)

    def _record_calibration(self) -> None:
        for reply in self.session.get(self.keys.calibration, timeout=3.0):
            if reply.ok is not None:
                self._write(self.keys.calibration, reply.ok.payload.to_bytes())

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._queue.put((str(sample.key_expr), sample.payload.to_bytes()))  # blocks only if the disk stalls

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._write(*item)

    def stop(self) -> None:
        """Flush and close the file. Safe to call twice."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._subscriber.undeclare()
        self._queue.put(None)
        self._thread.join(10.0)
        self._writer.finish()
        self._file.close()


def read_recording(path: str | Path) -> Iterator[RecordedMessage]:
    """Every message of a recording, in log-time order."""
    with open(path, "rb") as file:
        reader = make_reader(file)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            yield RecordedMessage(channel.topic, channel.message_encoding, bytes(message.data), message.log_time,
                                  message.publish_time)


def recording_serial(path: str | Path) -> str:
    """The device serial a recording was made from (its first ``kinect/<dev>/...`` key)."""
    for message in read_recording(path):
        parts = message.key.split("/")
        if len(parts) >= 3 and parts[0] == "kinect":
            return parts[1]
    raise ValueError(f"{path} holds no kinectd messages")


def recorded_calibration(path: str | Path) -> dict[str, Any] | None:
    for message in read_recording(path):
        if message.key.endswith("/calibration"):
            return json.loads(message.data)
    return None


@dataclass(frozen=True)
class EncodedFrame:
    """A frame as a recording holds it: already encoded, republished as it was."""

    stream: str
    data: bytes


class RecordingPlayer:
    """Replays a recording's sensor keys (frames, calibration, status) at the recorded pace.

    Frames go to ``on_frame`` (the service publishes them and hands depth to its workers); calibration
    and status are kept for the service to answer and republish.
    """

    def __init__(self, path: str | Path, on_frame, on_status, *, loop: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"recording {self.path} not found")
        self.serial = recording_serial(self.path)
        self.calibration = recorded_calibration(self.path)
        self.model = None
        self.state = "streaming"
        self._on_frame, self._on_status, self._loop = on_frame, on_status, loop
        self._keys = Keys(self.serial)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = {"depth": 0, "ir": 0}
        self.finished = threading.Event()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="kinect-replay", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        streams = {self._keys.depth: "depth", self._keys.ir: "ir"}
        while not self._stop.is_set():
            first_log: int | None = None
            started = time.monotonic()
            for message in read_recording(self.path):
                if self._stop.is_set():
                    return
                if first_log is None:
                    first_log = message.log_time_ns
                delay = (message.log_time_ns - first_log) / 1e9 - (time.monotonic() - started)
                if delay > 0 and self._stop.wait(delay):
                    return
                if message.key in streams:
                    stream = streams[message.key]
                    self.frames[stream] += 1
                    self._on_frame(EncodedFrame(stream, message.data))
                elif message.key == self._keys.status:
                    self._on_status(message.data)
            if not self._loop:
                self.state = "finished"
                self.finished.set()
                return
