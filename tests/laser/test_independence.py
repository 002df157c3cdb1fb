"""The laser emulator is a second, independent implementation of SCIP 2.0: it imports nothing from the
driver outside ``laser_driver.emulator``."""

from __future__ import annotations

from pathlib import Path

import laser_driver.emulator as package

from tests.independence import offending as _offending

ROOT = Path(package.__file__).parent


def offending(root: Path) -> list[str]:
    return _offending(root, "laser_driver")


def test_the_emulator_does_not_import_the_driver():
    assert len(list(ROOT.rglob("*.py"))) >= 5
    assert offending(ROOT) == []


def test_the_check_catches_a_driver_import(tmp_path):
    (tmp_path / "bad.py").write_text("from laser_driver.scip import decode\nfrom .. import scan\n")
    assert len(offending(tmp_path)) == 2
