"""Unplug and replug: NO_DEVICE completions, -4 submits, ENODEV, new epochs and addresses."""

from __future__ import annotations

import errno
import time

import pytest
import usb.core
import usb.util
from conftest import DEPTH_EP, PID_CAMERA, cmd, find_camera, open_camera, start_depth
from isoharness import IsoClient

from kinect_driver.emulator import T0, Faults


@pytest.mark.parametrize("pace", ["unpaced", "realtime"])
def test_unplug_while_streaming(make_emu, pace):
    emu = make_emu(pace=pace)
    dev = open_camera(emu)
    c = IsoClient(dev, DEPTH_EP, record="headers")
    start_depth(dev)
    assert c.wait(lambda c: c.packet_count >= 242 * 2, 10)
    emu.unplug()
    assert c.wait(lambda c: c.outstanding == 0, 5)  # every submitted transfer came back
    assert emu.plugged is False
    # Each of the 16 transfers ends either completing with NO_DEVICE (5) or, if it had completed
    # just before the unplug, with its resubmission refused (-4). Unpaced, the wire fills transfers
    # as fast as they come, so on a loaded machine all 16 may be filled and waiting for the client's
    # resubmission at the unplug (seen once in a clean-clone CI run); on the wire clock some are in flight.
    if pace == "realtime":
        assert 5 in c.statuses
    assert set(c.submit_errors) <= {-4}
    assert c.statuses.count(5) + len(c.submit_errors) == 16
    assert set(c.submit_all()) == {-4}
    with pytest.raises(usb.core.USBError) as err:
        dev.ctrl_transfer(0xC0, 0, 0, 0, 512)
    assert err.value.errno == errno.ENODEV and err.value.backend_error_code == -4
    assert usb.core.find(idProduct=PID_CAMERA, backend=emu.backend) is None
    assert list(usb.core.find(find_all=True, backend=emu.backend)) == []
    c.stop()
    usb.util.dispose_resources(dev)  # never raises after an unplug
    last = emu.history("depth")[-1]
    got = sum(1 for p in c.all_packets() if p.length and p.data[8:12] == (last.timestamp & 0xFFFFFFFF).to_bytes(4, "little"))
    assert last.faulted == (got < 242)  # a frame cut by the unplug is faulted, a finished one not
    emu.unplug()  # no-op


def test_replug_new_epoch_and_addresses(emu):
    before = {d.idProduct: d.address for d in usb.core.find(find_all=True, backend=emu.backend)}
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, record="headers") as c:
        start_depth(dev)
        assert c.wait(lambda c: c.packet_count >= 242 * 2, 10)
        emu.unplug()
        assert c.wait(lambda c: c.outstanding == 0, 5)
    assert emu.epoch == 0
    emu.replug()
    assert emu.plugged and emu.epoch == 1
    after = {d.idProduct: d.address for d in usb.core.find(find_all=True, backend=emu.backend)}
    assert set(after) == set(before)
    assert all(after[pid] != before[pid] for pid in before)
    cam = find_camera(emu)
    assert cam.is_kernel_driver_active(0) is True  # gspca bound again at enumeration
    assert emu.registers[0x06] == 0 and emu.registers[0x12] == 0  # power-on state
    cam.detach_kernel_driver(0)
    usb.util.claim_interface(cam, 0)
    assert cmd(cam, 0x02, [0x06], 0) == b"\0\0\0\0"
    with IsoClient(cam, DEPTH_EP, record="headers") as c:
        start_depth(cam)
        assert c.wait(lambda c: c.packet_count >= 242 * 2, 10)
    epochs = [f.epoch for f in emu.history("depth")]
    assert epochs[0] == 0 and epochs[-1] == 1
    first_new = next(f for f in emu.history("depth") if f.epoch == 1)
    assert first_new.seq == 0 and first_new.timestamp == T0["depth"]
    assert emu.sent("depth", first_new.timestamp).shape == (480, 640)
    emu.replug()  # no-op while plugged
    assert emu.epoch == 1


def test_old_device_objects_fail_after_replug(emu):
    old = open_camera(emu)
    emu.unplug()
    emu.replug()
    with pytest.raises(usb.core.USBError) as err:
        old.ctrl_transfer(0xC0, 0, 0, 0, 512)
    assert err.value.errno == errno.ENODEV
    assert find_camera(emu).address != old.address


def test_timed_unplug_and_replug(make_emu):
    emu = make_emu(faults=Faults(unplug_at_s=0.3, replug_at_s=0.7))
    assert emu.plugged
    deadline = time.monotonic() + 5
    while emu.plugged and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not emu.plugged and emu.epoch == 0
    while not emu.plugged and time.monotonic() < deadline:
        time.sleep(0.01)
    assert emu.plugged and emu.epoch == 1
    assert find_camera(emu) is not None


def test_sent_and_truth_unknown_timestamp(emu):
    with pytest.raises(KeyError):
        emu.sent("depth", 12345)
    with pytest.raises(KeyError):
        emu.truth(T0["depth"])  # a frame's timestamp, but never sent
    with pytest.raises(ValueError):
        emu.history("rgb")
