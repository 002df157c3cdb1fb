"""Benchmarks behind ``kinectd bench NAME`` and ``make bench``; each prints JSON lines of figures.

Every benchmark is a module here with ``add_arguments(parser)`` and ``run(args) -> int``; ``NAMES`` lists
them in the order ``make bench`` runs them.
"""

from __future__ import annotations

import importlib
import json
from types import ModuleType

__all__ = ["NAMES", "emit", "load"]

NAMES = ("driver", "codecs", "emulator", "perception", "service", "viewer", "laser", "base")


def load(name: str) -> ModuleType | None:
    """The benchmark module, or None if that benchmark does not exist yet."""
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as err:
        if err.name == f"{__name__}.{name}":
            return None
        raise


def emit(bench: str, metric: str, value: float, **extra: object) -> None:
    """One figure as one JSON line: {"bench", "metric", "value", ...}."""
    print(json.dumps({"bench": bench, "metric": metric, "value": round(value, 4), **extra}), flush=True)
