"""Audio-device firmware for models 1473 and Kinect for Windows, which have no motor device.

Their tilt, LED and accelerometer answer only once the audio device runs its firmware: the driver
uploads ``audios.bin`` to the bootloader, the device re-enumerates, and commands go to it
(``reference/kinect-v1-usb.md`` §1.5–1.6). The firmware is Microsoft's and cannot be shipped; it is
looked for where libfreenect looks (``fwfetcher.py`` extracts it from an Xbox 360 system update).
"""

from __future__ import annotations

import contextlib
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import usb.core
import usb.util

from .errors import DeviceGoneError, FirmwareMissingError, KinectError, KinectTimeoutError
from .motor import AUDIO_MAGIC, AUDIO_OUT, read_audio_status
from .usb import UsbDevice, find_devices, read_string

__all__ = [
    "FirmwareHeader",
    "find_firmware",
    "interface_count",
    "keep_alive_led",
    "parse_firmware",
    "upload_firmware",
    "wait_for_audio",
]

FIRMWARE_MAGIC = 0xCA77F00D
_HEADER = struct.Struct("<IHHHHIII")
PAGE_SIZE = 0x4000
WRITE_CHUNK = 512
CMD_WRITE_BLOCK, CMD_EXECUTE = 0x03, 0x04
KEEP_ALIVE_GREEN = 3  # the audio firmware's "solid green"


@dataclass(frozen=True)
class FirmwareHeader:
    version: str
    base: int
    size: int
    entry: int


def parse_firmware(image: bytes) -> FirmwareHeader:
    """Validate an audios.bin image by its 24-byte header; ValueError naming the problem."""
    if len(image) < _HEADER.size:
        raise ValueError(f"firmware image of {len(image)} bytes is shorter than its header")
    magic, minor, major, release, patch, base, size, entry = _HEADER.unpack_from(image)
    if magic != FIRMWARE_MAGIC:
        raise ValueError(f"firmware magic {magic:#010x} is not {FIRMWARE_MAGIC:#010x} (not an audios.bin)")
    if not _HEADER.size <= size <= len(image):
        raise ValueError(f"firmware header declares {size} bytes but the image has {len(image)}")
    if not base <= entry < base + size:
        raise ValueError(f"firmware entry point {entry:#x} lies outside [{base:#x}, {base + size:#x})")
    return FirmwareHeader(f"{major}.{minor}.{release}.{patch}", base, size, entry)


def firmware_search_paths() -> list[Path]:
    """Where audios.bin is looked for, in order (libfreenect's list, after kinectd's own variable)."""
    paths = []
    if os.environ.get("KINECTD_FIRMWARE"):
        paths.append(Path(os.environ["KINECTD_FIRMWARE"]))
    if os.environ.get("LIBFREENECT_FIRMWARE_PATH"):
        paths.append(Path(os.environ["LIBFREENECT_FIRMWARE_PATH"]) / "audios.bin")
    paths += [
        Path("audios.bin"),
        Path.home() / ".libfreenect" / "audios.bin",
        Path("/usr/local/share/libfreenect/audios.bin"),
        Path("/usr/share/libfreenect/audios.bin"),
    ]
    return paths


def find_firmware(explicit: str | os.PathLike | bytes | None, backend: Any) -> bytes:
    """The firmware image: ``explicit`` (bytes or path), else the search paths, else the backend's own
    (an emulated device supplies a synthetic image). Raises :class:`FirmwareMissingError`."""
    if isinstance(explicit, bytes | bytearray):
        return bytes(explicit)
    candidates = [Path(explicit)] if explicit is not None else firmware_search_paths()
    for path in candidates:
        if path.is_file():
            return path.read_bytes()
    image = getattr(backend, "firmware_image", None)
    if explicit is None and image:
        return bytes(image)
    searched = ", ".join(str(p) for p in candidates)
    raise FirmwareMissingError(
        "tilt, LED and accelerometer of this Kinect need the audio firmware audios.bin, which was not found "
        f"(searched: {searched}). Extract it from an Xbox 360 system update with libfreenect's "
        "src/fwfetcher.py and put it in ~/.libfreenect/, or pass firmware=PATH / set KINECTD_FIRMWARE"
    )


def _bootloader_command(usb: UsbDevice, tag: int, command: int, length: int, address: int, timeout: float) -> None:
    usb.bulk_write(AUDIO_OUT, struct.pack("<6I", AUDIO_MAGIC, tag, length, command, address, 0), timeout)


def upload_firmware(usb: UsbDevice, image: bytes, timeout: float = 2.0) -> None:
    """Upload and start the firmware. The device then disconnects and re-enumerates."""
    header = parse_firmware(image)
    tag = 0
    for offset in range(0, header.size, PAGE_SIZE):
        page = image[offset : min(offset + PAGE_SIZE, header.size)]
        _bootloader_command(usb, tag, CMD_WRITE_BLOCK, len(page), header.base + offset, timeout)
        for chunk in range(0, len(page), WRITE_CHUNK):
            usb.bulk_write(AUDIO_OUT, page[chunk : chunk + WRITE_CHUNK], timeout)
        read_audio_status(usb, tag, timeout, f"firmware page at {header.base + offset:#x}")
        tag += 1
    _bootloader_command(usb, tag, CMD_EXECUTE, 0, header.entry, timeout)
    with contextlib.suppress(DeviceGoneError):  # it may drop off the bus before its status gets through
        read_audio_status(usb, tag, timeout, "firmware start")


def keep_alive_led(usb: UsbDevice, timeout: float = 0.25) -> None:
    """libfreenect's keep-alive for 1473/K4W: a solid-green LED command to the audio device at open.

    libfreenect also resets the audio device first; that reset made the device hang for a maintainer
    (libfreenect #543, #580), so it is left out.
    """
    usb.bulk_write(AUDIO_OUT, struct.pack("<5I", AUDIO_MAGIC, 0, 0, 0x10, KEEP_ALIVE_GREEN), timeout)
    read_audio_status(usb, None, timeout, "keep-alive LED")


def interface_count(device: usb.core.Device) -> int:
    try:
        return device.get_active_configuration().bNumInterfaces
    except usb.core.USBError:
        return device[0].bNumInterfaces


def wait_for_audio(backend: Any, serial: str, pids: frozenset[int], timeout: float = 10.0) -> usb.core.Device:
    """The audio device with this serial once it runs firmware (≥ 2 interfaces), polling until ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        for device in find_devices(backend, pids):
            try:
                if read_string(device, device.iSerialNumber, "audio serial") == serial and interface_count(device) >= 2:
                    return device
            except KinectError:
                pass  # mid re-enumeration
            finally:
                usb.util.dispose_resources(device)
        if time.monotonic() >= deadline:
            raise KinectTimeoutError(f"the audio device {serial} did not come back with its firmware within {timeout:g} s")
        time.sleep(0.1)

