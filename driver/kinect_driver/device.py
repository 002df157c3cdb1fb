"""The public API: find Kinects, open one, tilt it, stream depth and IR.

::

    import kinect_driver as kd
    with kd.open() as dev:                       # or kd.open("emu://pattern"), kd.open(serial=...)
        dev.set_tilt(10.0)
        with dev.start_depth("mm") as depth:
            frame = depth.read(timeout=1.0)
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import usb.core
import usb.util

from . import ids
from .camera import CameraControl
from .depth import Calibration
from .errors import (
    DeviceGoneError,
    DeviceNotFoundError,
    KinectError,
    MotorUnavailableError,
    UsbAccessError,
)
from .firmware import find_firmware, interface_count, keep_alive_led, upload_firmware, wait_for_audio
from .motor import AudioMotor, Motor, MotorDevice1414, TiltState, check_tilt
from .protocol import DEPTH_10BIT, DEPTH_11BIT, IR_10BIT, StreamMode
from .stream import FrameStream
from .usb import UsbDevice, find_devices, load_backend, read_string, sibling

__all__ = ["DeviceInfo", "KinectDevice", "list_devices", "open"]

log = logging.getLogger(__name__)

ZERO_SERIAL = "0000000000000000"  # what 1473 and K4W cameras report; their audio device's serial names them
DEPTH_MODES = {"11bit": DEPTH_11BIT, "mm": DEPTH_11BIT, "10bit": DEPTH_10BIT}


@dataclass(frozen=True)
class DeviceInfo:
    """One attached Kinect, as :func:`list_devices` finds it."""

    serial: str | None  # None when the device could not be opened to read it (see ``problem``)
    model: str  # "1414" | "1473" | "k4w"
    bus: int | None
    address: int | None
    problem: str | None = None


def _pyusb_backend(backend: Any) -> tuple[Any, Any]:
    """(pyusb backend, the Emulator it came from or None). ``backend`` may be an Emulator."""
    if backend is None:
        return load_backend(), None
    inner = getattr(backend, "backend", None)
    if inner is not None and hasattr(inner, "enumerate_devices"):
        return inner, backend
    return backend, None


def model_of(camera: usb.core.Device) -> str:
    """libfreenect's rule (§1.4): 0x02BF is a K4W; a 0x02AE with bcdDevice 0x010B a 1414; else a 1473."""
    if camera.idProduct == ids.K4W_CAMERA_PID:
        return "k4w"
    return "1414" if camera.bcdDevice == ids.MODEL_1414_CAMERA_BCD else "1473"


def _serial_of(camera: usb.core.Device, backend: Any) -> str:
    try:
        serial = read_string(camera, camera.iSerialNumber, "camera serial") or ""
    finally:
        usb.util.dispose_resources(camera)
    if serial.strip("0") == "" and len(serial) == len(ZERO_SERIAL):
        audio = sibling(camera, ids.AUDIO_PIDS, backend)
        if audio is not None:
            try:
                serial = read_string(audio, audio.iSerialNumber, "audio serial") or serial
            finally:
                usb.util.dispose_resources(audio)
    return serial


def list_devices(backend: Any = None) -> list[DeviceInfo]:
    """Every attached Kinect camera. Devices that cannot be opened are listed with ``problem`` set."""
    pyusb_backend, _ = _pyusb_backend(backend)
    found = []
    for camera in find_devices(pyusb_backend, ids.CAMERA_PIDS):
        model = model_of(camera)
        try:
            found.append(DeviceInfo(_serial_of(camera, pyusb_backend), model, camera.bus, camera.address))
        except KinectError as err:
            found.append(DeviceInfo(None, model, camera.bus, camera.address, problem=str(err)))
    return found


def open(
    url: str | None = None,
    *,
    serial: str | None = None,
    backend: Any = None,
    firmware: Any = None,
    motor: bool = True,
) -> KinectDevice:
    """Open a Kinect: the first one, the one with ``serial``, or the one a URL names.

    ``url`` is ``usb://`` (the first Kinect), ``usb://SERIAL``, or an ``emu://`` URL (an emulated
    Kinect the device then owns and closes). ``backend`` is any pyusb backend, or an ``Emulator``.
    ``firmware`` (path or bytes) is the audio firmware models 1473/K4W need for tilt and LED.
    With ``motor=False`` the motor/audio devices are left alone.
    """
    owned = None
    if url is not None:
        parts = urlsplit(url)
        if parts.scheme == "emu":
            from .emulator import Emulator  # only for emulated devices

            owned = backend = Emulator.from_url(url)
        elif parts.scheme == "emu+unix":
            from .emulator.client import EmulatorClient  # an emulator in another process

            owned = backend = EmulatorClient.from_url(url)
        elif parts.scheme == "usb":
            serial = (parts.netloc + parts.path).strip("/") or serial
        else:
            raise ValueError(f"unknown device URL {url!r}: use usb://, usb://SERIAL, emu://SCENE?... or emu+unix:///SOCKET")
    try:
        return KinectDevice._open(backend, serial=serial, firmware=firmware, motor=motor, owned=owned)
    except BaseException:
        if owned is not None:
            owned.close()
        raise


class KinectDevice:
    """An opened Kinect. Use as a context manager; ``close()`` is safe twice and after an unplug."""

    def __init__(self) -> None:  # use kinect_driver.open()
        self.serial: str = ""
        self.model: str = ""
        self.depth_calibration: Calibration = Calibration()
        self.camera: CameraControl | None = None
        self._camera_usb: UsbDevice | None = None
        self._motor: Motor | None = None
        self._motor_error: BaseException | None = None
        self._backend: Any = None
        self._owned: Any = None
        self._streams: dict[str, FrameStream] = {}
        self._lock = threading.Lock()
        self._closed = False

    # --- opening -----------------------------------------------------------------------------------
    @classmethod
    def _open(cls, backend: Any, *, serial: str | None, firmware: Any, motor: bool, owned: Any) -> KinectDevice:
        pyusb_backend, _ = _pyusb_backend(backend)
        self = cls()
        self._backend, self._owned = pyusb_backend, owned
        cameras = find_devices(pyusb_backend, ids.CAMERA_PIDS)
        if not cameras:
            raise DeviceNotFoundError(
                "no Kinect v1 camera found on USB (is it plugged in, and powered by its own adapter?)"
            )
        chosen, seen = None, []
        access_error: KinectError | None = None
        for camera in cameras:
            try:
                camera_serial = _serial_of(camera, pyusb_backend)
            except UsbAccessError as err:
                access_error = access_error or err
                continue
            seen.append(camera_serial)
            if serial is None or camera_serial == serial:
                chosen = camera
                self.serial = camera_serial
                break
        if chosen is None:
            if access_error is not None and not seen:
                raise access_error
            raise DeviceNotFoundError(f"no Kinect with serial {serial!r}; found {', '.join(seen) or 'none'}")
        self.model = model_of(chosen)
        try:
            self._open_camera(chosen)
            if motor:
                self._open_motor(chosen, firmware)
        except BaseException:
            self.close()
            raise
        return self

    def _open_camera(self, camera: usb.core.Device) -> None:
        if self.model != "1414":
            self._keep_alive(camera)
        alt = 1 if self.model == "k4w" else None  # the K4W camera streams on alternate setting 1 (§1.3)
        self._camera_usb = UsbDevice(camera, "camera", alt_setting=alt).open()
        self.camera = CameraControl(self._camera_usb, self.model)
        self.depth_calibration = self.camera.read_calibration()

    def _keep_alive(self, camera: usb.core.Device) -> None:
        audio = sibling(camera, ids.AUDIO_PIDS, self._backend)
        if audio is None:
            return
        try:
            with UsbDevice(audio, "audio device").open() as handle:
                keep_alive_led(handle)
        except KinectError as err:
            log.warning("keep-alive LED to the audio device failed: %s", err)

    def _open_motor(self, camera: usb.core.Device, firmware: Any) -> None:
        try:
            if self.model == "1414":
                device = sibling(camera, {ids.MOTOR_PID}, self._backend)
                if device is None:
                    raise MotorUnavailableError("this 1414 has no motor device on USB (0x02B0)")
                self._motor = MotorDevice1414(UsbDevice(device, "motor device").open())
            else:
                self._motor = self._open_audio_motor(camera, firmware)
        except KinectError as err:
            if isinstance(err, MotorUnavailableError):
                self._motor_error = err
            else:
                self._motor_error = MotorUnavailableError(f"motor control unavailable: {err}")
                self._motor_error.__cause__ = err
            log.info("%s", self._motor_error)

    def _open_audio_motor(self, camera: usb.core.Device, firmware: Any) -> AudioMotor:
        audio = sibling(camera, ids.AUDIO_PIDS, self._backend)
        if audio is None:
            raise MotorUnavailableError(f"model {self.model}: no audio device found, so no motor control")
        audio_serial = read_string(audio, audio.iSerialNumber, "audio serial") or ""
        if interface_count(audio) < 2:
            image = find_firmware(firmware, self._backend)
            with UsbDevice(audio, "audio device").open() as handle:
                upload_firmware(handle, image)
            audio = wait_for_audio(self._backend, audio_serial, ids.AUDIO_PIDS)
        if audio.idProduct == ids.AUDIO_PID_NO_MOTOR:
            raise MotorUnavailableError("this Kinect for Windows runs the beta-SDK audio firmware, which has no motor control")
        return AudioMotor(UsbDevice(audio, "audio device").open(), self.model)

    # --- motor -------------------------------------------------------------------------------------
    def _require_motor(self) -> Motor:
        if self._motor is None:
            if self._motor_error is not None:
                raise self._motor_error
            raise MotorUnavailableError("the device was opened with motor=False")
        return self._motor

    def set_tilt(self, degrees: float) -> None:
        """Tilt to ``degrees`` relative to the horizon (-27..+27); returns when the command is accepted."""
        degrees = check_tilt(degrees)
        self._require_motor().set_tilt(degrees)

    def set_led(self, color: str) -> None:
        """LED: off, green, red, yellow, blink_green, blink_red_yellow (1473/K4W lack the last two and yellow)."""
        self._require_motor().set_led(color)

    def get_tilt_state(self) -> TiltState:
        return self._require_motor().get_tilt_state()

    # --- streams -----------------------------------------------------------------------------------
    @property
    def calibration(self) -> dict[str, Any]:
        """Zero-plane and registration parameters and intrinsics, JSON-serialisable."""
        return self.depth_calibration.to_dict()

    def start_depth(
        self,
        mode: str = "11bit",
        *,
        incomplete: str = "drop",
        queue_size: int = 4,
        transfers: int | None = None,
        packets_per_transfer: int | None = None,
    ) -> FrameStream:
        """Start depth: ``"11bit"`` raw disparity, ``"mm"`` millimetres, ``"10bit"`` (experimental).

        ``incomplete``: ``"drop"`` (default) or ``"mark"``. ``queue_size``: frames waiting for ``read()``
        before the oldest is dropped. ``transfers`` × ``packets_per_transfer``: isochronous packets kept
        in flight (default per OS, :func:`kinect_driver.iso.default_transfer_counts`).
        """
        if mode not in DEPTH_MODES:
            raise ValueError(f"unknown depth mode {mode!r}; choose one of {', '.join(DEPTH_MODES)}")
        return self._start(DEPTH_MODES[mode], mode, incomplete, queue_size, transfers, packets_per_transfer)

    def start_ir(
        self,
        *,
        incomplete: str = "drop",
        queue_size: int = 4,
        transfers: int | None = None,
        packets_per_transfer: int | None = None,
    ) -> FrameStream:
        """Start 10-bit IR, 640x488. Options as :meth:`start_depth`."""
        return self._start(IR_10BIT, "10bit", incomplete, queue_size, transfers, packets_per_transfer)

    def _start(
        self,
        mode: StreamMode,
        output: str,
        incomplete: str,
        queue_size: int,
        transfers: int | None,
        packets: int | None,
    ) -> FrameStream:
        with self._lock:
            if self._closed or self.camera is None or self._camera_usb is None:
                raise KinectError("the device is closed")
            if mode.stream in self._streams:
                raise KinectError(f"the {mode.stream} stream is already running; stop it first")
            control = self.camera
            stream = FrameStream(
                mode=mode,
                output=output,
                backend=self._backend,
                handle=self._camera_usb.libusb_handle,
                packet_size=self._packet_size(mode),
                calibration=self.depth_calibration,
                start_device=lambda: control.start_stream(mode),
                stop_device=lambda: None if self._camera_usb.gone else control.stop_stream(mode),
                on_stopped=self._stream_stopped,
                incomplete=incomplete,
                queue_size=queue_size,
                transfers=transfers,
                packets_per_transfer=packets,
            )
            self._streams[mode.stream] = stream
        try:
            return stream.start()
        except BaseException:
            with self._lock:
                self._streams.pop(mode.stream, None)
            raise

    def _packet_size(self, mode: StreamMode) -> int:
        device = self._camera_usb.device
        alt = 1 if self.model == "k4w" else 0
        try:
            interface = device.get_active_configuration()[(0, alt)]
        except (usb.core.USBError, KeyError, IndexError) as err:
            raise DeviceGoneError("cannot read the camera's endpoint descriptors") from err
        endpoint = usb.util.find_descriptor(interface, bEndpointAddress=mode.endpoint)
        if endpoint is None:
            raise KinectError(f"the camera has no endpoint {mode.endpoint:#04x}")
        raw = endpoint.wMaxPacketSize
        size = (raw & 0x7FF) * (1 + ((raw >> 11) & 3))  # high-bandwidth: bits 11-12 = extra transactions
        if size < mode.max_packet_size:
            raise KinectError(
                f"endpoint {mode.endpoint:#04x} offers {size}-byte packets; {mode.name} needs {mode.max_packet_size}"
            )
        return size

    def _stream_stopped(self, stream: FrameStream) -> None:
        with self._lock:
            if self._streams.get(stream.stream) is stream:
                del self._streams[stream.stream]

    # --- closing -----------------------------------------------------------------------------------
    @property
    def gone(self) -> bool:
        """True once the camera was found unplugged."""
        return bool(self._camera_usb and self._camera_usb.gone)

    def close(self) -> None:
        """Stop streams, release every interface. Never raises; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            streams = list(self._streams.values())
        for stream in streams:
            stream.stop()
        for closer in (self._motor, self._camera_usb):
            if closer is not None:
                try:
                    closer.close()
                except Exception:
                    log.debug("close failed", exc_info=True)
        if self._owned is not None:
            try:
                self._owned.close()
            except Exception:
                log.debug("closing the emulator failed", exc_info=True)

    def __enter__(self) -> KinectDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<KinectDevice {self.model} serial={self.serial!r}{' closed' if self._closed else ''}>"
