"""The emulator is a second, independent implementation: it must not import the driver."""

from __future__ import annotations

import ast
from pathlib import Path

import kinect_driver.emulator as package

ROOT = Path(package.__file__).parent


def package_of(path: Path) -> list[str]:
    """The package a module file belongs to (subpackages of the emulator included)."""
    try:
        inner = path.resolve().parent.relative_to(ROOT.resolve()).parts
    except ValueError:
        inner = ()
    return ["kinect_driver", "emulator", *inner]


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """Absolute names of everything a module imports (relative imports resolved in the package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = package_of(path)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: max(0, len(package) - (node.level - 1))]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.append((node.lineno, module))
            names += [(node.lineno, f"{module}.{alias.name}") for alias in node.names if not node.level]
    return names


def test_no_module_imports_the_driver():
    modules = sorted(ROOT.rglob("*.py"))
    assert len(modules) >= 10
    offending = []
    for path in modules:
        for line, name in imported_modules(path):
            parts = name.split(".")
            if parts[0] == "kinect_driver" and (len(parts) == 1 or parts[1] != "emulator"):
                offending.append(f"{path.name}:{line} imports {name}")
    assert offending == []


def test_relative_imports_resolve_in_subpackages(tmp_path):
    scene = ROOT / "scene" / "geometry.py"
    names = [n for _, n in imported_modules(scene)]
    assert "kinect_driver.emulator.depthmodel" in names and "kinect_driver.emulator.scene.schema" in names


def test_the_scan_catches_driver_imports(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from kinect_driver import protocol\nimport kinect_driver.packets\nfrom .. import unpack\n")
    names = [n for _, n in imported_modules(bad)]
    assert "kinect_driver.protocol" in names and "kinect_driver.packets" in names and "kinect_driver" in names
