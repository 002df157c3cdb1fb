"""The public API: :func:`open` a Hokuyo and read :class:`Scan` objects from it, over pyserial.

The serial port is the only I/O. ``open()`` runs the start-up sequence the reference recommends
(§1.10): stop a stream a crashed process may have left running (``QT``, discarding scans still in
flight until the ``QT`` echo), flush, then read ``VV`` and ``PP``. A scan stream (``MD``/``MS``) is read
by one thread per stream that decodes whole scans and hands them over through a bounded queue.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np
import serial

from .errors import (
    ChecksumError,
    CommandError,
    DeviceGoneError,
    DeviceNotFoundError,
    LaserError,
    LaserTimeoutError,
    PortAccessError,
    PortBusyError,
    PortNotFoundError,
    ProtocolError,
    SensorFaultError,
    StreamClosedError,
)
from .ids import find_ports
from .scan import Scan, ScanGeometry, count_bad_lines, decode_scan, layout_for
from .scip import (
    TIMER_MASK,
    Reply,
    SensorParams,
    SensorStatus,
    VersionInfo,
    build_command,
    check_char,
    parse_params,
    parse_status,
    parse_version,
    scan_command,
    split_reply,
    status_text,
)

__all__ = ["Laser", "LaserConfig", "LaserStats", "ScanStream", "TimerUnwrapper", "open"]

Overflow = Literal["drop_oldest", "block"]

#: pyserial's read timeout: how often a blocked read looks at its deadline and stop flag (seconds)
_POLL_S = 0.05
#: a reply longer than this without its closing empty line is garbage (the longest real reply, a
#: UTM-30LX scan with intensities, is under 7 kB)
_MAX_REPLY = 65536


@dataclass(frozen=True, slots=True)
class LaserConfig:
    """How to open and talk to the sensor. Unknown keys are refused (:meth:`from_mapping`).

    * ``baudrate``: ignored by USB (CDC-ACM) sensors; the RS-232 port of a classic URG-04LX starts at
      19200 (its rate is not detected);
    * ``timeout_s``: how long a command waits for its reply (seconds);
    * ``exclusive``: lock the port (``flock``) so a second process cannot interleave commands;
    * ``switch_to_scip2``: when the sensor answers in SCIP 1.1, send ``SCIP2.0`` (a classic URG-04LX).
    """

    baudrate: int = 115200
    timeout_s: float = 1.0
    exclusive: bool = True
    switch_to_scip2: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.baudrate, int) and self.baudrate > 0):
            raise ValueError(f"baudrate must be a positive int, got {self.baudrate!r}")
        if not (isinstance(self.timeout_s, (int, float)) and self.timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0 seconds, got {self.timeout_s!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> LaserConfig:
        """A config from a dict (e.g. parsed JSON).

        Raises:
            ValueError: an unknown key (named) or a bad value.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown laser config key(s) {unknown}; known: {sorted(known)}")
        return cls(**dict(data))


@dataclass(frozen=True, slots=True)
class LaserStats:
    """Counters since the laser was opened.

    * ``scans``: scans delivered into stream queues;
    * ``checksum_errors``: lines (status, timestamp or data) with a wrong check character;
    * ``malformed``: scan messages dropped because their length, line breaks or characters were wrong
      (a lost or cut line);
    * ``scans_dropped``: scan messages dropped for either reason (never delivered with bad ranges);
    * ``scans_missed``: scans the sensor's timestamps say were never delivered (dropped ones included);
    * ``overflowed``: scans a full ``drop_oldest`` queue discarded;
    * ``unexpected``: replies that answered nothing the driver asked for (stale or foreign);
    * ``resumed``: status-98 messages (the sensor resumed after checking its laser).
    """

    scans: int = 0
    checksum_errors: int = 0
    malformed: int = 0
    scans_dropped: int = 0
    scans_missed: int = 0
    overflowed: int = 0
    unexpected: int = 0
    resumed: int = 0


class TimerUnwrapper:
    """The sensor's 24-bit millisecond timer → a monotonic 64-bit count (it wraps every ~4 h 40 min).

    A step backwards of less than half the range is kept as a step back (a reordered or reset value)
    instead of a wrap.
    """

    def __init__(self) -> None:
        self.last_raw: int | None = None
        self.value = 0

    def __call__(self, raw: int) -> int:
        if self.last_raw is None:
            self.value = raw
        else:
            delta = (raw - self.last_raw) & TIMER_MASK
            if delta >= 1 << 23:
                delta -= 1 << 24
            self.value += delta
        self.last_raw = raw
        return self.value

    def rebase(self) -> None:
        """The sensor's timer was reset (``RS``): continue from the last value instead of jumping."""
        if self.last_raw is not None:
            self.last_raw = 0


def _is_busy(err: BaseException) -> bool:
    return getattr(err, "errno", None) in (errno.EAGAIN, errno.EBUSY) or "exclusively lock" in str(err)


def _translate_open_error(port: str, err: Exception) -> LaserError:
    code = getattr(err, "errno", None)
    if code == errno.ENOENT or (code is None and "No such file" in str(err)):
        return PortNotFoundError(f"no serial port {port!r} (is the laser plugged in?)")
    if code in (errno.EACCES, errno.EPERM):
        return PortAccessError(f"no permission to open {port!r}: install udev/60-kinectd.rules "
                               f"(`kinectd udev-rules`) or join the group that owns the port")
    if _is_busy(err):
        return PortBusyError(f"{port!r} is in use by another process (another driver, a terminal program, "
                             f"or ModemManager probing it: see the udev rules' ID_MM_DEVICE_IGNORE)")
    return LaserError(f"cannot open {port!r}: {err}")


class _Link:
    """The serial port with a receive buffer: whole replies out, pyserial's errors translated."""

    def __init__(self, ser: serial.Serial, port: str) -> None:
        self.ser = ser
        self.port = port
        self.buf = bytearray()
        self.gone: DeviceGoneError | None = None

    def _gone(self, err: BaseException) -> DeviceGoneError:
        if self.gone is None:
            self.gone = DeviceGoneError(f"the laser on {self.port} is gone (unplugged?): {err}")
        return self.gone

    def write(self, data: bytes) -> None:
        if self.gone is not None:
            raise self.gone
        try:
            self.ser.write(data)
        except serial.SerialTimeoutException as err:
            raise LaserTimeoutError(f"writing to {self.port} timed out") from err
        except (serial.SerialException, OSError) as err:
            raise self._gone(err) from err

    def flush_input(self) -> None:
        self.buf.clear()
        try:
            self.ser.reset_input_buffer()
        except (serial.SerialException, OSError) as err:
            raise self._gone(err) from err

    def _fill(self) -> None:
        try:
            waiting = self.ser.in_waiting
            data = self.ser.read(waiting or 1)
        except (serial.SerialException, OSError) as err:
            raise self._gone(err) from err
        if data:
            self.buf += data

    def read_block(self, deadline: float) -> bytes:
        """The next reply (bytes up to and including LF LF).

        Raises:
            LaserTimeoutError: none completed before ``deadline`` (``time.monotonic()``).
            DeviceGoneError: the port went away.
            ProtocolError: more than 64 kB without the end of a reply (discarded).
        """
        if self.gone is not None:
            raise self.gone
        while True:
            end = self.buf.find(b"\n\n")
            if end >= 0:
                block = bytes(self.buf[: end + 2])
                del self.buf[: end + 2]
                return block
            if len(self.buf) > _MAX_REPLY:
                self.buf.clear()
                raise ProtocolError(f"more than {_MAX_REPLY} bytes from {self.port} without the end of a reply")
            if time.monotonic() >= deadline:
                raise LaserTimeoutError(f"no reply from the laser on {self.port} in time")
            self._fill()

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self.ser.close()


class Laser:
    """A Hokuyo laser range finder speaking SCIP 2.0 on a serial port.

    Use :func:`open`; ``Laser(port)`` itself does no I/O until :meth:`open` (or ``with``). Closing
    stops any stream, sends ``QT`` (laser off) when the sensor is still there, and is safe to call
    twice. ``version`` (``VV``) and ``params`` (``PP``) are read at open.
    """

    def __init__(self, port: str, config: LaserConfig | None = None) -> None:
        self.port = port
        self.config = config or LaserConfig()
        self.version: VersionInfo | None = None
        self.params: SensorParams | None = None
        self._link: _Link | None = None
        self._lock = threading.RLock()
        self._stream: ScanStream | None = None
        self._stats = dict.fromkeys((f.name for f in fields(LaserStats)), 0)
        self._stats_lock = threading.Lock()
        self._clock = TimerUnwrapper()
        self._owned: Any = None  # an emulator started by open("emu://…"), closed with the laser
        self._closed = False

    # -- lifetime ----------------------------------------------------------------------------------

    def open(self, timeout: float | None = None) -> Laser:
        """Open the port, stop a stale stream, read ``VV`` and ``PP``. Returns self.

        Raises:
            PortNotFoundError, PortAccessError, PortBusyError: the port cannot be opened.
            LaserTimeoutError: the sensor does not answer (is it a Hokuyo speaking SCIP?).
            DeviceGoneError, ProtocolError, CommandError: as for any command.
        """
        if self._link is not None:
            return self
        if self._closed:
            raise LaserError("this Laser was closed; open a new one")
        timeout = self.config.timeout_s if timeout is None else timeout
        try:
            ser = serial.serial_for_url(self.port, self.config.baudrate, timeout=_POLL_S, write_timeout=timeout,
                                        exclusive=self.config.exclusive)
        except (serial.SerialException, OSError) as err:
            raise _translate_open_error(self.port, err) from err
        self._link = _Link(ser, self.port)
        try:
            self._stop_stale_stream(timeout)
            self.version = parse_version(self._command("VV", timeout).lines)
            self.params = parse_params(self._command("PP", timeout).lines)
        except BaseException:
            self._link.close()
            self._link = None
            raise
        return self

    def _stop_stale_stream(self, timeout: float) -> None:
        """QT until answered: a stream left running by a crashed process stops, and scans already in
        flight (which arrive before the QT echo) are discarded with everything else read before it."""
        link = self._require_link()
        link.flush_input()
        for attempt in range(3):
            link.write(b"QT\n")
            deadline = time.monotonic() + timeout
            while True:
                try:
                    block = link.read_block(deadline)
                except LaserTimeoutError:
                    break
                except ProtocolError:
                    continue
                if not block.startswith(b"QT\n"):
                    continue
                status = block[3:].split(b"\n", 1)[0]
                if len(status) == 1 and self.config.switch_to_scip2 and attempt == 0:
                    # A one-character status is SCIP 1.1's answer (classic URG-04LX): switch to 2.0.
                    link.write(b"SCIP2.0\n")
                    with contextlib.suppress(ProtocolError):
                        link.read_block(time.monotonic() + timeout)
                    break
                link.flush_input()
                return
        raise LaserTimeoutError(f"the device on {self.port} does not answer QT: is it a Hokuyo laser "
                                f"speaking SCIP 2.0?")

    def close(self) -> None:
        """Stop any stream, switch the laser off, close the port. Never raises; safe twice."""
        with self._lock:
            stream, self._stream = self._stream, None
        if stream is not None:
            stream.close()
        link = self._link
        if link is not None and link.gone is None:
            try:
                with self._lock:
                    self._command("QT", min(self.config.timeout_s, 0.5))
            except LaserError:
                pass
        if link is not None:
            link.close()
        self._link = None
        self._closed = True
        owned, self._owned = self._owned, None
        if owned is not None:
            owned.close()

    def __enter__(self) -> Laser:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        model = self.params.model if self.params else "?"
        return f"<Laser {model} on {self.port}{'' if self._link else ' (closed)'}>"

    # -- commands ----------------------------------------------------------------------------------

    def _require_link(self) -> _Link:
        if self._link is None:
            raise StreamClosedError("the laser is not open") if self._closed else LaserError("call open() first")
        return self._link

    def _count(self, **deltas: int) -> None:
        with self._stats_lock:
            for key, d in deltas.items():
                self._stats[key] += d

    @property
    def stats(self) -> LaserStats:
        """A snapshot of the counters."""
        with self._stats_lock:
            return LaserStats(**self._stats)

    def _command(self, command: str, timeout: float, ok: tuple[str, ...] = ("00",), discard: bytes = b"") -> Reply:
        """Send a command and return its reply; replies to anything else are counted as unexpected,
        except those starting with ``discard`` (the scans still in flight after a stream's QT)."""
        link = self._require_link()
        with self._lock:
            if self._stream is not None and not self._stream.stopped:
                raise LaserError(f"a scan stream is running: stop it before sending {command[:2]}")
            link.write(build_command(command))
            deadline = time.monotonic() + timeout
            while True:
                try:
                    block = link.read_block(deadline)
                    if discard and block.startswith(discard):
                        continue
                    reply = split_reply(block)
                except LaserTimeoutError:
                    raise LaserTimeoutError(f"no answer to {command} from {self.port} within {timeout:g} s") from None
                except ChecksumError as err:
                    self._count(checksum_errors=err.bad_lines or 1)
                    continue
                except ProtocolError:
                    self._count(unexpected=1)
                    continue
                if reply.echo != command:
                    self._count(unexpected=1)
                    continue
                if reply.status not in ok:
                    raise CommandError(f"{command}: the sensor answered status {reply.status} "
                                       f"({status_text(command, reply.status)})", command, reply.status)
                return reply

    def status(self, timeout: float | None = None) -> SensorStatus:
        """``II``: laser on/off, motor speed, measuring mode, the timer, the sensor's own verdict."""
        return parse_status(self._command("II", self._timeout(timeout)).lines)

    def laser_on(self, timeout: float | None = None) -> None:
        """``BM``: switch the laser on (needed for :meth:`scan_once`; streams do it themselves).
        "Already on" (status 02) is success."""
        self._command("BM", self._timeout(timeout), ok=("00", "02"))

    def laser_off(self, timeout: float | None = None) -> None:
        """``QT``: switch the laser off."""
        self._command("QT", self._timeout(timeout))

    def reset(self, timeout: float | None = None) -> None:
        """``RS``: undo settings changed since power-on: laser off, motor speed, bit rate, and the timer
        restarts at 0 (:attr:`Scan.timestamp_ms` continues from its last value)."""
        self._command("RS", self._timeout(timeout))
        self._clock.rebase()

    def _timeout(self, timeout: float | None) -> float:
        return self.config.timeout_s if timeout is None else timeout

    def _geometry(self, first_step: int | None, last_step: int | None, cluster: int, chars: int) -> ScanGeometry:
        params = self.params
        if params is None:
            raise LaserError("call open() first")
        first = params.amin if first_step is None else first_step
        last = params.amax if last_step is None else last_step
        if not 0 <= first <= last <= params.amax:
            raise ValueError(f"steps must satisfy 0 <= first_step <= last_step <= {params.amax} (AMAX), "
                             f"got {first}..{last}")
        if not 0 <= cluster <= 99:
            raise ValueError(f"cluster must be 0..99, got {cluster}")
        if chars not in (2, 3):
            raise ValueError(f"chars must be 3 (MD/GD, 18 bit) or 2 (MS/GS, 12 bit), got {chars}")
        return ScanGeometry.of(params, first, last, cluster, chars)

    def _make_scan(self, raw_ts: int, values: np.ndarray, geometry: ScanGeometry) -> Scan:
        params = self.params
        assert params is not None
        valid = (values >= params.dmin_mm) & (values <= params.dmax_mm)
        ranges = np.where(valid, values / 1000.0, np.nan)      # the float32 nearest to each value in metres
        errors = np.where(valid, -1, values.astype(np.int64)).astype(np.int32)
        values.setflags(write=False)
        return Scan(self._clock(raw_ts), geometry.angles_rad, ranges.astype(np.float32, copy=False), errors,
                    time.time_ns(), values)

    def scan_once(self, *, first_step: int | None = None, last_step: int | None = None, cluster: int = 1,
                  chars: int = 3, timeout: float | None = None) -> Scan:
        """``GD``/``GS``: the latest scan. Switches the laser on first (``BM``); it stays on.

        Raises:
            CommandError: the sensor refused the request; ValueError: bad steps or cluster.
        """
        geometry = self._geometry(first_step, last_step, cluster, chars)
        timeout = self._timeout(timeout)
        self.laser_on(timeout)
        command = scan_command(geometry.first_step, geometry.last_step, cluster, chars=chars, stream=False)
        reply_timeout = timeout + 2 * (self.params.scan_period_s if self.params else 0.1)
        link = self._require_link()
        with self._lock:
            if self._stream is not None and not self._stream.stopped:
                raise LaserError("a scan stream is running: stop it before GD/GS")
            link.write(build_command(command))
            deadline = time.monotonic() + reply_timeout
            while True:
                block = link.read_block(deadline)
                if not block.startswith(command.encode() + b"\n"):
                    self._count(unexpected=1)
                    continue
                reply = split_reply(block)
                if reply.status != "00":
                    raise CommandError(f"{command}: the sensor answered status {reply.status} "
                                       f"({status_text(command, reply.status)})", command, reply.status)
                body = block[len(command) + 5:]
                raw_ts, values = decode_scan(body, layout_for(geometry.points, chars))
                return self._make_scan(raw_ts, values, geometry)

    def scans(self, *, first_step: int | None = None, last_step: int | None = None, cluster: int = 1,
              interval: int = 0, count: int = 0, chars: int = 3, maxsize: int = 4,
              overflow: Overflow = "drop_oldest", timeout: float | None = None) -> ScanStream:
        """Start streaming (``MD``, or ``MS`` with ``chars=2``) and return the :class:`ScanStream`.

        Steps default to the whole measurable range (AMIN..AMAX); ``cluster`` > 1 merges that many
        adjacent steps (the sensor reports their nearest valid range); ``interval`` skips that many
        scans between transmitted ones; ``count`` 1–99 ends the stream after that many scans (0 = until
        stopped). Delivery: a queue of ``maxsize`` scans; when it is full, ``"drop_oldest"`` discards the
        oldest (counted in ``stats.overflowed``: the reader always gets the latest scans) and
        ``"block"`` stops reading the port until there is room (nothing is dropped by the driver; a real
        sensor's own buffer then fills instead).

        Raises:
            LaserError: a stream is already running. ValueError: bad parameters.
            CommandError: the sensor refused the request.
        """
        if overflow not in ("drop_oldest", "block"):
            raise ValueError(f"overflow must be 'drop_oldest' or 'block', got {overflow!r}")
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        geometry = self._geometry(first_step, last_step, cluster, chars)
        command = scan_command(geometry.first_step, geometry.last_step, cluster, chars=chars, stream=True,
                               interval=interval, count=count)
        with self._lock:
            self._command(command, self._timeout(timeout))
            stream = ScanStream(self, command, geometry, interval, count, maxsize, overflow)
            self._stream = stream
        stream._start()
        return stream

    def _stream_ended(self, stream: ScanStream) -> None:
        with self._lock:
            if self._stream is stream:
                self._stream = None


class ScanStream:
    """A running ``MD``/``MS`` stream: an iterator of :class:`Scan` and a context manager.

    One reader thread per stream reads the port, decodes whole scans and queues them (the overflow
    rule is the one given to :meth:`Laser.scans`). A scan with any damaged line is dropped and counted
    (``laser.stats``), never delivered with wrong ranges. ``read()`` raises :class:`DeviceGoneError`
    once the sensor is unplugged (after the scans already queued), :class:`SensorFaultError` when the
    sensor reports a hardware fault, :class:`StreamClosedError` once stopped.

    Iterating a stream that was not entered with ``with`` stops it when the loop ends (``break``
    included); inside ``with`` it runs until the block ends.
    """

    def __init__(self, laser: Laser, command: str, geometry: ScanGeometry, interval: int, count: int,
                 maxsize: int, overflow: Overflow) -> None:
        self.laser = laser
        self.command = command
        self.geometry = geometry
        self.maxsize = maxsize
        self.overflow = overflow
        assert laser.params is not None
        self.period_ms = laser.params.scan_period_s * 1000.0 * (interval + 1)
        self._count_limit = count
        self._prefix = command[:13].encode("ascii")
        self._layout = layout_for(geometry.points, geometry.chars)
        self._queue: collections.deque[Scan | BaseException] = collections.deque()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._finished = False       # the last of `count` scans was read
        self._ended = False          # the reader finished (stopped, gone, fault or count reached)
        self._entered = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="laser-scans", daemon=True)
        self._last_ts: int | None = None

    @property
    def stopped(self) -> bool:
        return self._closed or self._ended

    def _start(self) -> None:
        self._thread.start()

    # -- the reader thread -------------------------------------------------------------------------

    def _run(self) -> None:
        link = self.laser._link
        assert link is not None
        try:
            while not self._stop.is_set() and not self._finished:
                try:
                    block = link.read_block(time.monotonic() + 0.2)
                except LaserTimeoutError:
                    continue
                except ProtocolError:
                    self.laser._count(unexpected=1)
                    continue
                item = self._handle(block)
                if item is None:
                    continue
                self._put(item)
                if isinstance(item, BaseException):
                    return
        except DeviceGoneError as err:
            self._put(err)
        except BaseException as err:  # a bug must not vanish with the thread: hand it to the reader
            self._put(err)
        finally:
            with self._cond:
                self._ended = True
                self._cond.notify_all()

    def _handle(self, block: bytes) -> Scan | BaseException | None:
        laser = self.laser
        first = block.find(b"\n")
        echo = block[:first]
        if echo[:13] != self._prefix or len(echo) != len(self.command):
            laser._count(unexpected=1)
            return None
        second = block.find(b"\n", first + 1)
        status_line = block[first + 1 : second]
        body = block[second + 1 :]
        if len(status_line) != 3:        # a lost status line: the next line took its place
            laser._count(checksum_errors=count_bad_lines(block[first + 1 :]), malformed=1, scans_dropped=1)
            return None
        if status_line[2] != check_char(status_line[:2]):
            laser._count(checksum_errors=1 + count_bad_lines(body), scans_dropped=1)
            return None
        status = status_line[:2].decode("ascii", "replace")
        if status == "00":        # the acknowledgement of our own MD (or of a repeated one)
            return None
        if status == "98":
            laser._count(resumed=1)
            return None
        if status != "99":
            text = status_text(self.command, status)
            if status.isdigit() and 21 <= int(status) <= 97:
                return SensorFaultError(f"the sensor stopped scanning: status {status} ({text})", status)
            return CommandError(f"{self.command}: status {status} during the stream ({text})", self.command, status)
        try:
            raw_ts, values = decode_scan(body, self._layout)
        except ChecksumError as err:
            laser._count(checksum_errors=err.bad_lines, scans_dropped=1)
            return None
        except ProtocolError as err:
            laser._count(checksum_errors=err.bad_lines, malformed=1, scans_dropped=1)
            return None
        scan = laser._make_scan(raw_ts, values, self.geometry)
        if self._last_ts is not None:
            missed = round((scan.timestamp_ms - self._last_ts) / self.period_ms) - 1
            if missed > 0:
                laser._count(scans_missed=missed)
        self._last_ts = scan.timestamp_ms
        remaining = echo[13:15]
        if self._count_limit and remaining == b"00":
            self._finished = True     # the sensor sends no more after the last of `count` scans
        return scan

    def _put(self, item: Scan | BaseException) -> None:
        with self._cond:
            if isinstance(item, Scan):
                while self.overflow == "block" and len(self._queue) >= self.maxsize and not self._stop.is_set():
                    self._cond.wait(0.1)
                if len(self._queue) >= self.maxsize:
                    self._queue.popleft()
                    self.laser._count(overflowed=1)
                self.laser._count(scans=1)
            self._queue.append(item)
            self._cond.notify_all()

    # -- the consumer side -------------------------------------------------------------------------

    def read(self, timeout: float | None = None) -> Scan:
        """The next scan (waiting up to ``timeout`` seconds; None = the laser's ``timeout_s`` plus two
        scan periods).

        Raises:
            LaserTimeoutError: no scan in time. StreamClosedError: the stream was stopped.
            DeviceGoneError: unplugged. SensorFaultError: the sensor reported a fault.
        """
        if timeout is None:
            timeout = self.laser.config.timeout_s + 2 * self.period_ms / 1000.0
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._queue:
                if self._ended or self._closed:
                    raise StreamClosedError("the scan stream is stopped")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LaserTimeoutError(f"no scan from {self.laser.port} within {timeout:g} s")
                self._cond.wait(left)
            item = self._queue.popleft()
            self._cond.notify_all()
        if isinstance(item, BaseException):
            with self._cond:
                self._queue.appendleft(item)   # every later read raises the same
            raise item
        return item

    def __iter__(self) -> Iterator[Scan]:
        try:
            while True:
                try:
                    yield self.read(None)
                except StreamClosedError:
                    return
        finally:
            if not self._entered:
                self.close()

    def __enter__(self) -> ScanStream:
        self._entered = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the stream (``QT``, discarding the scans still in flight). Never raises; safe twice."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        link = self.laser._link
        if link is not None:
            with contextlib.suppress(serial.SerialException, OSError, AttributeError):
                link.ser.cancel_read()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        self.laser._stream_ended(self)
        if link is not None and link.gone is None:
            with contextlib.suppress(LaserError):
                self.laser._command("QT", self.laser.config.timeout_s + 2 * self.period_ms / 1000.0,
                                    discard=self._prefix[:2])

    stop = close


def open(port: str | None = None, *, config: LaserConfig | None = None, timeout: float | None = None) -> Laser:
    """Open a Hokuyo laser and return the :class:`Laser` (a context manager).

    ``port``: a serial device (``/dev/ttyACM0``, ``/dev/hokuyo0``, a pty), any pyserial URL
    (``socket://host:10940`` for Ethernet models), or an emulator URL ``emu://SCENE?seed=1&...``
    (``laser_driver.emulator``; closed with the laser). None: the first port with a Hokuyo's USB
    identity (15d1:0000).

    Raises:
        DeviceNotFoundError: no port given and no Hokuyo found. Otherwise as :meth:`Laser.open`.
    """
    owned = None
    if port is None:
        found = find_ports()
        if not found:
            raise DeviceNotFoundError("no Hokuyo laser (USB 15d1:0000) found; pass the port, e.g. /dev/ttyACM0")
        port = found[0].path
    elif port.startswith("emu://"):
        from .emulator import LaserEmulator

        owned = LaserEmulator.from_url(port)
        port = owned.port
    laser = Laser(port, config)
    laser._owned = owned
    try:
        return laser.open(timeout)
    except BaseException:
        laser.close()
        raise
