"""The check behind the emulator-independence tests: which modules under a folder import a driver
package's code from outside its ``emulator`` subpackage (relative imports resolved as if the folder
were ``<package>.emulator``)."""

from __future__ import annotations

import ast
from pathlib import Path


def imports(path: Path, package: str) -> list[tuple[int, str]]:
    """Absolute names a module imports; relative imports resolved inside ``<package>.emulator``."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = [package, "emulator"][: max(0, 2 - (node.level - 1))]
                names.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
            else:
                names.append((node.lineno, node.module or ""))
    return names


def offending(root: Path, package: str) -> list[str]:
    """``file:line imports name`` for every import of ``package`` outside ``package.emulator``."""
    out = []
    for path in sorted(root.rglob("*.py")):
        for line, name in imports(path, package):
            parts = name.split(".")
            if parts[0] == package and (len(parts) == 1 or parts[1] != "emulator"):
                out.append(f"{path.name}:{line} imports {name}")
    return out
