"""The emulator in another process (``kinectd emulate … --socket``), opened as ``emu+unix://``: the
driver's whole path — pyusb's real core, the iso engine, assembly — over the process link."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import usb.core

import kinect_driver as kd
from kinect_driver.emulator import T0, Emulator, frame_for
from kinect_driver.emulator.client import EmulatorClient
from kinect_driver.emulator.link import Link, LinkClosed

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(120)


class EmulatorProcess:
    """``kinectd emulate URL --socket PATH`` in a subprocess, up once it printed its first line."""

    def __init__(self, url: str, path: Path) -> None:
        self.path = path
        self.popen = subprocess.Popen([sys.executable, "-m", "kinect_service.cli", "emulate", url, "--socket", str(path),
                                       "--status-every", "3600"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        first = self.popen.stdout.readline()
        assert first.startswith("emulating Kinect"), first + self.popen.stdout.read()
        self.url = f"emu+unix://{path}"

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait(10)

    def stop(self) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        return self.popen.wait(15)


@pytest.fixture
def emulators(tmp_path) -> Iterator:
    started: list[EmulatorProcess] = []

    def start(url: str = "emu://pattern?seed=3", name: str = "kinect.sock") -> EmulatorProcess:
        proc = EmulatorProcess(url, tmp_path / name)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.kill()


def test_frames_from_another_process_are_exactly_what_the_emulator_sent_and_control_works(emulators):
    server = emulators()
    with Emulator(scene="pattern", seed=3) as same:
        serial = same.serial
    with kd.open(server.url) as dev:
        assert dev.serial == serial and dev.model == "1414"
        with dev.start_depth("11bit") as depth, dev.start_ir() as ir:
            frames = [depth.read(timeout=5.0) for _ in range(10)]
            irs = [ir.read(timeout=5.0) for _ in range(3)]
            lost = depth.stats.packets_lost + ir.stats.packets_lost
        dev.set_tilt(10)  # the motor, by control transfers over the link
        deadline = time.monotonic() + 10
        while dev.get_tilt_state().angle_deg < 9 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert dev.get_tilt_state().angle_deg == pytest.approx(10, abs=1)
    for frame in frames[-5:]:  # recomputed here from (scene, seed, stream, index)
        k = (frame.timestamp - T0["depth"]) // 2_000_000
        assert np.array_equal(frame.data, frame_for("pattern", 3, "depth", "11bit", k)), f"depth frame {frame.seq}"
    k = (irs[-1].timestamp - T0["ir"]) // 2_000_000
    assert np.array_equal(irs[-1].data, frame_for("pattern", 3, "ir", "ir", k))
    assert lost == 0
    assert server.stop() == 0  # the emulator process ends cleanly on Ctrl-C


def test_usb_errors_cross_the_link_as_the_in_process_emulator_raises_them(emulators):
    server = emulators("emu://pattern?access=denied")
    with Emulator(scene="pattern", access="denied") as local, EmulatorClient.from_url(server.url) as remote:
        outcomes = []
        for backend in (local.backend, remote.backend):
            camera = usb.core.find(idVendor=0x045E, idProduct=0x02AE, backend=backend)
            assert camera is not None and camera.idProduct == 0x02AE
            with pytest.raises(usb.core.USBError) as caught:
                camera.set_configuration()
            outcomes.append((type(caught.value), caught.value.errno, caught.value.backend_error_code))
        assert outcomes[0] == outcomes[1] and outcomes[0][1] == 13  # EACCES: no udev rule
        with pytest.raises(kd.UsbAccessError, match="udev"):  # the driver's own error, as for a real Kinect
            kd.open(backend=remote)


def test_killing_the_emulator_process_is_an_unplug_and_restarting_it_a_replug(emulators):
    server = emulators()
    client = EmulatorClient.from_url(server.url)
    try:
        with kd.open(backend=client) as dev, dev.start_depth("11bit") as depth:
            depth.read(timeout=5.0)
            server.kill()
            killed = time.monotonic()
            with pytest.raises(kd.DeviceGoneError):
                while time.monotonic() - killed < 10:
                    depth.read(timeout=1.0)
            noticed = time.monotonic() - killed
        assert noticed < 5.0, noticed
        assert kd.list_devices(client) == []  # the bus is empty while the emulator is away
        again = emulators()  # the same socket path
        assert again.path == server.path
        found = kd.list_devices(client)
        assert [d.model for d in found] == ["1414"]
        with kd.open(backend=client) as dev, dev.start_depth("11bit") as depth:
            frame = depth.read(timeout=5.0)
            k = (frame.timestamp - T0["depth"]) // 2_000_000
            assert np.array_equal(frame.data, frame_for("pattern", 3, "depth", "11bit", k))
    finally:
        client.close()


def test_one_driver_at_a_time_and_garbage_on_the_socket_drops_only_that_connection(emulators):
    server = emulators()
    with kd.open(server.url) as dev:
        with pytest.raises(ConnectionRefusedError, match="in use by another driver"):
            EmulatorClient.from_url(server.url)
        assert dev.get_tilt_state() is not None  # the first driver is unaffected
    # bytes that are not a message: the server drops that connection and serves the next one
    deadline = time.monotonic() + 10
    while True:
        with socket.socket(socket.AF_UNIX) as raw:
            raw.settimeout(5)
            raw.connect(str(server.path))
            link = Link(raw)
            greeting, _ = link.recv()
            if greeting[0] == "busy":  # the first driver's connection is still being closed
                assert time.monotonic() < deadline, greeting
                time.sleep(0.1)
                continue
            assert greeting[0] == "hello" and greeting[1]["serial"] == dev.serial
            raw.sendall(b"\x08\x00\x00\x00\x00\x00\x00\x00not pickle")
            with pytest.raises(LinkClosed):
                link.recv()  # the server closed it
            break
    with kd.open(server.url) as dev, dev.start_depth("11bit") as depth:
        assert depth.read(timeout=5.0).data.shape == (480, 640)


def test_a_bad_url_and_a_missing_socket_are_clear(tmp_path):
    with pytest.raises(ValueError, match="emu\\+unix"):
        EmulatorClient.from_url("emu+unix://")
    with EmulatorClient.from_url(f"emu+unix://{tmp_path}/nothing.sock") as client:
        assert not client.connected and client.serial is None
        assert kd.list_devices(client) == []  # no emulator yet: an empty bus, as with no Kinect plugged in
