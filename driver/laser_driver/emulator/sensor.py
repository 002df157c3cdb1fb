"""The emulated sensor's SCIP 2.0 behaviour: commands in, reply bytes out; scan messages with faults.

No I/O and no clocks: the emulator (``emulator.py``) owns the pty, the thread and the pacing, and
tells this core which revolution of the motor (``index``) it is at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .encoding import chars, check, data_lines, line, value_chars
from .models import Model
from .world import LaserScene, cast, cast_segments

__all__ = ["Faults", "ScanRequest", "SensorCore", "SentScan"]

TIMER_MASK = (1 << 24) - 1


@dataclass(frozen=True, slots=True)
class Faults:
    """Seeded, reproducible faults on the serial line (docs/laser.md).

    * ``corrupt``: probability per line of a scan message (status, timestamp, data) that one of its
      characters is replaced by another valid SCIP character (its check character no longer matches);
    * ``drop_line``: probability per such line that it is not sent at all;
    * ``stall``: probability per scan that the sensor goes quiet for ``stall_ms`` before sending it;
    * ``unplug_at_s``: emulated seconds (the sensor's revolutions × scan period) after which the port
      disappears, as on a USB unplug;
    * ``seed``: the faults' own random stream.
    """

    corrupt: float = 0.0
    drop_line: float = 0.0
    stall: float = 0.0
    stall_ms: float = 200.0
    unplug_at_s: float | None = None
    seed: int = 1

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop_line", "stall"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} is a probability in [0, 1], got {value!r}")
        if self.corrupt + self.drop_line > 1.0:
            raise ValueError("corrupt + drop_line must not exceed 1")
        if self.stall_ms < 0:
            raise ValueError(f"stall_ms must be >= 0, got {self.stall_ms!r}")
        if self.unplug_at_s is not None and self.unplug_at_s < 0:
            raise ValueError(f"unplug_at_s must be >= 0, got {self.unplug_at_s!r}")

    @property
    def any_line_faults(self) -> bool:
        return self.corrupt > 0 or self.drop_line > 0


@dataclass(frozen=True, slots=True)
class SentScan:
    """A scan the emulator sent: which revolution, its 24-bit timestamp, the request it answered, the
    robot pose it was measured from, and what the faults did to it. ``values`` (uint32, read-only:
    millimetres or error codes, exactly what was encoded) is filled in by ``LaserEmulator.sent``."""

    index: int
    timestamp_ms: int
    first_step: int
    last_step: int
    cluster: int
    chars: int
    pose: tuple[float, float, float]
    corrupted_lines: int = 0
    dropped_lines: int = 0
    stalled: bool = False
    values: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def faulted(self) -> bool:
        """A line of it was corrupted or dropped (a driver must drop it)."""
        return self.corrupted_lines > 0 or self.dropped_lines > 0


@dataclass
class ScanRequest:
    """A running MD/MS stream or a GD/GS request, as parsed from the command."""

    name: str            # "MD", "MS", "GD", "GS"
    first: int
    last: int
    cluster: int
    interval: int = 0
    count: int = 0       # 0: continuous
    tag: str = ""
    sent: int = 0        # scans sent so far
    skipped: int = 0     # revolutions skipped since the last one sent

    @property
    def chars(self) -> int:
        return 3 if self.name[1] == "D" else 2

    def echo(self) -> bytes:
        text = f"{self.name}{self.first:04d}{self.last:04d}{self.cluster:02d}"
        if self.name[0] == "M":
            remaining = max(self.count - self.sent - 1, 0) if self.count else 0
            text += f"{self.interval:d}{remaining:02d}"
        if self.tag:
            text += ";" + self.tag
        return text.encode("ascii")


class SensorCore:
    """SCIP 2.0 state machine of one sensor: laser, stream, timer, protocol version."""

    def __init__(self, model: Model, scene: LaserScene, seed: int, serial: str, timer_start_ms: int,
                 faults: Faults, protocol: str = "2.0", scene_offset_s: float = 0.0) -> None:
        self.model = model
        self.scene = scene
        self.seed = seed
        self.serial = serial
        self.faults = faults
        self.fault_rng = np.random.default_rng(faults.seed)
        self.scip2 = protocol == "2.0"
        self.scene_offset_s = scene_offset_s
        self.laser_on = False
        self.stream: ScanRequest | None = None
        self._timer_base = timer_start_ms
        self._steps = np.arange(model.amax + 1, dtype=np.float64)
        self._static: dict[tuple[float, ...], tuple[np.ndarray, np.ndarray]] = {}

    # -- time and measurement ----------------------------------------------------------------------

    def timer(self, index: int) -> int:
        """The 24-bit timestamp of revolution ``index`` (the time of its step 0)."""
        return (self._timer_base + index * self.model.period_ms) & TIMER_MASK

    def scene_time(self, index: int) -> float:
        """Scene time (s) at which revolution ``index`` is measured: when the beam passes the front."""
        m = self.model
        t = self.scene_offset_s + (index + m.afrt / m.ares) * m.period_ms / 1000.0
        return t % self.scene.duration_s

    def measure(self, index: int, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Values (uint32: mm or error codes) and object ids (0 = nothing) of every step 0..AMAX of
        revolution ``index`` seen from robot pose ``pose`` (x_m, y_m, yaw_deg). Pure in its inputs."""
        m, scene = self.model, self.scene
        mx, my, mz, myaw = scene.mount
        rx, ry, ryaw = pose
        yaw = math.radians(ryaw)
        c, s = math.cos(yaw), math.sin(yaw)
        origin = (rx + c * mx - s * my, ry + s * mx + c * my, mz)
        angles = (self._steps - m.afrt) * (2.0 * math.pi / m.ares) + yaw + math.radians(myaw)
        directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        prims = scene.primitives(self.scene_time(index), mz)
        key = (*origin, yaw + math.radians(myaw))
        static = self._static.get(key)
        if static is None:               # walls and boxes do not move: cast them once per pose
            static = cast_segments(origin, directions, prims.segments, prims.segment_ids)
            if len(self._static) > 8:
                self._static.clear()
            self._static[key] = static
        dist, ids = cast(origin, directions, prims, static)
        mm = dist * 1000.0
        rng = np.random.default_rng([self.seed, index, 0x5C1B])
        hit = np.isfinite(mm)
        if scene.noise:
            sigma = np.where(mm < 1000.0, m.sigma_near_mm, np.maximum(m.sigma_near_mm, m.sigma_far_rel * mm))
            mm = np.where(hit, mm + rng.standard_normal(mm.size) * sigma, mm)
            lost = rng.random(mm.size) < prims.dropout[ids]
        else:
            lost = prims.dropout[ids] >= 0.5
        values = np.where(hit, np.rint(np.where(hit, mm, 0.0)), 0.0).astype(np.int64)
        values = np.where(~hit | lost, m.code_no_echo, values)
        values = np.where(hit & ~lost & (values > m.dmax_mm), m.code_too_far, values)
        values = np.where(hit & ~lost & (values < m.dmin_mm), m.code_too_near, values)
        values[: m.amin] = m.code_outside
        ids = np.where(values >= m.dmin_mm, ids, 0)
        ids[: m.amin] = 0
        return values.astype(np.uint32), ids.astype(np.int32)

    def request_values(self, full: np.ndarray, req: ScanRequest) -> np.ndarray:
        """What a request reports from a full revolution: its steps, clustered (the nearest valid
        value of each group; a group without one reports its smallest code), 2-char values capped at
        4095."""
        m = self.model
        v = full[req.first : req.last + 1].astype(np.int64)
        n = max(req.cluster, 1)
        if n > 1:
            points = -(-v.size // n)
            big = np.int64(1 << 40)
            padded = np.concatenate([v, np.full(points * n - v.size, big)]).reshape(points, n)
            valid = (padded >= m.dmin_mm) & (padded <= m.dmax_mm)
            nearest = np.where(valid, padded, big).min(axis=1)
            code = np.where(~valid, padded, big).min(axis=1)
            v = np.where(nearest < big, nearest, code)
        if req.chars == 2:
            v = np.minimum(v, 4095)
        return v.astype(np.uint32)

    # -- messages ----------------------------------------------------------------------------------

    def scan_message(self, req: ScanRequest, index: int, pose: tuple[float, float, float],
                     status: bytes = b"99", faults: bool = True) -> tuple[bytes, SentScan]:
        """One scan message for revolution ``index`` (faults applied) and its record."""
        values = self.request_values(self.measure(index, pose)[0], req)
        ts = self.timer(index)
        lines = [line(status), line(chars(ts, 4)), *data_lines(value_chars(values, req.chars))]
        corrupted = dropped = 0
        if faults and self.faults.any_line_faults:
            out = []
            draws = self.fault_rng.random(len(lines))
            for text, u in zip(lines, draws):
                if u < self.faults.drop_line:
                    dropped += 1
                    continue
                if u < self.faults.drop_line + self.faults.corrupt:
                    text = self._corrupt(text)
                    corrupted += 1
                out.append(text)
            lines = out
        message = req.echo() + b"\n" + b"".join(lines) + b"\n"
        record = SentScan(index, ts, req.first, req.last, max(req.cluster, 1), req.chars, pose, corrupted, dropped)
        return message, record

    def _corrupt(self, text: bytes) -> bytes:
        """One character of the line (content or check character, never the LF) replaced by another
        character of SCIP's range, so the sum changes by 1..63 (mod 64) and the check must fail."""
        data = bytearray(text)
        pos = int(self.fault_rng.integers(0, len(data) - 1))
        old = data[pos]
        new = int(self.fault_rng.integers(0x30, 0x6F))
        data[pos] = new if new < old else new + 1   # 63 choices, all different from old
        return bytes(data)

    # -- commands ----------------------------------------------------------------------------------

    def handle(self, text: str, index: int, pose: tuple[float, float, float]) -> tuple[bytes, SentScan | None]:
        """The reply to one command line (without its line ending), and the record of a GD/GS scan."""
        if not self.scip2:
            if text == "SCIP2.0":
                self.scip2 = True
                return b"SCIP2.0\n0\n\n", None
            return text.encode("ascii", "replace") + b"\nE\n\n", None
        command, _, tag = text.partition(";")
        echo = text.encode("ascii", "replace")
        if len(tag) > 16:
            return self._status(echo, "0G"), None
        if any(not (ch.isalnum() or ch in " ._+@") for ch in tag):
            return self._status(echo, "0H"), None
        name = command[:2]
        if name == "VV":
            return self._data(echo, [("VEND", "Hokuyo Automatic Co.,Ltd."), ("PROD", self.model.product),
                                     ("FIRM", self.model.firmware), ("PROT", "SCIP 2.0"), ("SERI", self.serial)]), None
        if name == "PP":
            m = self.model
            return self._data(echo, [("MODL", m.name), ("DMIN", str(m.dmin_mm)), ("DMAX", str(m.dmax_mm)),
                                     ("ARES", str(m.ares)), ("AMIN", str(m.amin)), ("AMAX", str(m.amax)),
                                     ("AFRT", str(m.afrt)), ("SCAN", str(m.scan_rpm))]), None
        if name == "II":
            return self._data(echo, [("MODL", self.model.name.split("(")[0]),
                                     ("LASR", "ON" if self.laser_on else "OFF"),
                                     ("SCSP", f"Initial({self.model.scan_rpm}[rpm])"),
                                     ("MESM", "Measuring by Normal Mode" if self.stream else "IDLE"),
                                     ("SBPS", "USB only"), ("TIME", f"{self.timer(index):06X}"),
                                     ("STAT", "Sensor works well.")]), None
        if name == "BM":
            status = "02" if self.laser_on else "00"
            self.laser_on = True
            return self._status(echo, status), None
        if name == "QT":
            self.laser_on = False
            self.stream = None
            return self._status(echo, "00"), None
        if name == "RS":
            self.laser_on = False
            self.stream = None
            self._timer_base = -index * self.model.period_ms   # the timer restarts at 0 now
            return self._status(echo, "00"), None
        if name == "TM":
            arg = command[2:]
            if arg == "1":
                return echo + b"\n" + line(b"00") + line(chars(self.timer(index), 4)) + b"\n", None
            return self._status(echo, "00" if arg in ("0", "2") else "01"), None
        if name in ("MD", "MS", "GD", "GS"):
            return self._scan_command(name, command, tag, echo, index, pose)
        return self._status(echo, "0E"), None

    def _scan_command(self, name: str, command: str, tag: str, echo: bytes, index: int,
                      pose: tuple[float, float, float]) -> tuple[bytes, SentScan | None]:
        stream = name[0] == "M"
        fields = [(2, 6, "01"), (6, 10, "02"), (10, 12, "03")]
        if stream:
            fields += [(12, 13, "06"), (13, 15, "07")]
        want = 15 if stream else 12
        numbers = []
        for lo, hi, error in fields:
            part = command[lo:hi]
            if len(part) != hi - lo or not part.isdigit():
                return self._status(echo, error if len(command) >= hi else "0C"), None
            numbers.append(int(part))
        if len(command) != want:
            return self._status(echo, "0C"), None
        first, last, cluster = numbers[:3]
        if last > self.model.amax or first > self.model.amax:
            return self._status(echo, "04"), None
        if last < first:
            return self._status(echo, "05"), None
        req = ScanRequest(name, first, last, cluster, *(numbers[3:5] if stream else (0, 0)), tag=tag)
        if stream:
            self.laser_on = True
            self.stream = req
            return self._status(echo, "00"), None
        if not self.laser_on:
            return self._status(echo, "10"), None
        message, record = self.scan_message(req, index, pose, status=b"00", faults=False)
        return message, record

    @staticmethod
    def _status(echo: bytes, status: str) -> bytes:
        return echo + b"\n" + line(status.encode("ascii")) + b"\n"

    @staticmethod
    def _data(echo: bytes, items: list[tuple[str, str]]) -> bytes:
        # KEY:value;<check>: the check character covers KEY:value without the ';' (reference §1.4)
        body = b"".join(content + b";" + bytes([check(content)]) + b"\n"
                        for content in (f"{key}:{value}".encode("ascii") for key, value in items))
        return echo + b"\n" + line(b"00") + body + b"\n"
