"""The committed udev rules are exactly what `kinectd udev-rules` prints from the device tables."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from kinect_driver import ids
from kinect_service.udev import rules_text

ROOT = Path(__file__).resolve().parents[1]


def test_committed_rules_equal_the_generated_ones():
    assert (ROOT / "udev" / "60-kinectd.rules").read_text() == rules_text()


def test_every_kinect_device_is_covered_with_uaccess():
    text = rules_text()
    for pid in (0x02AE, 0x02BF, 0x02B0, 0x02AD, 0x02BE, 0x02C3, 0x02BB):
        assert f'ATTR{{idProduct}}=="{pid:04x}"' in text
        assert ids.by_pid(pid) is not None
    assert 'ATTR{idProduct}=="02c2"' not in text  # the hub needs no access
    assert text.count('TAG+="uaccess"') == text.count("SUBSYSTEM==")


def test_cli_prints_them():
    out = subprocess.run([sys.executable, "-m", "kinect_service.cli", "udev-rules"], capture_output=True, text=True,
                         check=True)
    assert out.stdout == rules_text()
