"""The emulated world (``docs/scenes.md``): rooms, boxes and walking people, rendered to Kinect-like
depth and IR, with per-frame ground truth.

One module per concern:

* :mod:`.schema`: the scene file schema (frozen dataclasses) and its validator (:class:`SceneError`);
* :mod:`.bodies`: scripted paths, the walking gait, articulated capsule bodies;
* :mod:`.geometry`: the camera pose and rays from the emulated camera's calibration;
* :mod:`.render`: ray casting floors, walls, boxes and capsules into a z-buffer;
* :mod:`.measure`: projector shadows, holes, noise and 11-bit quantisation (the calibrated model);
* :mod:`.ir`: IR frames of the projected dot pattern;
* :mod:`.truth`: labels and per-object ground truth;
* :mod:`.world`: :class:`WorldScene`, a scene as the emulator renders it.

Built-in scenes (``builtin/*.json``, each at least 60 s): ``empty_room``, ``walk``, ``crossing``, ``chase``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .schema import SceneError, SceneSpec, load_spec, parse_spec
from .world import WorldScene

__all__ = ["BUILTIN_WORLDS", "SceneError", "SceneSpec", "WorldScene", "builtin_path", "is_scene_path",
           "load_scene", "load_spec", "parse_spec", "scene_from_mapping"]

BUILTIN_WORLDS = ("empty_room", "walk", "crossing", "chase")
_BUILTIN_DIR = Path(__file__).resolve().parent / "builtin"


def builtin_path(name: str) -> Path:
    """The JSON file of a built-in scene (ValueError for an unknown name)."""
    if name not in BUILTIN_WORLDS:
        raise ValueError(f"unknown built-in world {name!r}; built-in worlds: {list(BUILTIN_WORLDS)}")
    return _BUILTIN_DIR / f"{name}.json"


def is_scene_path(name: str) -> bool:
    """True if a scene name is meant as a file path (it has a '/' or ends in '.json')."""
    return "/" in name or name.endswith(".json")


def load_scene(name_or_path: str | Path, seed: int = 1) -> WorldScene:
    """A built-in world by name, or a scene file by path.

    Raises:
        SceneError: the file is missing or does not follow the schema (the error names the field).
    """
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_WORLDS:
        return WorldScene(load_spec(builtin_path(name_or_path)), seed)
    return WorldScene(load_spec(name_or_path), seed)


def scene_from_mapping(data: Any, seed: int = 1, source: str | None = None) -> WorldScene:
    """A world from an already parsed scene (a dict as in a scene file)."""
    return WorldScene(parse_spec(data, source), seed)
