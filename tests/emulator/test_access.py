"""Kernel driver binding, claiming, EBUSY/EACCES, configuration: Linux behaviours through pyusb."""

from __future__ import annotations

import errno

import pytest
import usb.core
import usb.util
from conftest import PID_MOTOR, find_camera

from kinect_driver.emulator import Emulator


def test_kernel_driver_blocks_claim_until_detached(emu):
    cam = find_camera(emu)
    assert cam.is_kernel_driver_active(0) is True
    with pytest.raises(usb.core.USBError) as err:
        usb.util.claim_interface(cam, 0)
    assert err.value.errno == errno.EBUSY and err.value.backend_error_code == -6
    cam.detach_kernel_driver(0)
    assert cam.is_kernel_driver_active(0) is False
    usb.util.claim_interface(cam, 0)
    with pytest.raises(usb.core.USBError) as err:
        cam.attach_kernel_driver(0)  # claimed: cannot re-bind
    assert err.value.errno == errno.EBUSY
    usb.util.release_interface(cam, 0)
    cam.attach_kernel_driver(0)
    assert cam.is_kernel_driver_active(0) is True
    with pytest.raises(usb.core.USBError) as err:
        cam.detach_kernel_driver(0)
        cam.detach_kernel_driver(0)  # nothing bound any more
    assert err.value.errno == errno.ENOENT


def test_without_kernel_driver(make_emu):
    emu = make_emu(kernel_driver=False)
    cam = find_camera(emu)
    assert cam.is_kernel_driver_active(0) is False
    usb.util.claim_interface(cam, 0)
    with pytest.raises(usb.core.USBError) as err:
        cam.attach_kernel_driver(0)
    assert err.value.errno in (errno.ENOENT, errno.EBUSY)


def test_set_configuration_busy_while_bound(emu):
    cam = find_camera(emu)
    assert cam.get_active_configuration().bConfigurationValue == 1
    with pytest.raises(usb.core.USBError) as err:
        cam.set_configuration(1)
    assert err.value.errno == errno.EBUSY
    cam.detach_kernel_driver(0)
    cam.set_configuration(1)


def test_second_handle_gets_ebusy(emu):
    first = find_camera(emu)
    first.detach_kernel_driver(0)
    usb.util.claim_interface(first, 0)
    second = find_camera(emu)  # another Device object: its own handle, like a second process
    assert second is not first and second == first
    with pytest.raises(usb.core.USBError) as err:
        usb.util.claim_interface(second, 0)
    assert err.value.errno == errno.EBUSY
    usb.util.dispose_resources(first)
    usb.util.claim_interface(second, 0)


def test_access_denied(make_emu):
    emu = make_emu(access="denied")
    cam = find_camera(emu)  # descriptors are readable without opening
    assert cam.idProduct == 0x02AE
    with pytest.raises(usb.core.USBError) as err:
        cam.is_kernel_driver_active(0)
    assert err.value.errno == errno.EACCES and err.value.backend_error_code == -3
    motor = usb.core.find(idProduct=PID_MOTOR, backend=emu.backend)
    with pytest.raises(usb.core.USBError) as err:
        motor.ctrl_transfer(0xC0, 0x32, 0, 0, 10)
    assert err.value.errno == errno.EACCES


def test_claim_unknown_interface_and_alt(emu):
    cam = find_camera(emu)
    cam.detach_kernel_driver(0)
    with pytest.raises(usb.core.USBError) as err:
        cam._ctx.backend.claim_interface(cam._ctx.managed_open(), 3)
    assert err.value.errno == errno.ENOENT
    usb.util.claim_interface(cam, 0)
    cam.set_interface_altsetting(0, 0)
    with pytest.raises(ValueError):
        cam.set_interface_altsetting(0, 1)  # pyusb refuses: no such alt in the descriptors


def test_reset_rebinds_kernel_driver_and_clears_registers(emu):
    from conftest import cmd, open_camera

    cam = open_camera(emu)
    assert cmd(cam, 0x03, [0x12, 3], 1) == b"\0\0"
    assert emu.registers[0x12] == 3
    cam.reset()  # pyusb releases, resets, closes
    assert emu.registers[0x12] == 0
    cam = find_camera(emu)
    assert cam.is_kernel_driver_active(0) is True


def test_close_is_idempotent_and_context_manager():
    with Emulator() as emu:
        cam = find_camera(emu)
        assert cam.product
    emu.close()
    assert not emu.plugged
    assert list(usb.core.find(find_all=True, backend=emu.backend)) == []
