"""The audio device: bootloader, firmware upload and start, and (1473/K4W) motor/LED/accelerometer.

Bulk OUT 0x01 takes commands (LE u32 words, magic 0x06022009) and page data; bulk IN 0x81 returns
12-byte statuses (magic 0x0A6FE000, the command's tag, status) and data replies (reference §1.5,
§1.6, §6.3). A read with nothing pending waits for its timeout, then fails with LIBUSB_ERROR_TIMEOUT.

The bootloader accepts write-block (0x03: up to 0x4000 bytes at an address, sent in any number of
bulk writes) and execute (0x04). Execute validates the image assembled from the pages against its
own 24-byte header (magic 0xCA77F00D, base 0x00080000, contiguous pages covering exactly
[base, base + size), entry point = execute address within the image). A valid image answers status
0, the device disconnects once that status has been read (or 0.2 s later) and re-enumerates 0.3 s
after that with two interfaces and the same serial; an invalid one answers a non-zero status and the
bootloader stays. The 20-byte LED command is accepted in both states (libfreenect's keep-alive).

Choices where the reference is silent [unverified]: status codes (1 unsupported command, 2 bad
magic, 3 invalid image, 4 bad page, 5 tilt out of range); the 96-byte get-version reply; the bytes of
the 104-byte state reply other than X/Y/Z/tilt at 16/20/24/28 (zero); on the 1414 the firmware does
not drive the motor (those commands answer status 1).
"""

from __future__ import annotations

import hashlib
import struct
import threading
import time
from collections import deque
from collections.abc import Callable

from .bus import UsbFail
from .constants import (
    AUDIO_CMD_LED,
    AUDIO_CMD_MAGIC,
    AUDIO_CMD_STATE,
    AUDIO_CMD_TILT,
    AUDIO_EP_IN,
    AUDIO_EP_OUT,
    AUDIO_STATE_SIZE,
    AUDIO_STATUS_MAGIC,
    BOOT_EXECUTE,
    BOOT_GET_VERSION,
    BOOT_PAGE_MAX,
    BOOT_WRITE_BLOCK,
    FIRMWARE_BASE,
    FIRMWARE_MAGIC,
    LIBUSB_ERROR_NO_DEVICE,
    LIBUSB_ERROR_NOT_FOUND,
    LIBUSB_ERROR_PIPE,
    LIBUSB_ERROR_TIMEOUT,
)
from .motor import ALT_LED_NAMES, LIMIT_DEG, Servo

ST_OK, ST_UNSUPPORTED, ST_BAD_MAGIC, ST_BAD_IMAGE, ST_BAD_PAGE, ST_TILT_RANGE = 0, 1, 2, 3, 4, 5
TILT_COMMAND_LIMIT = 31
FIRMWARE_ENTRY_OFFSET = 0x30


def synthetic_firmware(size: int = 0x5000) -> bytes:
    """A small audio firmware image the emulated bootloader accepts: a valid 24-byte header
    (version 1.0.0.0, base 0x00080000, entry base + 0x30) and deterministic filler. Two pages long,
    so an uploader's page loop is exercised."""
    header = struct.pack("<IHHHHIII", FIRMWARE_MAGIC, 0, 1, 0, 0, FIRMWARE_BASE, size,
                         FIRMWARE_BASE + FIRMWARE_ENTRY_OFFSET)
    body = bytearray()
    counter = 0
    while len(header) + len(body) < size:
        body += hashlib.sha256(b"kinect-emulator-firmware/%d" % counter).digest()
        counter += 1
    return (header + bytes(body))[:size]


def validate_image(pages: list[tuple[int, bytes]], entry: int) -> str | None:
    """Why an uploaded image would not start (None if it would)."""
    if not pages:
        return "nothing uploaded"
    pages = sorted(pages)
    if pages[0][0] != FIRMWARE_BASE:
        return f"first page at {pages[0][0]:#x}, not the base {FIRMWARE_BASE:#x}"
    image = bytearray()
    for addr, data in pages:
        if addr != FIRMWARE_BASE + len(image):
            return f"page at {addr:#x} leaves a gap or overlaps (expected {FIRMWARE_BASE + len(image):#x})"
        image += data
    if len(image) < 24:
        return "image shorter than its header"
    magic, _, _, _, _, base, size, header_entry = struct.unpack_from("<IHHHHIII", image)
    if magic != FIRMWARE_MAGIC:
        return f"bad magic {magic:#010x}"
    if base != FIRMWARE_BASE:
        return f"header base {base:#x}"
    if size != len(image):
        return f"header size {size:#x} but {len(image):#x} bytes uploaded"
    if entry != header_entry or not base <= entry < base + size:
        return f"entry {entry:#x} does not match the header's {header_entry:#x} or lies outside the image"
    return None


class AudioFunction:
    """State of the audio device across its enumerations. Thread-safe."""

    def __init__(self, model: str, servo: Servo, on_execute: Callable[[float], None]) -> None:
        """``on_execute(delay_s)`` asks for the disconnect/re-enumeration to start after ``delay_s``;
        it is called when a valid image is executed (0.2 s) and when that status is read (at once);
        the emulator acts on the first call."""
        self.model = model
        self.servo = servo
        self.on_execute = on_execute
        self.firmware = False
        self.alive = True
        self.last_reject: str | None = None
        self._cond = threading.Condition(threading.Lock())
        self._replies: deque[tuple[bytes, bool]] = deque()
        self._pages: list[tuple[int, bytes]] = []
        self._page: tuple[int, int, int, bytearray] | None = None  # tag, addr, expected, data
        self.led_code: int | None = None

    # -- plug state ----------------------------------------------------------------------------

    def power_off(self) -> None:
        """Unplug: back to the bootloader at the next plug; blocked readers fail with NO_DEVICE."""
        with self._cond:
            self.alive = False
            self.firmware = False
            self._reset_locked()
            self._cond.notify_all()

    def enumerate(self, firmware: bool) -> None:
        with self._cond:
            self.alive = True
            self.firmware = firmware
            self._reset_locked()

    def disconnect(self) -> None:
        """The device leaves the bus (firmware starting): pending and blocked reads fail."""
        with self._cond:
            self.alive = False
            self._reset_locked()
            self._cond.notify_all()

    def reset(self) -> None:
        """USB reset: pending replies and a half-sent page are dropped; the state stays."""
        with self._cond:
            self._reset_locked()

    def _reset_locked(self) -> None:
        self._replies.clear()
        self._pages.clear()
        self._page = None

    # -- USB -----------------------------------------------------------------------------------

    def control(self, bm_request_type: int, b_request: int, w_value: int, w_index: int,
                data: bytes, w_length: int) -> bytes | int:
        raise UsbFail(LIBUSB_ERROR_PIPE, "the audio device takes no vendor control requests")

    def bulk_write(self, endpoint: int, data: bytes) -> int:
        if endpoint != AUDIO_EP_OUT:
            raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"no bulk OUT endpoint {endpoint:#04x}")
        with self._cond:
            if not self.alive:
                raise UsbFail(LIBUSB_ERROR_NO_DEVICE)
            if self._page is not None:
                self._page_data(data)
            else:
                self._command(data)
            self._cond.notify_all()
        return len(data)

    def bulk_read(self, endpoint: int, length: int, timeout_s: float | None) -> bytes:
        """Next pending reply; waits up to ``timeout_s`` (None = until one comes or the device goes)."""
        if endpoint != AUDIO_EP_IN:
            raise UsbFail(LIBUSB_ERROR_NOT_FOUND, f"no bulk IN endpoint {endpoint:#04x}")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        execute_done = False
        with self._cond:
            while not self._replies:
                if not self.alive:
                    raise UsbFail(LIBUSB_ERROR_NO_DEVICE)
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise UsbFail(LIBUSB_ERROR_TIMEOUT)
                self._cond.wait(1.0 if remaining is None else min(remaining, 1.0))
            data, execute_done = self._replies.popleft()
        if execute_done:
            self.on_execute(0.01)
        return data[:length]

    # -- protocol ------------------------------------------------------------------------------

    def _status(self, tag: int, status: int, *, execute: bool = False) -> None:
        self._replies.append((struct.pack("<III", AUDIO_STATUS_MAGIC, tag, status), execute))

    def _page_data(self, data: bytes) -> None:
        tag, addr, expected, buf = self._page
        need = expected - len(buf)
        buf += data[:need]
        if len(data) > need:
            self._page = None
            self._status(tag, ST_BAD_PAGE)
            return
        if len(buf) == expected:
            self._page = None
            self._pages.append((addr, bytes(buf)))
            self._status(tag, ST_OK)

    def _command(self, data: bytes) -> None:
        if len(data) < 16 or len(data) % 4:
            tag = struct.unpack_from("<I", data, 4)[0] if len(data) >= 8 else 0
            self._status(tag, ST_BAD_MAGIC)
            return
        words = struct.unpack(f"<{len(data) // 4}I", data)
        magic, tag, nbytes, cmd = words[:4]
        if magic != AUDIO_CMD_MAGIC:
            self._status(tag, ST_BAD_MAGIC)
            return
        arg = words[4] if len(words) > 4 else None
        if cmd == AUDIO_CMD_LED and len(words) == 5:
            # Accepted by the bootloader too (keep-alive, §1.5); after firmware it drives the LED.
            if self.firmware and self.model != "1414":
                if arg not in ALT_LED_NAMES:
                    self._status(tag, ST_UNSUPPORTED)
                    return
                self.servo.set_led(arg)
            self.led_code = arg
            self._status(tag, ST_OK)
            return
        if self.firmware:
            self._firmware_command(tag, nbytes, cmd, arg, len(words))
        else:
            self._bootloader_command(tag, nbytes, cmd, arg, len(words))

    def _bootloader_command(self, tag: int, nbytes: int, cmd: int, arg: int | None, n: int) -> None:
        if n != 6:
            self._status(tag, ST_UNSUPPORTED)
        elif cmd == BOOT_WRITE_BLOCK:
            if not 0 < nbytes <= BOOT_PAGE_MAX:
                self._status(tag, ST_BAD_PAGE)
            else:
                self._page = (tag, arg, nbytes, bytearray())
        elif cmd == BOOT_EXECUTE:
            reason = validate_image(self._pages, arg)
            self.last_reject = reason
            self._pages.clear()
            if reason is None:
                self._status(tag, ST_OK, execute=True)
                self.on_execute(0.2)
            else:
                self._status(tag, ST_BAD_IMAGE)
        elif cmd == BOOT_GET_VERSION:
            self._replies.append((struct.pack("<4H", 1, 0, 0, 0).ljust(nbytes or 0x60, b"\0"), False))
            self._status(tag, ST_OK)
        else:
            self._status(tag, ST_UNSUPPORTED)

    def _firmware_command(self, tag: int, nbytes: int, cmd: int, arg: int | None, n: int) -> None:
        if self.model == "1414":
            self._status(tag, ST_UNSUPPORTED)
        elif cmd == AUDIO_CMD_TILT and n == 5:
            degrees = arg - (1 << 32) if arg & 0x80000000 else arg
            if abs(degrees) > TILT_COMMAND_LIMIT:
                self._status(tag, ST_TILT_RANGE)
            else:
                self.servo.set_target(float(degrees))
                self._status(tag, ST_OK)
        elif cmd == AUDIO_CMD_STATE and n == 4 and nbytes == AUDIO_STATE_SIZE:
            angle, _ = self.servo.state()
            x, y, z = self.servo.accel_counts(angle)
            data = bytearray(AUDIO_STATE_SIZE)
            struct.pack_into("<4i", data, 16, x, y, z, round(max(-LIMIT_DEG, min(LIMIT_DEG, angle))))
            self._replies.append((bytes(data), False))
            self._status(tag, ST_OK)
        else:
            self._status(tag, ST_UNSUPPORTED)
