"""Enumeration, descriptors and strings of every model, through pyusb's core."""

from __future__ import annotations

import struct

import pytest
import usb.core
import usb.util
from conftest import PID_AUDIO, PID_CAMERA, PID_K4W_AUDIO, PID_K4W_CAMERA, PID_MOTOR, VID, find_camera


def ids(emu):
    return sorted((d.idVendor, d.idProduct) for d in usb.core.find(find_all=True, backend=emu.backend))


def test_1414_devices_and_strings(make_emu):
    emu = make_emu(model="1414", seed=7)
    assert ids(emu) == sorted([(0x05E3, 0x0608), (VID, PID_CAMERA), (VID, PID_MOTOR), (VID, PID_AUDIO)])
    cam = find_camera(emu)
    assert (cam.bcdUSB, cam.bDeviceClass, cam.bMaxPacketSize0, cam.bcdDevice) == (0x0200, 0, 64, 0x010B)
    assert (cam.iManufacturer, cam.iProduct, cam.iSerialNumber) == (2, 1, 3)
    assert cam.manufacturer == "Microsoft" and cam.product == "Xbox NUI Camera"
    assert len(cam.serial_number) == 16 and int(cam.serial_number, 16) >= 0
    assert cam.serial_number == emu.serial
    motor = usb.core.find(idProduct=PID_MOTOR, backend=emu.backend)
    assert (motor.bcdDevice, motor.iSerialNumber, motor.serial_number) == (0x0105, 0, None)
    assert motor.product == "Xbox NUI Motor"
    cfg = motor.get_active_configuration()
    assert (cfg.wTotalLength, cfg.bmAttributes, cfg.bMaxPower * 2) == (18, 0xC0, 100)
    intf = cfg[(0, 0)]
    assert (intf.bInterfaceClass, intf.bInterfaceSubClass, intf.bNumEndpoints) == (0xFF, 0, 0)


def test_camera_configuration(emu):
    cam = find_camera(emu)
    configs = list(cam)
    assert len(configs) == 1
    cfg = configs[0]
    assert (cfg.bConfigurationValue, cfg.wTotalLength, cfg.bmAttributes, cfg.bMaxPower * 2) == (1, 32, 0xC0, 16)
    interfaces = list(cfg)  # iteration must terminate (IndexError past the last alt)
    assert [(i.bInterfaceNumber, i.bAlternateSetting) for i in interfaces] == [(0, 0)]
    intf = interfaces[0]
    assert (intf.bInterfaceClass, intf.bInterfaceSubClass, intf.bInterfaceProtocol) == (0xFF, 0xFF, 0xFF)
    eps = [(e.bEndpointAddress, e.bmAttributes, e.wMaxPacketSize, e.bInterval) for e in intf]
    assert eps == [(0x81, 0x01, 0x0BC0, 1), (0x82, 0x01, 0x0BC0, 1)]


def test_raw_get_descriptor_matches_objects(emu):
    cam = find_camera(emu)
    raw = bytes(cam.ctrl_transfer(0x80, 6, 0x0100, 0, 18))
    fields = struct.unpack("<BBHBBBBHHHBBBB", raw)
    assert fields == (18, 1, 0x0200, 0, 0, 0, 64, VID, PID_CAMERA, 0x010B, 2, 1, 3, 1)
    config = bytes(cam.ctrl_transfer(0x80, 6, 0x0200, 0, 255))
    assert len(config) == 32 and config[:2] == b"\x09\x02" and struct.unpack_from("<H", config, 2)[0] == 32
    assert config[18:25] == bytes([7, 5, 0x81, 0x01, 0xC0, 0x0B, 1])
    assert usb.util.get_langids(cam) == (0x0409,)
    with pytest.raises(usb.core.USBError) as err:
        cam.ctrl_transfer(0x80, 6, 0x0309, 0x0409, 255)  # no string 9
    assert err.value.backend_error_code == -9


def test_1473_devices(make_emu):
    emu = make_emu(model="1473")
    assert ids(emu) == sorted([(VID, 0x02C2), (VID, PID_CAMERA), (VID, PID_AUDIO)])  # no motor
    cam = find_camera(emu)
    assert cam.bcdDevice != 0x010B
    assert cam.serial_number == "0000000000000000"
    audio = usb.core.find(idProduct=PID_AUDIO, backend=emu.backend)
    assert audio.serial_number == emu.serial != "0000000000000000"
    assert audio.get_active_configuration().bNumInterfaces == 1


def test_k4w_devices_and_alt_settings(make_emu):
    emu = make_emu(model="k4w")
    assert ids(emu) == sorted([(VID, 0x02C2), (VID, PID_K4W_CAMERA), (VID, PID_K4W_AUDIO)])
    cam = find_camera(emu)
    assert cam.serial_number == "0000000000000000"
    alts = list(cam.get_active_configuration())
    assert [(i.bInterfaceNumber, i.bAlternateSetting) for i in alts] == [(0, 0), (0, 1)]
    assert [e.wMaxPacketSize for e in alts[0]] == [0, 0]
    assert [e.wMaxPacketSize for e in alts[1]] == [0x0BC0, 0x0BC0]
    assert [e.bEndpointAddress for e in alts[1]] == [0x81, 0x82]


def test_audio_bootloader_descriptor(emu):
    audio = usb.core.find(idProduct=PID_AUDIO, backend=emu.backend)
    cfg = audio.get_active_configuration()
    assert cfg.bNumInterfaces == 1
    eps = [(e.bEndpointAddress, e.bmAttributes & 3) for e in cfg[(0, 0)]]
    assert eps == [(0x01, 2), (0x81, 2)]
    serial = audio.serial_number
    assert len(serial) == 16 and serial != emu.serial  # the 1414's audio has a serial of its own


@pytest.mark.parametrize("model", ["1414", "1473", "k4w"])
def test_siblings_share_a_parent_hub(make_emu, model):
    emu = make_emu(model=model)
    devices = list(usb.core.find(find_all=True, backend=emu.backend))
    hub = [d for d in devices if d.bDeviceClass == 9]
    assert len(hub) == 1 and hub[0].parent is None
    others = [d for d in devices if d.bDeviceClass != 9]
    assert others and all(d.parent == hub[0] for d in others)
    assert len({d.address for d in devices}) == len(devices)
    assert all(d.bus == hub[0].bus and d.speed == 3 for d in devices)
    assert all(d.port_numbers[0] == hub[0].port_number for d in others)


def test_serial_is_stable_per_seed(make_emu):
    a, b, c = make_emu(seed=3), make_emu(seed=3), make_emu(seed=4)
    assert a.serial == b.serial != c.serial
    assert a.calibration == b.calibration != c.calibration
    assert make_emu(model="1473", seed=3).serial == make_emu(model="k4w", seed=3).serial
