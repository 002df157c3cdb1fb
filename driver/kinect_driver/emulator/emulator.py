"""The :class:`Emulator`: a Kinect v1 at the USB level, assembled from the parts of this package."""

from __future__ import annotations

import functools
import hashlib
import math
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .audio import AudioFunction, synthetic_firmware
from .backend import EmuBackend
from .bus import Bus, UsbDevice, UsbFail
from .camera import CameraFunction
from .constants import LIBUSB_ERROR_PIPE, MODELS
from .controller import HostController
from .depthmodel import RAW_NONE_10, RAW_NONE_11, Calibration
from .descriptors import audio_spec, camera_spec, hub_spec, motor_spec
from .faults import Faults
from .history import History, SentFrame
from .motor import MotorFunction, MotorTruth, Servo
from .packetizer import MODES
from .renderproc import RenderWorker
from .scenes import Scene, SensorState, Truth, make_scene
from .url import parse_url
from .wire import Wire

K4W_CAMERA_SERIAL = "0000000000000000"
RE_ENUMERATE_S = 0.3


class _Hub:
    """The Kinect's internal hub: standard requests only."""

    def control(self, *args: Any) -> bytes | int:
        raise UsbFail(LIBUSB_ERROR_PIPE, "the hub takes no vendor requests")

    def reset(self) -> None:
        pass


def device_serial(seed: int, role: str) -> str:
    """16 upper-case hex characters, stable for a seed (camera serials look like "A00366A08793039A")."""
    digest = hashlib.sha256(f"kinect-emulator/serial/{role}/{seed}".encode()).hexdigest().upper()
    return "A" + digest[:15]


def to_mode_bits(raw11: np.ndarray, mode: str) -> np.ndarray:
    """A scene's 11-bit depth in the wire mode's code space (10-bit: halved, 1023 = none)."""
    if mode == "10bit":
        return np.where(raw11 == RAW_NONE_11, RAW_NONE_10, raw11 >> 1).astype(np.uint16)
    return raw11


@functools.lru_cache(maxsize=8)
def _scene_for(scene: str, seed: int, params: tuple[tuple[str, Any], ...], file_id: tuple[int, int] | None) -> Scene:
    return make_scene(scene, seed, dict(params))


def _file_id(scene: str) -> tuple[int, int] | None:
    """(mtime_ns, size) of a scene file, so that an edited file is not served from the cache."""
    if "/" not in scene and not scene.endswith(".json"):
        return None
    try:
        st = Path(scene).stat()
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def frame_for(scene: str, seed: int, stream: str, mode: str, k: int,
              scene_params: Mapping[str, Any] | None = None, *, sensor: SensorState | None = None) -> np.ndarray:
    """The raw frame the emulator sends as frame k of a stream: a pure function of its arguments.

    ``mode`` is "11bit" or "10bit" for depth, "ir" for IR. ``scene`` is a built-in name or a scene
    file path. ``sensor`` is the state the frame was rendered from (``SentFrame.sensor``); None means
    the scene's initial state, which is what an emulator sends as long as nobody moves the motor or
    the robot. Another process recomputes what an emulator sent for ``Frame.timestamp`` ts with
    ``k = (ts - T0[stream]) // 2_000_000``
    (:data:`~kinect_driver.emulator.packetizer.T0`, :func:`~kinect_driver.emulator.packetizer.frame_index`).
    """
    built = _scene_for(scene, seed, tuple(sorted((scene_params or {}).items())), _file_id(scene))
    return _render(built, Calibration.for_seed(seed), stream, mode, k, sensor)


def _render(scene: Scene, calibration: Calibration, stream: str, mode: str, k: int,
            sensor: SensorState | None = None) -> np.ndarray:
    if MODES[mode].stream != stream:
        raise ValueError(f"mode {mode!r} is not a mode of stream {stream!r}")
    raw = scene.render(stream, k, calibration, sensor)
    expected = MODES[mode].shape
    if raw.shape != expected or raw.dtype != np.uint16:
        raise ValueError(f"scene {scene.name!r} rendered {raw.dtype}{raw.shape} for {stream}, expected uint16{expected}")
    return to_mode_bits(raw, mode)


class Emulator:
    """A Kinect v1 in software, plugged in under pyusb as a backend.

    Args:
        scene: a built-in scene name ("pattern", "replay", "empty_room", "walk", "crossing", "chase"),
            the path of a scene file (docs/scenes.md), or a :class:`~kinect_driver.emulator.scenes.Scene`.
        seed: seeds the scene, the calibration profile, serial numbers and motor noise.
        model: "1414" (camera + motor + audio), "1473" (camera with another bcdDevice, no motor
            device, audio), "k4w" (camera 0x02BF with alt setting 1, audio 0x02BE -> 0x02C3).
        pace: "unpaced" (as fast as transfers come, nothing lost) or "realtime" (8000 microframes/s;
            packets with no transfer queued are lost).
        faults: wire faults (:class:`Faults`).
        kernel_driver: the camera's interface 0 starts bound to a kernel driver (gspca_kinect).
        access: "ok", or "denied" to make opening any device fail with EACCES (no udev rules).
        provide_firmware: offer ``backend.firmware_image``.
        scene_params: parameters of the scene (replay: ``dir``, ``scale``).
        controller: the USB host controller it is plugged into; give several emulators the same
            :class:`HostController` to put them on one controller (a second Kinect then gets only one
            stream's worth of isochronous bandwidth). Default: a controller of its own.

    Raises:
        ValueError: an argument out of range, an unknown scene or model; a bad scene file raises
            :class:`~kinect_driver.emulator.scene.SceneError` (a ValueError) naming the field.
    """

    def __init__(self, scene: str | Scene = "pattern", seed: int = 1, model: str = "1414", pace: str = "unpaced",
                 faults: Faults | None = None, *, kernel_driver: bool = True, access: str = "ok",
                 provide_firmware: bool = True, scene_params: Mapping[str, Any] | None = None,
                 controller: HostController | None = None) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        if model not in MODELS:
            raise ValueError(f"model must be one of {list(MODELS)}, got {model!r}")
        if pace not in ("realtime", "unpaced"):
            raise ValueError(f"pace must be 'realtime' or 'unpaced', got {pace!r}")
        if access not in ("ok", "denied"):
            raise ValueError(f"access must be 'ok' or 'denied', got {access!r}")
        faults = Faults() if faults is None else faults
        if not isinstance(faults, Faults):
            raise ValueError(f"faults must be a Faults, got {type(faults).__name__}")
        self.model = model
        self.seed = seed
        self.pace = pace
        self.faults = faults
        self._created = time.monotonic()
        self._scene = scene if isinstance(scene, Scene) else make_scene(scene, seed, scene_params)
        if isinstance(scene, Scene) and scene_params:
            raise ValueError("scene_params apply to a scene named by string only")
        self._calibration = Calibration.for_seed(seed)
        # Expensive scenes render one frame ahead in a worker process at realtime pace (renderproc.py).
        self._ahead = RenderWorker(self._scene, self._calibration) \
            if self._scene.render_ahead and pace == "realtime" else None
        self._camera_serial = device_serial(seed, "camera") if model == "1414" else K4W_CAMERA_SERIAL
        self._audio_serial = device_serial(seed, "audio")
        self._kernel_driver = bool(kernel_driver)
        self._lock = threading.RLock()
        self._closed = False
        self._plugged = False
        self._epoch = 0
        self._devices: dict[str, UsbDevice] = {}
        self._bus = Bus(number=1)
        self._history = History()
        initial = self._scene.initial_sensor
        self._servo = Servo(seed, alt_led=model != "1414", angle_deg=initial.tilt_deg)
        self._robot_pose = tuple(float(v) for v in initial.robot_pose)
        if controller is not None and not isinstance(controller, HostController):
            raise ValueError(f"controller must be a HostController, got {type(controller).__name__}")
        self.controller = controller if controller is not None else HostController()
        self.backend = EmuBackend(self, access, synthetic_firmware() if provide_firmware else None)
        self._wire = Wire(pace=pace, faults=faults, render=self._render, history=self._history, ctx=self.backend.ctx,
                          sensor=self.sensor_state)
        self._camera = CameraFunction(model, self._calibration, self._wire, seed)
        self._motor = MotorFunction(self._servo) if model == "1414" else None
        self._audio = AudioFunction(model, self._servo, self._audio_executed)
        self._hub = _Hub()
        self._plug()
        if faults.unplug_at_s is not None:
            self._wire.schedule(faults.unplug_at_s, self.unplug)
        if faults.replug_at_s is not None:
            self._wire.schedule(faults.replug_at_s, self.replug)

    @classmethod
    def from_url(cls, url: str) -> Emulator:
        """Build from an ``emu://`` URL (see :mod:`kinect_driver.emulator.url`; URL pace defaults to realtime)."""
        return cls(**parse_url(url).kwargs())

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("plugged" if self._plugged else "unplugged")
        return f"<Emulator {self.model} {self._scene.name} seed={self.seed} {self.pace} {state}>"

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- identity ------------------------------------------------------------------------------

    @property
    def serial(self) -> str:
        """The Kinect's serial: the camera's for a 1414, the audio device's for 1473/K4W (whose
        cameras report "0000000000000000")."""
        return self._camera_serial if self.model == "1414" else self._audio_serial

    @property
    def calibration(self) -> dict[str, Any]:
        """The calibration profile the camera reports, as a JSON-serialisable dict."""
        return self._calibration.as_dict(self.model)

    @property
    def scene(self) -> Scene:
        """The scene being rendered."""
        return self._scene

    # -- plugging ------------------------------------------------------------------------------

    @property
    def plugged(self) -> bool:
        return self._plugged

    @property
    def epoch(self) -> int:
        """Plug epoch: 0 at creation, +1 per replug."""
        return self._epoch

    def _kernel_drivers(self, dev: UsbDevice) -> set[int]:
        """Interfaces of a device that a kernel driver binds (the hub's; the camera's if enabled)."""
        if dev.spec.role == "hub" or (dev.spec.role == "camera" and self._kernel_driver):
            return {0}
        return set()

    def _enumerate(self, spec: Any, function: Any, port: int, parent: UsbDevice | None) -> UsbDevice:
        ports = (1,) if parent is None else (1, port)
        dev = UsbDevice(spec, self._bus.number, self._bus.allocate_address(), ports[-1], ports, parent, function)
        dev.kernel_bound = self._kernel_drivers(dev)
        self._bus.add(dev)
        return dev

    def _plug(self) -> None:
        with self._lock:
            hub = self._enumerate(hub_spec(self.model), self._hub, 1, None)
            camera = self._enumerate(camera_spec(self.model).with_serial(self._camera_serial), self._camera, 1, hub)
            self._devices = {"hub": hub, "camera": camera}
            if self._motor is not None:
                self._devices["motor"] = self._enumerate(motor_spec(), self._motor, 2, hub)
            self._audio.enumerate(firmware=False)
            self._devices["audio"] = self._enumerate(
                audio_spec(self.model, firmware=False).with_serial(self._audio_serial), self._audio, 3, hub)
            self._plugged = True

    def unplug(self) -> None:
        """Pull the cable: every device leaves the bus, submitted transfers complete with NO_DEVICE,
        later calls on open handles fail with ENODEV. No-op when already unplugged."""
        with self._lock:
            if not self._plugged:
                return
            self._plugged = False
            for dev in self._bus.devices():
                self._bus.remove(dev)
            self._camera.power_off()
            self._audio.power_off()
            self._wire.unplug()

    def replug(self) -> None:
        """Plug it back: a new plug epoch, new device addresses, power-on state everywhere (the
        camera's kernel driver bound again, the audio device back in its bootloader). No-op when
        plugged or closed."""
        with self._lock:
            if self._plugged or self._closed:
                return
            self._epoch += 1
            self._servo.power_on()
            self._wire.replug(self._epoch)
            self._plug()

    def _audio_executed(self, delay_s: float) -> None:
        # Called with the audio function's lock held: takes no emulator lock (lock order).
        dev = self._devices.get("audio")
        self._wire.schedule(delay_s, lambda: self._audio_disconnect(dev))

    def _audio_disconnect(self, dev: UsbDevice | None) -> None:
        """Firmware started: the bootloader leaves the bus, the firmware enumerates 0.3 s later.
        Only the first request per enumeration acts."""
        with self._lock:
            if dev is None or self._devices.get("audio") is not dev or not dev.alive or not self._plugged:
                return
            self._bus.remove(dev)
            self._audio.disconnect()
            epoch = self._epoch
        self._wire.schedule(RE_ENUMERATE_S, lambda: self._audio_reenumerate(epoch))

    def _audio_reenumerate(self, epoch: int) -> None:
        with self._lock:
            if epoch != self._epoch or not self._plugged or self._closed:
                return
            self._audio.enumerate(firmware=True)
            spec = audio_spec(self.model, firmware=True).with_serial(self._audio_serial)
            self._devices["audio"] = self._enumerate(spec, self._audio, 3, self._devices["hub"])

    # -- what was sent -------------------------------------------------------------------------

    def _render(self, stream: str, mode: str, k: int, sensor: object = None) -> np.ndarray:
        if self._ahead is not None and threading.current_thread() is self._wire.thread:
            raw = self._ahead.get(stream, k, sensor)
            if raw is not None:
                return to_mode_bits(raw, mode) if stream == "depth" else raw
        return _render(self._scene, self._calibration, stream, mode, k, sensor)  # type: ignore[arg-type]

    def sensor_state(self) -> SensorState:
        """The sensor's state now: the motor's true angle (to 0.01°) and the robot pose. Each frame
        records the state it was rendered from when it starts (``SentFrame.sensor``)."""
        return SensorState(round(self._servo.angle(), 2), self._robot_pose)  # type: ignore[arg-type]

    def set_robot_pose(self, x_m: float, y_m: float, yaw_deg: float) -> None:
        """Move the robot base (scene world frame: metres, degrees counter-clockwise from +x); frames
        started from now on are rendered from there. Scenes without a world ignore it."""
        pose = (float(x_m), float(y_m), float(yaw_deg))
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f"robot pose must be finite numbers, got {pose!r}")
        self._robot_pose = pose

    def sent(self, stream: str, timestamp: int) -> np.ndarray:
        """The raw frame sent with this 64-bit device timestamp: depth (480, 640) uint16 (11-bit, 2047 =
        none; or 10-bit, 1023 = none, in 10-bit mode), IR (488, 640) 10-bit.

        Raises:
            KeyError: no frame of that stream carried this timestamp (within the history kept).
        """
        record = self._history.find(stream, timestamp)
        if record is None:
            raise KeyError(f"no {stream} frame was sent with timestamp {timestamp}")
        return self._render(stream, record.mode, record.k, record.sensor)

    def history(self, stream: str) -> list[SentFrame]:
        """Frames started on a stream, oldest first (at least the last 10 000)."""
        return self._history.list(stream)

    def truth(self, timestamp: int) -> Truth:
        """Ground truth of the scene for the depth frame with this timestamp: ``.labels`` (480x640
        int32, 0 = nothing, else an object id; pixels without a reading keep the label of the surface
        there) and ``.objects`` (:class:`~kinect_driver.emulator.scenes.TruthObject`).

        Raises:
            KeyError: no depth frame carried this timestamp (within the history kept).
        """
        record = self._history.find("depth", timestamp)
        if record is None:
            raise KeyError(f"no depth frame was sent with timestamp {timestamp}")
        return self._scene.truth(record.k, record.sensor, self._calibration)

    def stats(self, stream: str) -> dict[str, int]:
        """Wire counters of a stream: frames_sent, packets_sent, packets_lost_no_transfer, packets_faulted."""
        if stream not in ("depth", "ir"):
            raise ValueError(f"unknown stream {stream!r}; expected 'depth' or 'ir'")
        return self._wire.stats(stream)

    # -- camera and motor, for tests -----------------------------------------------------------

    def inject_command_fault(self, kind: str, count: int = 1) -> None:
        """Make the camera's reply to the next ``count`` commands faulty. Kinds: "drop" (no reply),
        "late" (ready only after 1.5 s; it stays queued ahead of later replies), "bad_magic",
        "wrong_tag", "wrong_cmd", "bad_length" (len field one word too long), "short" (last 2 payload
        bytes missing, len consistent), "len512" (first poll returns 512 garbage bytes), "nack"
        (status word 13 NOT_READY; the command is not executed). Except "nack", the command itself
        takes effect: only its reply is damaged."""
        self._camera.inject(kind, count)

    @property
    def registers(self) -> dict[int, int]:
        """A copy of the camera's register file."""
        with self._camera._lock:
            return dict(self._camera.registers)

    @property
    def command_log(self) -> list[tuple[int | None, int | None, bytes]]:
        """Every camera command received: (opcode, tag, payload bytes); None, None for a runt."""
        with self._camera._lock:
            return list(self._camera.command_log)

    def tilt_state(self) -> MotorTruth:
        """The motor's true state: angle_deg, target_deg, status, led (and codes, accelerometer)."""
        return self._servo.truth()

    @property
    def audio_firmware_running(self) -> bool:
        """True once the uploaded audio firmware runs (the re-enumerated device is on the bus)."""
        return self._audio.firmware and self._audio.alive

    # -- resources -----------------------------------------------------------------------------

    def cpu_seconds(self) -> float:
        """CPU seconds used by the emulator's own thread (wire: pacing, rendering, packing, copying).
        The render worker of rendered worlds at realtime pace is another process: see
        :meth:`render_cpu_seconds`."""
        return self._wire.cpu_seconds()

    def libusb_cpu_seconds(self) -> float:
        """CPU seconds the emulated libusb calls (submit, event handling; not the callbacks they run)
        used on the driver's threads: what libusb's C and the kernel would do on real hardware."""
        return self.backend.iso_lib.caller_cpu_seconds()

    def render_cpu_seconds(self) -> float:
        """CPU seconds of the render worker process (0 when there is none: pattern, replay, unpaced)."""
        return self._ahead.cpu_seconds if self._ahead is not None else 0.0

    def close(self) -> None:
        """Stop the emulator's thread; devices go away. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.unplug()
        self._wire.close()
        if self._ahead is not None:
            self._ahead.close()
