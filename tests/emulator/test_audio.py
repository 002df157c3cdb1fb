"""Audio device: bootloader, firmware upload, re-enumeration, motor/LED/accelerometer through audio."""

from __future__ import annotations

import errno
import math
import struct
import time

import pytest
import usb.core
import usb.util
from conftest import PID_AUDIO, PID_K4W_AUDIO, PID_K4W_AUDIO_FW

CMD_MAGIC, STATUS_MAGIC = 0x06022009, 0x0A6FE000


def find_audio(emu, serial=None):
    for dev in usb.core.find(find_all=True, idVendor=0x045E, backend=emu.backend):
        if dev.idProduct in (PID_AUDIO, PID_K4W_AUDIO, PID_K4W_AUDIO_FW) and (serial is None or dev.serial_number == serial):
            return dev
    return None


class Audio:
    def __init__(self, dev):
        self.dev = dev
        self.tag = 0
        usb.util.claim_interface(dev, 0)

    def send(self, *words, data: bytes = b"") -> int:
        tag = self.tag
        self.tag += 1
        self.dev.write(0x01, struct.pack(f"<{len(words) + 2}I", CMD_MAGIC, tag, *words), timeout=1000)
        for i in range(0, len(data), 512):
            self.dev.write(0x01, data[i:i + 512], timeout=1000)
        return tag

    def status(self, tag: int) -> int:
        reply = bytes(self.dev.read(0x81, 512, timeout=1000))
        assert len(reply) == 12
        magic, rtag, status = struct.unpack("<3I", reply)
        assert (magic, rtag) == (STATUS_MAGIC, tag)
        return status

    def upload(self, image: bytes, *, skip_page: int | None = None, entry: int | None = None) -> int:
        base, size, header_entry = struct.unpack_from("<III", image, 12)
        for n, off in enumerate(range(0, size, 0x4000)):
            if n == skip_page:
                continue
            page = image[off:off + 0x4000]
            assert self.status(self.send(len(page), 0x03, base + off, 0, data=page)) == 0
        return self.status(self.send(0, 0x04, header_entry if entry is None else entry, 0))


def wait_for(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    return predicate()


@pytest.mark.parametrize("model,before,after", [("1473", PID_AUDIO, PID_AUDIO),
                                                 ("k4w", PID_K4W_AUDIO, PID_K4W_AUDIO_FW)])
def test_firmware_upload_and_reenumeration(make_emu, model, before, after):
    emu = make_emu(model=model)
    dev = find_audio(emu)
    assert dev.idProduct == before and dev.get_active_configuration().bNumInterfaces == 1
    serial, address = dev.serial_number, dev.address
    image = emu.backend.firmware_image
    assert struct.unpack_from("<I", image)[0] == 0xCA77F00D and len(image) > 0x4000
    audio = Audio(dev)
    assert audio.upload(image) == 0
    t_exec = time.monotonic()
    assert wait_for(lambda: find_audio(emu) is None, 2.0)  # the bootloader left the bus
    with pytest.raises(usb.core.USBError) as err:
        dev.read(0x81, 512, timeout=100)
    assert err.value.errno == errno.ENODEV
    new = wait_for(lambda: find_audio(emu, serial), 3.0)
    assert new is not None and time.monotonic() - t_exec >= 0.25
    assert new.idProduct == after and new.address != address and new.serial_number == serial
    assert new.get_active_configuration().bNumInterfaces >= 2
    assert emu.audio_firmware_running


@pytest.mark.parametrize("damage", ["magic", "gap", "entry", "size"])
def test_bad_image_is_refused(make_emu, damage):
    emu = make_emu(model="1473")
    dev = find_audio(emu)
    audio = Audio(dev)
    image = bytearray(emu.backend.firmware_image)
    kwargs = {}
    if damage == "magic":
        image[0] ^= 0xFF
    elif damage == "gap":
        kwargs["skip_page"] = 0
    elif damage == "entry":
        kwargs["entry"] = 0x00080040
    elif damage == "size":
        # The header claims more than the file holds: the uploaded bytes do not cover the image.
        struct.pack_into("<I", image, 16, len(image) + 0x100)
    assert audio.upload(bytes(image), **kwargs) != 0
    time.sleep(0.6)
    still = find_audio(emu)
    assert still is not None and still.address == dev.address  # no re-enumeration
    assert still.get_active_configuration().bNumInterfaces == 1
    assert audio.upload(emu.backend.firmware_image) == 0  # a good image still works afterwards


def test_keep_alive_led_accepted_by_bootloader(make_emu):
    emu = make_emu(model="1473")
    audio = Audio(find_audio(emu))
    tag = audio.send(0, 0x10, 3)  # 20 bytes: magic, tag, 0, 0x10, solid green
    assert audio.status(tag) == 0
    assert audio.status(audio.send(0, 0x803B, 10)) != 0  # no motor before the firmware runs


def test_bulk_read_with_nothing_pending_times_out(make_emu):
    emu = make_emu(model="1473")
    dev = find_audio(emu)
    usb.util.claim_interface(dev, 0)
    t0 = time.monotonic()
    with pytest.raises(usb.core.USBTimeoutError) as err:
        dev.read(0x81, 512, timeout=150)
    assert err.value.errno == errno.ETIMEDOUT and err.value.backend_error_code == -7
    assert 0.12 < time.monotonic() - t0 < 2.0


def boot(emu) -> Audio:
    dev = find_audio(emu)
    serial = dev.serial_number
    assert Audio(dev).upload(emu.backend.firmware_image) == 0
    wait_for(lambda: find_audio(emu) is None, 2.0)
    new = wait_for(lambda: find_audio(emu, serial), 3.0)
    return Audio(new)


@pytest.mark.parametrize("model", ["1473", "k4w"])
def test_motor_led_accel_through_audio(make_emu, model):
    emu = make_emu(model=model)
    audio = boot(emu)
    assert audio.status(audio.send(0, 0x10, 4)) == 0
    assert emu.tilt_state().led == "red"
    assert audio.status(audio.send(0, 0x803B, 40)) != 0           # beyond ±31: refused
    assert emu.tilt_state().target_deg == 0
    assert audio.status(audio.send(0, 0x803B, 10)) == 0
    assert emu.tilt_state().status == "moving"
    tag = audio.send(0x68, 0x8032)
    data = bytes(audio.dev.read(0x81, 256, timeout=1000))
    assert len(data) == 104
    x, y, z, tilt = struct.unpack_from("<4i", data, 16)
    assert audio.status(tag) == 0
    assert 0 <= tilt <= 10 and abs(x) < 10 and 700 < y <= 830
    assert wait_for(lambda: emu.tilt_state().status == "stopped", 3.0)
    tag = audio.send(0x68, 0x8032)
    x, y, z, tilt = struct.unpack_from("<4i", bytes(audio.dev.read(0x81, 256, timeout=1000)), 16)
    audio.status(tag)
    assert tilt == 10
    assert abs(y - 819 * math.cos(math.radians(10))) < 10 and abs(z - 819 * math.sin(math.radians(10))) < 10
    assert audio.status(audio.send(0, 0x803B, (-29) & 0xFFFFFFFF)) == 0  # within ±31, beyond ±27
    assert emu.tilt_state().target_deg == -27


def test_no_firmware_image_when_not_provided(make_emu):
    emu = make_emu(model="1473", provide_firmware=False)
    assert not hasattr(emu.backend, "firmware_image")


def test_1414_audio_firmware_does_not_drive_the_motor(make_emu):
    emu = make_emu(model="1414")
    audio = boot(emu)
    assert audio.dev.idProduct == PID_AUDIO
    assert audio.status(audio.send(0, 0x803B, 10)) != 0
