"""emu:// URLs: defaults, every parameter, errors naming the parameter."""

from __future__ import annotations

from pathlib import Path

import pytest

from kinect_driver.emulator import Emulator, Faults, parse_url

REAL = Path("/work/shared/data/real/7scenes_redkitchen_tsdf_fusion")


def test_defaults():
    u = parse_url("emu://pattern")
    assert (u.scene, u.seed, u.model, u.pace) == ("pattern", 1, "1414", "realtime")
    assert u.faults == Faults()
    assert (u.kernel_driver, u.access, u.provide_firmware) == (True, "ok", True)


def test_every_parameter():
    u = parse_url("emu://pattern?seed=7&model=k4w&pace=unpaced&loss=0.001&duplicate=0.002&reorder=0.003"
                  "&corrupt=0.004&truncate=0.005&stall_ms=20&unplug_at_s=5&replug_at_s=7&fault_seed=9"
                  "&kernel_driver=0&access=denied&provide_firmware=false")
    assert (u.seed, u.model, u.pace) == (7, "k4w", "unpaced")
    assert u.faults == Faults(loss=0.001, duplicate=0.002, reorder=0.003, corrupt=0.004, truncate=0.005,
                              stall_ms=20, unplug_at_s=5.0, replug_at_s=7.0, seed=9)
    assert (u.kernel_driver, u.access, u.provide_firmware) == (False, "denied", False)


@pytest.mark.parametrize("url,name", [
    ("emu://pattern?speed=3", "speed"),
    ("emu://pattern?dir=/tmp", "dir"),            # a replay parameter on another scene
    ("emu://pattern?seed=x", "seed"),
    ("emu://pattern?seed=1&seed=2", "seed"),
    ("emu://pattern?model=1517", "model"),
    ("emu://pattern?pace=fast", "pace"),
    ("emu://pattern?loss=2", "loss"),
    ("emu://pattern?loss=", "loss"),
    ("emu://pattern?fault_seed=-1", "fault_seed"),
    ("emu://pattern?replug_at_s=3", "replug_at_s"),
    ("emu://pattern?kernel_driver=maybe", "kernel_driver"),
    ("emu://replay?dir=/x&scal=1", "scal"),
])
def test_errors_name_the_parameter(url, name):
    with pytest.raises(ValueError, match=name):
        parse_url(url)


def test_not_an_emu_url():
    for url in ("usb://0", "emu://", "emu://pattern#x"):
        with pytest.raises(ValueError):
            parse_url(url)


def test_scene_names_and_paths():
    assert parse_url("emu:///abs/scene.json").scene == "/abs/scene.json"
    assert parse_url("emu://pattern/").scene == "pattern"
    u = parse_url("emu://replay?dir=/data/x&scale=5")
    assert u.scene == "replay" and u.scene_params == {"dir": "/data/x", "scale": 5.0}
    with pytest.raises(ValueError, match="scene"):
        Emulator.from_url("emu:///abs/scene.json")


def test_from_url_builds_the_emulator():
    with Emulator.from_url("emu://pattern?seed=3&model=1473&pace=unpaced&loss=0.5&fault_seed=4") as emu:
        assert (emu.seed, emu.model, emu.pace) == (3, "1473", "unpaced")
        assert emu.faults.loss == 0.5 and emu.faults.seed == 4
    with Emulator.from_url("emu://pattern") as emu:
        assert emu.pace == "realtime"


@pytest.mark.skipif(not REAL.is_dir(), reason="real frames not present")
def test_replay_url():
    with Emulator.from_url(f"emu://replay?dir={REAL}&scale=1&pace=unpaced") as emu:
        assert emu.scene.name == "replay" and len(emu.scene.files) == 25


def test_constructor_validation():
    for kwargs, name in [({"model": "x"}, "model"), ({"pace": "x"}, "pace"), ({"seed": -1}, "seed"),
                         ({"access": "maybe"}, "access"), ({"faults": {"loss": 1}}, "faults")]:
        with pytest.raises(ValueError, match=name):
            Emulator(**kwargs)
