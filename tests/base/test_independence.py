"""The base emulator is a second, independent implementation of CAN Simple: it imports nothing from the
driver outside ``base_driver.emulator`` (so a misreading of the protocol on one side shows up as a
disagreement in the tests, not as the same mistake on both sides)."""

from __future__ import annotations

import ast
from pathlib import Path

import base_driver.emulator as package

ROOT = Path(package.__file__).parent


def imports(path: Path) -> list[tuple[int, str]]:
    """Absolute names a module imports; relative imports resolved inside base_driver.emulator."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ["base_driver", "emulator"][: max(0, 2 - (node.level - 1))]
                names.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
            else:
                names.append((node.lineno, node.module or ""))
    return names


def offending(root: Path) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        for line, name in imports(path):
            parts = name.split(".")
            if parts[0] == "base_driver" and (len(parts) == 1 or parts[1] != "emulator"):
                out.append(f"{path.name}:{line} imports {name}")
    return out


def test_the_emulator_does_not_import_the_driver():
    assert len(list(ROOT.rglob("*.py"))) >= 2
    assert offending(ROOT) == []


def test_the_check_catches_a_driver_import(tmp_path):
    (tmp_path / "bad.py").write_text("from base_driver.cansimple import Cmd\nfrom .. import kinematics\n"
                                     "import base_driver\nfrom . import emulator\n")
    assert len(offending(tmp_path)) == 3

