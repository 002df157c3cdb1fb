"""Fixtures and helpers for the emulator tests: everything goes through pyusb's real core."""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import usb.core
import usb.util

sys.path.insert(0, str(Path(__file__).parent))

from kinect_driver.emulator import Emulator

VID = 0x045E
PID_CAMERA, PID_K4W_CAMERA, PID_MOTOR, PID_AUDIO, PID_K4W_AUDIO, PID_K4W_AUDIO_FW = (
    0x02AE, 0x02BF, 0x02B0, 0x02AD, 0x02BE, 0x02C3)
DEPTH_EP, VIDEO_EP = 0x82, 0x81


@pytest.fixture
def make_emu() -> Iterator:
    """Factory of emulators that are all closed after the test."""
    made: list[Emulator] = []

    def make(*args, **kwargs) -> Emulator:
        emu = Emulator(*args, **kwargs)
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.close()


@pytest.fixture
def emu(make_emu) -> Emulator:
    return make_emu()


def find_camera(emu: Emulator) -> usb.core.Device:
    pid = PID_K4W_CAMERA if emu.model == "k4w" else PID_CAMERA
    dev = usb.core.find(idVendor=VID, idProduct=pid, backend=emu.backend)
    assert dev is not None
    return dev


def open_camera(emu: Emulator) -> usb.core.Device:
    """Find, detach gspca, claim interface 0 (and alt 1 on the K4W), as a driver would."""
    dev = find_camera(emu)
    if dev.is_kernel_driver_active(0):
        dev.detach_kernel_driver(0)
    usb.util.claim_interface(dev, 0)
    if emu.model == "k4w":
        dev.set_interface_altsetting(0, 1)
    return dev


def send(dev: usb.core.Device, raw: bytes, timeout: float = 2.0) -> bytes:
    """Send one raw command, then poll for the reply as libfreenect does (skip 0 and 512 bytes)."""
    dev.ctrl_transfer(0x40, 0, 0, 0, raw)
    return poll(dev, timeout)


def poll(dev: usb.core.Device, timeout: float = 2.0) -> bytes:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reply = bytes(dev.ctrl_transfer(0xC0, 0, 0, 0, 512))
        if reply and len(reply) != 512:
            return reply
        time.sleep(0.0005)
    raise TimeoutError("no camera reply")


def command(opcode: int, payload: bytes, tag: int) -> bytes:
    return b"GM" + struct.pack("<HHH", len(payload) // 2, opcode, tag) + payload


def cmd(dev: usb.core.Device, opcode: int, words: list[int], tag: int) -> bytes:
    """Send a command of u16 words; return the reply payload (after the 8-byte header), checked."""
    reply = send(dev, command(opcode, struct.pack(f"<{len(words)}H", *words), tag))
    magic, length, op, rtag = struct.unpack_from("<2sHHH", reply)
    assert (magic, op, rtag) == (b"RB", opcode, tag)
    assert length * 2 == len(reply) - 8
    return reply[8:]


class Tags:
    def __init__(self) -> None:
        self.n = 0

    def __call__(self) -> int:
        self.n += 1
        return self.n


def write_reg(dev, reg: int, value: int, tag: int) -> None:
    assert cmd(dev, 0x03, [reg, value], tag) == b"\0\0"


def start_depth(dev, fmt: int = 3, tags: Tags | None = None) -> None:
    tags = tags or Tags()
    for reg, value in ((0x105, 0), (0x06, 0), (0x12, fmt), (0x13, 1), (0x14, 30), (0x06, 2), (0x17, 0)):
        write_reg(dev, reg, value, tags())


def start_ir(dev, tags: Tags | None = None) -> None:
    tags = tags or Tags()
    for reg, value in ((0x19, 0), (0x1A, 1), (0x1B, 30), (0x105, 0), (0x05, 3), (0x48, 0)):
        write_reg(dev, reg, value, tags())


def frames_of(packets, count: int | None = None) -> list[list]:
    """Group non-empty packets into frames SOF..EOF by flag (low nibble 1 starts, 5 ends)."""
    frames, current = [], None
    for p in packets:
        if not p.length:
            continue
        kind = p.data[3] & 0x0F
        if kind == 1:
            current = [p]
        elif current is not None:
            current.append(p)
            if kind == 5:
                frames.append(current)
                current = None
                if count is not None and len(frames) >= count:
                    break
    return frames
