"""The base emulator is a second, independent implementation of CAN Simple: it imports nothing from the
driver outside ``base_driver.emulator`` (so a misreading of the protocol on one side shows up as a
disagreement in the tests, not as the same mistake on both sides)."""

from __future__ import annotations

from pathlib import Path

import base_driver.emulator as package

from tests.independence import offending as _offending

ROOT = Path(package.__file__).parent


def offending(root: Path) -> list[str]:
    return _offending(root, "base_driver")


def test_the_emulator_does_not_import_the_driver():
    assert len(list(ROOT.rglob("*.py"))) >= 2
    assert offending(ROOT) == []


def test_the_check_catches_a_driver_import(tmp_path):
    (tmp_path / "bad.py").write_text("from base_driver.cansimple import Cmd\nfrom .. import kinematics\n"
                                     "import base_driver\nfrom . import emulator\n")
    assert len(offending(tmp_path)) == 3

