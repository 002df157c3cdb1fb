"""Two Kinects on one USB controller: the stream that does not fit gets a typed error, the others go on."""

from __future__ import annotations

import pytest

import kinect_driver as kd
from kinect_driver.emulator import Emulator, HostController


def test_the_second_kinect_on_a_controller_gets_one_stream_and_a_bandwidth_error_for_the_other():
    controller = HostController()  # 6000 B per microframe; each Kinect endpoint asks for 1920
    with Emulator(scene="pattern", seed=1, controller=controller) as first, \
            Emulator(scene="pattern", seed=2, controller=controller) as second:
        with kd.open(backend=first.backend) as a, kd.open(backend=second.backend) as b:
            depth_a, ir_a = a.start_depth(), a.start_ir()
            assert controller.free == 6000 - 2 * 1920
            depth_b = b.start_depth()
            with pytest.raises(kd.UsbBandwidthError) as caught:
                b.start_ir()
            err = caught.value
            assert isinstance(err, kd.TransferError) and isinstance(err, OSError) and err.code == -1
            assert "another USB controller" in str(err) and "0x81" in str(err)
            # nothing else was lost: every stream that fitted keeps delivering, and the refused one
            # can be started once bandwidth is given back
            for stream in (depth_a, ir_a, depth_b):
                assert stream.read(timeout=10.0) is not None
            ir_a.stop()
            ir_b = b.start_ir()
            assert ir_b.read(timeout=10.0) is not None
            assert controller.free == 6000 - 4 * 1920 + 1920
        assert controller.free == 6000  # closing both gave everything back


def test_a_crowded_controller_named_in_the_url_refuses_the_first_stream_that_does_not_fit():
    with Emulator.from_url("emu://pattern?pace=unpaced&usb_used=3000") as emu, kd.open(backend=emu.backend) as dev:
        depth = dev.start_depth()
        with pytest.raises(kd.UsbBandwidthError):
            dev.start_ir()
        assert depth.read(timeout=10.0) is not None


def test_usb_used_is_checked():
    with pytest.raises(ValueError, match="usb_used"):
        Emulator.from_url("emu://pattern?usb_used=7000")
    with pytest.raises(ValueError, match="used_elsewhere"):
        HostController(used_elsewhere=-1)
