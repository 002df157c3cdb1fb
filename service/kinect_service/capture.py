"""Keeping a Kinect open and streaming for the service: wait for it, stream, survive unplugs.

The capture thread opens the device (retrying once a second while there is none), starts the streams
the service wants, and hands every frame to ``on_frame``. An unplug (or a stream that stops delivering)
closes the device and starts the waiting again; streaming resumes by itself when it comes back. The
``seq`` and ``timestamp`` handed on stay monotonic across these sessions: each new session is offset to
continue where the last one ended.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import kinect_driver as kd

__all__ = ["Capture", "CapturedFrame", "device_opener"]

log = logging.getLogger(__name__)

TICKS_PER_FRAME = 2_000_000
#: these mean "no usable Kinect right now": wait and try again
_WAIT_ERRORS = (kd.DeviceNotFoundError, kd.DeviceGoneError, kd.DeviceBusyError, kd.KinectTimeoutError,
                kd.UsbAccessError, kd.ProtocolError, kd.TransferError)


@dataclass(frozen=True, eq=False)
class CapturedFrame:
    stream: str  # "depth" | "ir"
    mode: str  # "11bit" | "mm" | "10bit"
    data: np.ndarray
    seq: int  # monotonic for the service's lifetime
    timestamp: int  # device ticks, monotonic for the service's lifetime
    host_time_ns: int


def device_opener(url: str | None) -> tuple[Callable[[], kd.KinectDevice], Any]:
    """A function that opens the Kinect a ``--device`` URL names, again after every unplug, and the
    emulator it owns (or None). ``usb://`` binds to the first Kinect's serial once seen."""
    url = url or "usb://"
    if url.startswith("emu://"):
        from kinect_driver.emulator import Emulator

        emulator = Emulator.from_url(url)
        return (lambda: kd.open(backend=emulator)), emulator
    if url.startswith("emu+unix://"):
        from kinect_driver.emulator.client import EmulatorClient

        client = EmulatorClient.from_url(url)
        return (lambda: kd.open(backend=client)), client
    if not url.startswith("usb://"):
        raise ValueError(f"unknown device URL {url!r}: use usb://, usb://SERIAL, emu://SCENE?... or emu+unix:///SOCKET")
    wanted = {"serial": url[len("usb://"):].strip("/") or None}

    def opener() -> kd.KinectDevice:
        dev = kd.open(serial=wanted["serial"])
        wanted["serial"] = dev.serial  # after an unplug, wait for this same Kinect
        return dev

    return opener, None


@dataclass
class _Session:
    """Seq/timestamp offsets of one stream across device sessions."""

    next_seq: int = 0
    next_ts: int | None = None
    offset_seq: int | None = None
    offset_ts: int = 0
    totals: dict[str, int] = field(default_factory=lambda: {"frames_dropped": 0, "packets_lost": 0})

    def begin(self) -> None:
        self.offset_seq = None

    def place(self, frame: kd.Frame) -> tuple[int, int]:
        if self.offset_seq is None:
            self.offset_seq = self.next_seq - frame.seq
            self.offset_ts = 0 if self.next_ts is None else self.next_ts - frame.timestamp
        seq, ts = frame.seq + self.offset_seq, frame.timestamp + self.offset_ts
        self.next_seq, self.next_ts = seq + 1, ts + TICKS_PER_FRAME
        return seq, ts


class Capture:
    """The capture thread. ``on_frame`` runs on a stream's reader thread and must be quick."""

    RETRY_S = 1.0
    STALL_S = 3.0  # a stream delivering nothing this long is restarted with the device
    BANDWIDTH_RETRY_S = 5.0  # a stream the USB controller refused is tried again this often

    def __init__(
        self,
        open_device: Callable[[], kd.KinectDevice],
        on_frame: Callable[[CapturedFrame], None],
        *,
        depth_mode: str = "11bit",
        ir: bool = False,
        on_state: Callable[[str], None] | None = None,
    ) -> None:
        self._open_device = open_device
        self._on_frame = on_frame
        self._on_state = on_state or (lambda state: None)
        self.depth_mode = depth_mode
        self.ir = ir
        self.state = "starting"
        self.device: kd.KinectDevice | None = None
        self.serial: str | None = None
        self.model: str | None = None
        self.calibration: dict[str, Any] | None = None
        self._streams: dict[str, kd.FrameStream] = {}
        self._sessions = {"depth": _Session(), "ir": _Session()}
        self._stop = threading.Event()
        self._restart = threading.Event()
        self._gone = threading.Event()
        self._device_lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._first_open = threading.Event()
        self.last_error: str | None = None
        self.refused: dict[str, str] = {}  # stream -> why the USB controller refused it
        self.sessions = 0

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="kinect-capture", daemon=True)
        self._thread.start()

    def wait_for_device(self, timeout: float) -> bool:
        """True once a device was opened (its serial is then known)."""
        return self._first_open.wait(timeout)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._restart.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def set_mode(self, depth: str | None = None, ir: bool | None = None) -> None:
        """Change what is streamed; the streams restart on the capture thread."""
        if depth is not None:
            self.depth_mode = depth
        if ir is not None:
            self.ir = ir
        self._restart.set()

    def call(self, fn: Callable[[kd.KinectDevice], Any]) -> Any:
        """Run ``fn(device)`` with the device held; raises DeviceGoneError while disconnected."""
        with self._device_lock:
            if self.device is None:
                raise kd.DeviceGoneError("the Kinect is disconnected")
            return fn(self.device)

    def stats(self) -> dict[str, kd.StreamStats]:
        return {name: s.stats for name, s in list(self._streams.items())}

    def totals(self, stream: str) -> dict[str, int]:
        """Frames dropped and packets lost over the service's life (earlier sessions included)."""
        totals = dict(self._sessions[stream].totals)
        s = self._streams.get(stream)
        if s is not None:
            st = s.stats
            totals["frames_dropped"] += st.frames_dropped + st.frames_overwritten
            totals["packets_lost"] += st.packets_lost
        return totals

    def _set_state(self, state: str) -> None:
        if state != self.state:
            log.info("capture: %s", state)
            self.state = state
            self._on_state(state)

    # --- the capture thread ------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                device = self._open_device()
            except _WAIT_ERRORS as err:
                message = f"waiting for the Kinect: {err}"
                if message != self.last_error:
                    log.warning("%s", message)
                    self.last_error = message
                self._stop.wait(self.RETRY_S)
                continue
            self.last_error = None
            self.sessions += 1
            try:
                self._serve_device(device)
            finally:
                with self._device_lock:
                    self.device = None
                device.close()
            if not self._stop.is_set():
                self._set_state("disconnected")

    def _serve_device(self, device: kd.KinectDevice) -> None:
        with self._device_lock:
            self.device = device
            self.serial, self.model = device.serial, device.model
            self.calibration = device.calibration
        self._first_open.set()
        while not self._stop.is_set():
            self._gone.clear()
            self._restart.clear()
            try:
                self._start_streams(device)
            except _WAIT_ERRORS as err:
                log.warning("starting the streams failed: %s", err)
                self._stop_streams()
                return
            if self._streams:
                self._set_state("streaming")
            retry_at = time.monotonic() + self.BANDWIDTH_RETRY_S
            while not (self._stop.is_set() or self._restart.is_set() or self._gone.is_set()):
                self._restart.wait(0.2)
                if self.refused and time.monotonic() >= retry_at:  # bandwidth may have been freed
                    retry_at = time.monotonic() + self.BANDWIDTH_RETRY_S
                    try:
                        self._start_streams(device)
                    except _WAIT_ERRORS as err:
                        log.warning("starting the streams failed: %s", err)
                        break
                    if self._streams:
                        self._set_state("streaming")
            self._stop_streams()
            if self._gone.is_set():
                return

    def _start_streams(self, device: kd.KinectDevice) -> None:
        """Start every wanted stream not running yet; one the USB controller has no bandwidth for is
        left out (in ``refused``, retried every BANDWIDTH_RETRY_S) while the others run."""
        wanted = {"depth": True, "ir": self.ir}
        for name, on in wanted.items():
            if not on or name in self._streams:
                continue
            try:
                stream = device.start_depth(self.depth_mode) if name == "depth" else device.start_ir()
            except kd.UsbBandwidthError as err:
                if self.refused.get(name) != str(err):
                    log.error("%s stream: %s", name, err)
                self.refused[name] = str(err)
                continue
            self.refused.pop(name, None)
            self._streams[name] = stream
            self._sessions[name].begin()
            threading.Thread(target=self._read, args=(name, stream), name=f"kinect-read-{name}", daemon=True).start()

    def _stop_streams(self) -> None:
        self.refused.clear()
        for name, stream in list(self._streams.items()):
            st = stream.stats
            totals = self._sessions[name].totals
            totals["frames_dropped"] += st.frames_dropped + st.frames_overwritten
            totals["packets_lost"] += st.packets_lost
            stream.stop()
        self._streams.clear()

    def _read(self, name: str, stream: kd.FrameStream) -> None:
        session = self._sessions[name]
        try:
            for frame in stream.frames(timeout=self.STALL_S):
                seq, ts = session.place(frame)
                self._on_frame(CapturedFrame(name, frame.mode, frame.data, seq, ts, frame.host_time_ns))
        except kd.DeviceGoneError:
            self._gone.set()
        except kd.KinectTimeoutError:
            log.warning("the %s stream delivered nothing for %.0f s: reopening the Kinect", name, self.STALL_S)
            self._gone.set()
        except Exception:
            log.exception("the %s reader failed", name)
            self._gone.set()
