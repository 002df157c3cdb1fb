"""Opening, identity, every model, motor and LED, command-protocol faults, unplug/replug, access errors."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

import kinect_driver as kd
from kinect_driver.emulator import Emulator, Faults
from kinect_driver.protocol import Register

MODELS = ["1414", "1473", "k4w"]


@pytest.mark.parametrize("model", MODELS)
def test_every_model_opens_streams_and_tilts_through_the_same_api(model):
    with Emulator(model=model, seed=9, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        assert (dev.model, dev.serial) == (model, emu.serial)
        assert dev.serial != "0000000000000000"
        assert dev.calibration["source"] == "device"
        truth = emu.calibration
        for name, value in truth["zero_plane"].items():
            assert dev.calibration[name] == pytest.approx(value, rel=1e-6), name
        assert dev.calibration["const_shift"] == truth["const_shift"]
        assert dev.calibration["registration"] == truth["registration"]
        assert dev.calibration["pad_end_lines"] == truth["pad_info"]["end_lines"]
        with dev.start_depth() as depth, dev.start_ir() as ir:
            d, i = depth.read(timeout=5.0), ir.read(timeout=5.0)
        assert d.data.shape == (480, 640) and i.data.shape == (488, 640) and i.stream == "ir"
        assert np.array_equal(d.data, emu.sent("depth", d.timestamp))
        assert np.array_equal(i.data, emu.sent("ir", i.timestamp))
        dev.set_tilt(8)
        deadline = time.monotonic() + 5
        while abs(dev.get_tilt_state().angle_deg - 8) > 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        state = dev.get_tilt_state()
        assert abs(state.angle_deg - 8) <= 1
        assert math.hypot(*state.accel_mps2) == pytest.approx(9.81, abs=0.6)
        dev.set_led("red")
        assert emu.tilt_state().led == "red"
        assert emu.audio_firmware_running == (model != "1414")


def test_listing_names_every_model_without_opening_streams():
    for model in MODELS:
        with Emulator(model=model, seed=4) as emu:
            (info,) = kd.list_devices(emu)
            assert (info.model, info.serial, info.problem) == (model, emu.serial, None)


def test_the_open_sequence_uses_each_models_reply_sizes_and_writes_the_reference_registers():
    with Emulator(model="1473", pace="unpaced") as emu, kd.open(backend=emu, motor=False) as dev:
        opcodes = [op for op, _tag, _payload in emu.command_log]
        assert opcodes[:4] == [0x16, 0x04, 0x16, 0x16]
        with dev.start_depth():
            regs = emu.registers
            assert regs[Register.DEPTH_STREAM] == 2 and regs[Register.DEPTH_FORMAT] == 3
            assert regs[Register.DEPTH_RESOLUTION] == 1 and regs[Register.DEPTH_FPS] == 0x1E
        assert emu.registers[Register.DEPTH_STREAM] == 0
        tags = [tag for _op, tag, _payload in emu.command_log]
        assert tags == list(range(len(tags)))


def test_tilt_and_led_arguments_are_checked():
    with Emulator(pace="unpaced") as emu, kd.open(backend=emu) as dev:
        for bad in (27.5, -30, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=r"-27\.\.\+27"):
                dev.set_tilt(bad)
        with pytest.raises(ValueError, match="unknown LED color"):
            dev.set_led("purple")
        dev.set_led("blink_red_yellow")
        assert emu.tilt_state().led_code == 6
        dev.set_tilt(-27)
        time.sleep(0.1)
        assert dev.get_tilt_state().status == "moving"


def test_the_1473_cannot_show_colours_its_firmware_lacks():
    with Emulator(model="1473", pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with pytest.raises(ValueError, match=r"supports off, blink_green, green, red"):
            dev.set_led("yellow")
        dev.set_led("blink_green")
        assert emu.tilt_state().led == "blink_green"


@pytest.mark.parametrize("model", ["1473", "k4w"])
def test_without_firmware_motor_calls_raise_a_typed_error_and_streaming_still_works(model, tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("KINECTD_FIRMWARE", raising=False)
    monkeypatch.delenv("LIBFREENECT_FIRMWARE_PATH", raising=False)
    with Emulator(model=model, pace="unpaced", provide_firmware=False) as emu, kd.open(backend=emu) as dev:
        with pytest.raises(kd.FirmwareMissingError, match=r"audios\.bin") as err:
            dev.set_tilt(5)
        assert isinstance(err.value, kd.MotorUnavailableError) and isinstance(err.value, FileNotFoundError)
        with pytest.raises(kd.MotorUnavailableError):
            dev.get_tilt_state()
        with dev.start_depth() as depth:
            depth.read(timeout=5.0)
        assert not emu.audio_firmware_running


def test_an_explicit_firmware_path_is_used(tmp_path):
    with Emulator(model="k4w", pace="unpaced") as emu:
        image = tmp_path / "audios.bin"
        image.write_bytes(emu.backend.firmware_image)
        with kd.open(backend=emu, firmware=image) as dev:
            dev.set_led("green")
        assert emu.audio_firmware_running
    with Emulator(model="k4w", pace="unpaced") as emu, kd.open(backend=emu, firmware=tmp_path / "missing.bin") as dev:
        with pytest.raises(kd.FirmwareMissingError, match=r"missing\.bin"):
            dev.set_led("green")


# --- the camera's command channel --------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kind", "error"),
    [("drop", kd.CommandTimeoutError), ("late", kd.CommandTimeoutError), ("bad_magic", kd.ProtocolError),
     ("wrong_tag", kd.ProtocolError), ("wrong_cmd", kd.ProtocolError), ("bad_length", kd.ProtocolError),
     ("short", kd.ProtocolError), ("nack", kd.ProtocolError)],
)
def test_bad_or_missing_replies_raise_and_never_answer_the_next_command(kind, error):
    with Emulator(pace="unpaced") as emu, kd.open(backend=emu) as dev:
        camera = dev.camera
        camera.write_register(Register.IR_BRIGHTNESS, 17)
        emu.inject_command_fault(kind)
        start = time.monotonic()
        with pytest.raises(error):
            camera.command(0x02, (Register.IR_BRIGHTNESS).to_bytes(2, "little"), expect=4, timeout=0.5)
        assert time.monotonic() - start < 0.5 + 0.5  # bounded: never a hang
        if kind == "late":
            time.sleep(1.2)  # the late reply is now waiting in the device
        camera.write_register(Register.IR_BRIGHTNESS, 23)
        assert camera.read_register(Register.IR_BRIGHTNESS) == 23
        assert emu.registers[Register.IR_BRIGHTNESS] == 23
        if kind == "late":
            assert camera.late_replies == 1


def test_a_512_byte_garbage_reply_is_polled_again():
    with Emulator(pace="unpaced") as emu, kd.open(backend=emu) as dev:
        emu.inject_command_fault("len512")
        dev.camera.write_register(Register.IR_BRIGHTNESS, 9)
        assert dev.camera.read_register(Register.IR_BRIGHTNESS) == 9


def test_command_faults_at_open_fail_the_open_with_a_protocol_error():
    with Emulator(pace="unpaced") as emu:
        emu.inject_command_fault("short")  # the first command of the open sequence
        with pytest.raises(kd.ProtocolError, match="expected 8"):
            kd.open(backend=emu)
        with kd.open(backend=emu) as dev:  # nothing was left claimed
            assert dev.serial == emu.serial


# --- unplug ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("pace", ["realtime", "unpaced"])
def test_unplug_mid_stream_raises_device_gone_within_a_second_and_replug_works(pace):
    with Emulator(pace=pace, seed=5) as emu:
        dev = kd.open(backend=emu)
        depth, ir = dev.start_depth(), dev.start_ir()
        depth.read(timeout=5.0)
        timer = threading.Timer(0.3, emu.unplug)
        timer.start()
        timer.join()
        unplugged = time.monotonic()
        with pytest.raises(kd.DeviceGoneError) as err:
            for _ in depth:
                pass
        assert isinstance(err.value, ConnectionError)
        assert time.monotonic() - unplugged < 1.0
        with pytest.raises(kd.DeviceGoneError):
            while True:
                ir.read(timeout=2.0)
        assert depth.transfers_in_flight == 0 and ir.transfers_in_flight == 0
        with pytest.raises(kd.DeviceGoneError):
            dev.camera.read_register(Register.DEPTH_STREAM)
        depth.stop()
        dev.close()
        dev.close()
        with pytest.raises(kd.DeviceNotFoundError):
            kd.open(backend=emu)
        emu.replug()
        with kd.open(backend=emu) as again, again.start_depth() as depth2:
            frame = depth2.read(timeout=5.0)
            assert frame.seq == 0
            assert np.array_equal(frame.data, emu.sent("depth", frame.timestamp))


def test_a_scheduled_unplug_ends_iteration_with_device_gone():
    faults = Faults(unplug_at_s=1.0, replug_at_s=1.5)
    with Emulator(pace="realtime", faults=faults) as emu, kd.open(backend=emu) as dev:
        with dev.start_depth() as depth, pytest.raises(kd.DeviceGoneError):
            for _ in depth:
                pass
        time.sleep(0.8)
        with kd.open(backend=emu) as again, again.start_depth() as d:
            d.read(timeout=5.0)


# --- permissions, busy, kernel drivers ---------------------------------------------------------------
def test_no_permission_is_a_usb_access_error_with_the_udev_hint():
    with Emulator(access="denied") as emu:
        with pytest.raises(kd.UsbAccessError, match="udev") as err:
            kd.open(backend=emu)
        assert isinstance(err.value, PermissionError)
        (info,) = kd.list_devices(emu)
        assert info.serial is None and "permission" in info.problem


def test_a_second_open_of_the_same_kinect_is_busy_and_the_first_keeps_working():
    with Emulator(pace="unpaced") as emu, kd.open(backend=emu) as first:
        with pytest.raises(kd.DeviceBusyError, match="another program"):
            kd.open(backend=emu)
        with first.start_depth() as depth:
            depth.read(timeout=5.0)


def test_the_kernel_driver_is_detached_and_given_back_on_close():
    import usb.core

    with Emulator(pace="unpaced", kernel_driver=True) as emu:
        with kd.open(backend=emu):
            pass
        camera = usb.core.find(idVendor=0x045E, idProduct=0x02AE, backend=emu.backend)
        assert camera.is_kernel_driver_active(0)


def test_urls_open_owned_emulators_and_bad_urls_are_refused():
    with kd.open("emu://pattern?seed=3&pace=unpaced&model=k4w") as dev:
        assert dev.model == "k4w"
        emu = dev._owned
        with dev.start_depth() as depth:
            depth.read(timeout=5.0)
    assert emu._closed
    with pytest.raises(ValueError, match="unknown device URL"):
        kd.open("tcp://robot")
    with pytest.raises(ValueError):
        kd.open("emu://pattern?colour=blue")


@pytest.mark.parametrize("seed", range(8))
def test_frames_cut_by_an_unplug_are_faulted_and_every_clean_one_was_delivered(seed):
    with Emulator(pace="unpaced", seed=seed) as emu, kd.open(backend=emu) as dev:
        delivered = set()
        with dev.start_depth(queue_size=1000) as depth:
            threading.Timer(0.2 + 0.05 * seed, emu.unplug).start()
            with pytest.raises(kd.DeviceGoneError):
                while True:
                    delivered.add(depth.read(timeout=5.0).timestamp)
        history = emu.history("depth")
        assert len(history) > 5
        assert {h.timestamp for h in history if not h.faulted} <= delivered
        assert history[-1].faulted or history[-1].timestamp in delivered
