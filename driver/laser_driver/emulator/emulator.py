"""A Hokuyo URG in software on a pty pair: the driver opens ``emu.port`` with its ordinary pyserial code.

One thread owns the pty's master side: it reads command lines, answers them through
:class:`~.sensor.SensorCore`, and writes scan messages while a stream runs, either on the sensor's
clock (``pace="realtime"``: revolution n ends at ``start + (n + 1) × period``) or as fast as the
driver reads them (``pace="unpaced"``: the pty's buffer is the only flow control). Scan n of the motor
carries the timestamp ``timer_start_ms + n × period_ms`` (24 bits) at either pace, and ``sent(n)``
recomputes exactly the values that were encoded for it.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import hashlib
import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, replace
from typing import Any
from urllib.parse import parse_qsl, unquote, urlsplit

import numpy as np

from .models import MODELS
from .sensor import Faults, ScanRequest, SensorCore, SentScan
from .world import LaserScene, load_laser_scene

__all__ = ["LaserEmulator", "LaserEmulatorStats"]

#: unpaced streams keep at most this much written ahead of the driver (the pty holds the rest)
_LOW_WATER = 16384
_HISTORY = 20_000


@dataclass(frozen=True, slots=True)
class LaserEmulatorStats:
    """What the emulator did: scans sent, lines it corrupted or dropped, stalls, commands answered."""

    scans_sent: int
    scans_faulted: int
    lines_corrupted: int
    lines_dropped: int
    stalls: int
    commands: int


def _serial_for(seed: int) -> str:
    digest = hashlib.sha256(f"laser-emulator/serial/{seed}".encode()).digest()
    return f"H{int.from_bytes(digest[:4], 'little') % 10_000_000:07d}"


def _timer_for(seed: int) -> int:
    digest = hashlib.sha256(f"laser-emulator/timer/{seed}".encode()).digest()
    return int.from_bytes(digest[:4], "little") % (1 << 24)


class LaserEmulator:
    """An emulated Hokuyo laser on a pty.

    Args:
        scene: ``"laser_room"`` (built in), a Kinect emulator world (``"empty_room"``, ``"walk"``,
            ``"crossing"``, ``"chase"``, a scene file path, or a ``WorldScene``), or any object with the
            :class:`~.world.LaserScene` interface. The scan is the horizontal slice at the scene's
            laser mount (``laser`` in the scene file), from the robot's pose.
        seed: range noise and dropouts (a pure function of seed and scan index), the serial number and
            the timer's start.
        pace: ``"unpaced"`` (as fast as the driver reads) or ``"realtime"`` (the sensor's 10 Hz).
        model: ``"URG-04LX-UG01"`` (682 points, 10 Hz, 5.6 m) or ``"UTM-30LX"`` (1081 points, 40 Hz, 60 m).
        faults: :class:`Faults` (corrupted and dropped lines, stalls, unplug).
        timer_start_ms: the 24-bit timer at revolution 0 (default: from the seed); set it near 2²⁴ to
            see the wrap.
        stale_stream: start already streaming the full range, as a sensor left running by a crashed
            process.
        protocol: ``"2.0"``, or ``"1.1"`` for a classic URG-04LX that must first be sent ``SCIP2.0``.
        robot_pose: (x_m, y_m, yaw_deg) of the base in the scene (default: the scene's).
        scene_offset_s: the scene time at revolution 0 (scan n is measured at ``scene_offset_s + (n +
            AFRT/ARES) × period``): to line the laser up with a Kinect stream started at another moment.
        scan_limit: after this many scans in all, the sensor sends no more (its stream ends as if it
            had been given that ``count``), so a test can account for every scan exactly.

    Raises:
        ValueError: a bad argument or an unknown scene.
    """

    def __init__(self, scene: Any = "laser_room", seed: int = 1, pace: str = "unpaced", *,
                 model: str = "URG-04LX-UG01", faults: Faults | None = None, timer_start_ms: int | None = None,
                 stale_stream: bool = False, protocol: str = "2.0",
                 robot_pose: tuple[float, float, float] | None = None, scan_limit: int | None = None,
                 scene_offset_s: float = 0.0) -> None:
        if pace not in ("unpaced", "realtime"):
            raise ValueError(f"pace must be 'unpaced' or 'realtime', got {pace!r}")
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}; models: {list(MODELS)}")
        if protocol not in ("2.0", "1.1"):
            raise ValueError(f"protocol must be '2.0' or '1.1', got {protocol!r}")
        if timer_start_ms is not None and not 0 <= timer_start_ms < 1 << 24:
            raise ValueError(f"timer_start_ms must be in [0, 2**24), got {timer_start_ms}")
        self.seed = seed
        self.pace = pace
        self.model_name = model
        self.model = MODELS[model]
        self.faults = faults or Faults()
        self.scene: LaserScene = load_laser_scene(scene, seed)
        self.serial = _serial_for(seed)
        self.timer_start_ms = _timer_for(seed) if timer_start_ms is None else timer_start_ms
        self._core = SensorCore(self.model, self.scene, seed, self.serial, self.timer_start_ms, self.faults,
                                protocol, scene_offset_s)
        self._pose = tuple(float(v) for v in (robot_pose or self.scene.robot))
        self._stall_rng = np.random.default_rng([self.faults.seed, 0x57A1])
        self._lock = threading.Lock()
        self._history: collections.OrderedDict[int, SentScan] = collections.OrderedDict()
        self._by_timestamp: dict[int, int] = {}
        self._counts = collections.Counter()
        self._index = 0                  # revolutions of the motor completed
        self._held = bytearray()         # a scan held back by a stall
        self.scan_limit = scan_limit
        self._closing = False
        self.plugged = True
        if stale_stream:
            m = self.model
            self._core.laser_on = True
            self._core.stream = ScanRequest("MD", m.amin, m.amax, 1)
        master, slave = os.openpty()
        tty.setraw(slave)                # no echo, no line editing before the driver opens the port
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="laser-emulator", daemon=True)
        self._thread.start()

    # -- the public surface ------------------------------------------------------------------------

    @classmethod
    def from_url(cls, url: str) -> LaserEmulator:
        """``emu://SCENE?seed=1&pace=realtime&model=UTM-30LX&corrupt=0.01&drop_line=0&stall=0&stall_ms=200
        &unplug_at_s=5&fault_seed=1&timer_start_ms=0&stale_stream=1&protocol=2.0&scene_offset_s=0
        &scan_limit=1000``. ``pace`` defaults to ``realtime`` for URLs.

        Raises:
            ValueError: not an ``emu://`` URL, an unknown, repeated or bad parameter.
        """
        parts = urlsplit(url)
        if parts.scheme != "emu":
            raise ValueError(f"not an emulator URL (emu://SCENE?...): {url!r}")
        scene = unquote(parts.netloc + parts.path) or "laser_room"
        kwargs: dict[str, Any] = {"pace": "realtime"}
        fault_kw: dict[str, Any] = {}
        seen: set[str] = set()
        converters = {"seed": int, "pace": str, "model": str, "timer_start_ms": int, "protocol": str,
                      "scene_offset_s": float, "scan_limit": int,
                      "stale_stream": lambda v: v not in ("0", "false", "no")}
        fault_conv = {"corrupt": float, "drop_line": float, "stall": float, "stall_ms": float,
                      "unplug_at_s": float, "fault_seed": int}
        for key, value in parse_qsl(parts.query, keep_blank_values=True):
            if key in seen:
                raise ValueError(f"{url}: parameter {key!r} given twice")
            seen.add(key)
            if value == "":
                raise ValueError(f"{url}: parameter {key!r} has no value")
            try:
                if key in converters:
                    kwargs[key] = converters[key](value)
                elif key in fault_conv:
                    fault_kw["seed" if key == "fault_seed" else key] = fault_conv[key](value)
                else:
                    known = sorted([*converters, *fault_conv])
                    raise ValueError(f"{url}: unknown parameter {key!r}; known: {known}")
            except ValueError as err:
                if "unknown parameter" in str(err):
                    raise
                raise ValueError(f"{url}: bad value for {key!r}: {value!r}") from err
        return cls(scene, faults=Faults(**fault_kw), **kwargs)

    @property
    def robot_pose(self) -> tuple[float, float, float]:
        """The base's pose in the scene (x_m, y_m, yaw_deg) used for the next scans."""
        return self._pose  # type: ignore[return-value]

    def set_robot_pose(self, x_m: float, y_m: float, yaw_deg: float) -> None:
        """Move the robot base (scene world frame, metres and degrees counter-clockwise from +x); scans
        measured from now on see the scene from there. Same signature as the Kinect emulator's, so a
        base emulator can drive both."""
        pose = (float(x_m), float(y_m), float(yaw_deg))
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f"robot pose must be finite numbers, got {pose!r}")
        self._pose = pose

    @property
    def mount(self) -> tuple[float, float, float, float]:
        """The scanner on the robot base: (x_m, y_m, z_m, yaw_deg)."""
        return self.scene.mount

    def sent(self, index: int) -> SentScan:
        """The scan sent for revolution ``index``, with ``values`` (uint32 read-only: mm or error codes,
        exactly what was encoded, before any fault damaged a line).

        Raises:
            KeyError: no scan was sent for that revolution (within the last 20 000).
        """
        with self._lock:
            record = self._history.get(index)
        if record is None:
            raise KeyError(f"no scan was sent for revolution {index}")
        req = ScanRequest("MD" if record.chars == 3 else "MS", record.first_step, record.last_step, record.cluster)
        values = self._core.request_values(self._core.measure(index, record.pose)[0], req)
        values.setflags(write=False)
        return replace(record, values=values)

    def index_of(self, timestamp_ms: int) -> int:
        """The revolution whose scan carried this timestamp (24-bit, or the driver's unwrapped value).

        Raises:
            KeyError: no scan in the history carried it.
        """
        with self._lock:
            index = self._by_timestamp.get(timestamp_ms & 0xFFFFFF)
        if index is None:
            raise KeyError(f"no scan was sent with timestamp {timestamp_ms}")
        return index

    def history(self) -> list[SentScan]:
        """Every scan sent (without values), oldest first; the last 20 000 are kept."""
        with self._lock:
            return list(self._history.values())

    def truth(self, index: int) -> np.ndarray:
        """Object ids hit by each step 0..AMAX of a sent revolution (int32; 0 = nothing, or no valid
        reading). Ids are the scene's: for Kinect worlds, the depth ground truth's labels."""
        with self._lock:
            record = self._history.get(index)
        if record is None:
            raise KeyError(f"no scan was sent for revolution {index}")
        return self._core.measure(index, record.pose)[1]

    def step_angles(self) -> np.ndarray:
        """The direction of every step 0..AMAX in the laser's frame (rad)."""
        m = self.model
        return (np.arange(m.amax + 1) - m.afrt) * (2.0 * math.pi / m.ares)

    @property
    def stats(self) -> LaserEmulatorStats:
        c = self._counts
        return LaserEmulatorStats(c["scans"], c["faulted"], c["corrupted"], c["dropped"], c["stalls"], c["commands"])

    @property
    def streaming(self) -> bool:
        return self._core.stream is not None

    def unplug(self) -> None:
        """Pull the cable: the pty disappears, the driver's next read or write fails. Idempotent."""
        self._closing = True
        if threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        self._close_fds()

    def close(self) -> None:
        """Stop the emulator (the port disappears). Safe to call twice."""
        self.unplug()

    def __enter__(self) -> LaserEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<LaserEmulator {self.model_name} {self.scene.name!r} seed={self.seed} on {self.port}>"

    # -- the thread --------------------------------------------------------------------------------

    def _close_fds(self) -> None:
        with self._lock:
            fds, self._master, self._slave = (self._master, self._slave), -1, -1
            self.plugged = False
        for fd in fds:
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)

    def _record(self, record: SentScan) -> None:
        with self._lock:
            self._history[record.index] = record
            self._by_timestamp[record.timestamp_ms] = record.index
            while len(self._history) > _HISTORY:
                old = self._history.popitem(last=False)[1]
                if self._by_timestamp.get(old.timestamp_ms) == old.index:
                    del self._by_timestamp[old.timestamp_ms]
        c = self._counts
        c["scans"] += 1
        c["corrupted"] += record.corrupted_lines
        c["dropped"] += record.dropped_lines
        c["faulted"] += record.faulted
        c["stalls"] += record.stalled

    def _revolution(self, out: bytearray) -> float:
        """Revolution ``self._index`` ends: send its scan if a stream wants it. Returns a stall (s):
        then the scan is held back (in ``self._held``) until the stall is over."""
        index = self._index
        self._index += 1
        req = self._core.stream
        if req is None:
            return 0.0
        if req.skipped < req.interval:
            req.skipped += 1
            return 0.0
        req.skipped = 0
        stall = 0.0
        if self.faults.stall > 0 and self._stall_rng.random() < self.faults.stall:
            stall = self.faults.stall_ms / 1000.0
        message, record = self._core.scan_message(req, index, self.robot_pose)
        if stall:
            record = replace(record, stalled=True)
        self._record(record)
        if stall:
            self._held += message
        else:
            out += message
        req.sent += 1
        if (req.count and req.sent >= req.count) or (self.scan_limit is not None
                                                     and self._counts["scans"] >= self.scan_limit):
            self._core.stream = None
            self._core.laser_on = False
        return stall

    def _commands(self, inbuf: bytearray, out: bytearray) -> None:
        data = bytes(inbuf).replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        *lines, rest = data.split(b"\n")
        inbuf[:] = rest
        for raw in lines:
            if not raw:
                continue
            text = raw.decode("ascii", "replace")
            reply, record = self._core.handle(text, self._index, self.robot_pose)
            self._counts["commands"] += 1
            if record is not None:
                self._record(record)
                if self.pace == "unpaced":
                    self._index += 1
            out += reply

    @staticmethod
    def _write(master: int, out: bytearray) -> None:
        try:
            n = os.write(master, bytes(out[:65536]))
            del out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as err:
            if err.errno not in (errno.EIO, errno.EAGAIN):
                raise

    def _run(self) -> None:
        period = self.model.period_ms / 1000.0
        inbuf, out = bytearray(), bytearray()
        stall_until = 0.0
        master = self._master
        try:
            while not self._closing:
                now = time.monotonic()
                unplug_at = self.faults.unplug_at_s
                if unplug_at is not None and self._index * period >= unplug_at:
                    break
                stalled = now < stall_until
                resumed = bool(stall_until) and not stalled   # answer waiting commands before the next scan
                if resumed:
                    stall_until = 0.0
                if not stalled and self._held:
                    out += self._held
                    self._held.clear()
                if not stalled and not resumed:
                    if self.pace == "realtime":
                        due = int((now - self._start) / period)
                        while self._index < due and not stalled:
                            stall = self._revolution(out)
                            if stall:
                                stall_until = now + stall
                                stalled = True
                    elif self._core.stream is not None and len(out) < _LOW_WATER:
                        stall = self._revolution(out)
                        if stall:
                            stall_until = now + stall
                            stalled = True
                if stalled:
                    # Quiet: what was written before the stall still drains; nothing new, no answers.
                    wait = min(max(0.0, stall_until - time.monotonic()), 0.05)
                    if out:
                        _, writable, _ = select.select([], [master], [], wait)
                        if writable:
                            self._write(master, out)
                    else:
                        time.sleep(wait)
                    continue
                if self.pace == "realtime":
                    timeout = max(0.0, self._start + (self._index + 1) * period - time.monotonic())
                elif self._core.stream is not None and len(out) < _LOW_WATER:
                    timeout = 0.0
                else:
                    timeout = 0.05
                timeout = min(timeout, 0.05)
                readable, writable, _ = select.select([master], [master] if out else [], [], timeout)
                if readable:
                    try:
                        chunk = os.read(master, 65536)
                    except BlockingIOError:
                        chunk = b""
                    except OSError as err:
                        if err.errno != errno.EIO:   # EIO: no slave open (cannot happen: we hold one)
                            raise
                        chunk = b""
                    if chunk:
                        inbuf += chunk
                        self._commands(inbuf, out)
                if out and (writable or not readable):
                    self._write(master, out)
        finally:
            if not self._closing:      # unplugged by the fault: the port goes away now
                self._close_fds()
