"""Scene files: the JSON schema as frozen dataclasses, and the validator (``docs/scenes.md``).

World frame: metres, x forward (the robot's initial heading), y left, z up, the floor at z = 0; yaw
angles are degrees counter-clockwise seen from above, 0 = along +x. Every error is a
:class:`SceneError` naming the offending field with a path such as ``people[0].path[2].to``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_OBJECTS",
    "BoxSpec",
    "LaserSpec",
    "PersonSpec",
    "PlaneSpec",
    "PoseSpec",
    "SceneError",
    "SceneSpec",
    "SensorSpec",
    "Step",
    "load_spec",
    "parse_spec",
]

MAX_OBJECTS = 250      # object ids are labels: keep them well inside int16
TILT_LIMIT_DEG = 27.0  # the motor's mechanical range


class SceneError(ValueError):
    """A scene file that does not follow the schema. ``field`` is the offending field's path."""

    def __init__(self, field: str, message: str, source: str | None = None) -> None:
        self.field = field
        self.source = source
        self.reason = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}" if field else f"{where}{message}")


_REQUIRED = object()


class _Reader:
    """Typed access to one JSON object of the scene file, remembering the keys used."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, Mapping):
            raise SceneError(where or "(top level)", f"must be a JSON object, got {_type(data)}")
        self.data = data
        self.where = where

    def path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        if key not in self.data:
            if default is _REQUIRED:
                raise SceneError(self.path(key), "is required")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _REQUIRED, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> float:
        value = self.raw(key, default)
        if value is default and default is not _REQUIRED:
            return value
        return _number(value, self.path(key), lo, hi, lo_open)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise SceneError(self.path(key), f"must be true or false, got {_show(value)}")
        return value

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise SceneError(self.path(key), f"must be a string, got {_show(value)}")
        return value

    def vector(self, key: str, n: int, default: Any = _REQUIRED, lo: float | None = None,
               lo_open: bool = False) -> tuple[float, ...]:
        value = self.raw(key, default)
        if value is default and default is not _REQUIRED:
            return value
        path = self.path(key)
        if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != n:
            names = "[x, y]" if n == 2 else f"a list of {n} numbers"
            raise SceneError(path, f"must be {names}, got {_show(value)}")
        return tuple(_number(v, f"{path}[{i}]", lo, None, lo_open) for i, v in enumerate(value))

    def items(self, key: str) -> list[Any]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise SceneError(self.path(key), f"must be a list, got {_show(value)}")
        return value

    def done(self, known: Sequence[str]) -> None:
        for key in self.data:
            if key not in known:
                raise SceneError(self.path(str(key)), f"unknown field (known here: {', '.join(known)})")


def _type(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(type(value),
                                                                                        type(value).__name__)


def _show(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (dict, list, str, bool, int, float, type(None))) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _number(value: Any, path: str, lo: float | None, hi: float | None, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(path, f"must be a finite number, got {_show(value)}")
    value = float(value)
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise SceneError(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise SceneError(path, f"must be <= {hi:g}, got {value:g}")
    return value


# -- the schema ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """The Kinect on its robot: IR-camera height above the floor, the motor's initial tilt, and the
    mount's offset and yaw relative to the robot base."""

    height_m: float = 1.0
    tilt_deg: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str) -> SensorSpec:
        r = _Reader(data, where)
        spec = cls(height_m=r.number("height_m", 1.0, 0.05, 5.0),
                   tilt_deg=r.number("tilt_deg", 0.0, -TILT_LIMIT_DEG, TILT_LIMIT_DEG),
                   x_m=r.number("x_m", 0.0), y_m=r.number("y_m", 0.0), yaw_deg=r.number("yaw_deg", 0.0))
        r.done(("height_m", "tilt_deg", "x_m", "y_m", "yaw_deg"))
        return spec


@dataclass(frozen=True, slots=True)
class PoseSpec:
    """A pose on the floor: position and yaw (the robot base's initial pose)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str) -> PoseSpec:
        r = _Reader(data, where)
        spec = cls(x_m=r.number("x_m", 0.0), y_m=r.number("y_m", 0.0), yaw_deg=r.number("yaw_deg", 0.0))
        r.done(("x_m", "y_m", "yaw_deg"))
        return spec


@dataclass(frozen=True, slots=True)
class LaserSpec:
    """Where a laser scanner sits on the robot base (for the laser driver; not rendered)."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    yaw_deg: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str) -> LaserSpec:
        r = _Reader(data, where)
        spec = cls(x_m=r.number("x_m", 0.0), y_m=r.number("y_m", 0.0), z_m=r.number("z_m", 0.0, 0.0),
                   yaw_deg=r.number("yaw_deg", 0.0))
        r.done(("x_m", "y_m", "z_m", "yaw_deg"))
        return spec


def _material(r: _Reader, albedo: float) -> tuple[float, float]:
    return r.number("albedo", albedo, 0.0, 1.0), r.number("dropout", 0.0, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class PlaneSpec:
    """A floor (the infinite horizontal plane at ``z_m``) or a wall (the vertical rectangle standing
    on the segment ``start`` -> ``end``, from ``z_m`` up to ``z_m + height_m``)."""

    kind: str
    name: str
    z_m: float = 0.0
    start: tuple[float, float] | None = None
    end: tuple[float, float] | None = None
    height_m: float | None = None
    albedo: float = 0.6
    dropout: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str, index: int) -> PlaneSpec:
        r = _Reader(data, where)
        kind = r.text("kind")
        if kind == "floor":
            albedo, dropout = _material(r, 0.5)
            spec = cls(kind, r.text("name", f"floor{index}"), z_m=r.number("z_m", 0.0), albedo=albedo,
                       dropout=dropout)
            r.done(("kind", "name", "z_m", "albedo", "dropout"))
            return spec
        if kind == "wall":
            start, end = r.vector("from", 2), r.vector("to", 2)
            if math.dist(start, end) < 0.01:
                raise SceneError(r.path("to"), "must be at least 1 cm away from 'from'")
            albedo, dropout = _material(r, 0.7)
            spec = cls(kind, r.text("name", f"wall{index}"), z_m=r.number("z_m", 0.0), start=start, end=end,
                       height_m=r.number("height_m", 2.8, 0.0, None, lo_open=True), albedo=albedo, dropout=dropout)
            r.done(("kind", "name", "from", "to", "z_m", "height_m", "albedo", "dropout"))
            return spec
        raise SceneError(r.path("kind"), f"must be 'floor' or 'wall', got {_show(kind)}")


@dataclass(frozen=True, slots=True)
class BoxSpec:
    """A box standing at ``center`` [x, y], ``size`` [length along its yaw, width, height], its base at
    ``z_m``, turned by ``yaw_deg``."""

    name: str
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw_deg: float = 0.0
    z_m: float = 0.0
    albedo: float = 0.6
    dropout: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str, index: int) -> BoxSpec:
        r = _Reader(data, where)
        albedo, dropout = _material(r, 0.6)
        spec = cls(name=r.text("name", f"box{index}"), center=r.vector("center", 2),
                   size=r.vector("size", 3, lo=0.0, lo_open=True), yaw_deg=r.number("yaw_deg", 0.0),
                   z_m=r.number("z_m", 0.0), albedo=albedo, dropout=dropout)
        r.done(("name", "center", "size", "yaw_deg", "z_m", "albedo", "dropout"))
        return spec


@dataclass(frozen=True, slots=True)
class Step:
    """One step of a person's script. ``kind`` is:

    * ``"at"``: start at ``point`` facing ``heading_deg`` (the first step, and only there);
    * ``"to"``: turn to face ``point``, then walk there at ``speed_mps`` (None: the person's speed);
    * ``"pause"``: stand still for ``seconds``;
    * ``"turn"``: turn on the spot by ``degrees`` (counter-clockwise positive);
    * ``"face"``: turn on the spot to the absolute heading ``degrees``.
    """

    kind: str
    point: tuple[float, float] | None = None
    heading_deg: float = 0.0
    speed_mps: float | None = None
    seconds: float = 0.0
    degrees: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str, first: bool) -> Step:
        r = _Reader(data, where)
        kinds = [key for key in ("at", "to", "pause_s", "turn_deg", "face_deg") if r.has(key)]
        if len(kinds) != 1:
            found = f"found {kinds}" if kinds else "found none"
            raise SceneError(where, f"a step needs exactly one of 'at', 'to', 'pause_s', 'turn_deg', 'face_deg' ({found})")
        kind = kinds[0]
        if first and kind != "at":
            raise SceneError(where, "the first step of a path must be {\"at\": [x, y]}")
        if not first and kind == "at":
            raise SceneError(r.path("at"), "only the first step may be 'at' (people do not teleport); use 'to'")
        if kind == "at":
            step = cls("at", point=r.vector("at", 2), heading_deg=r.number("heading_deg", 0.0))
            r.done(("at", "heading_deg"))
        elif kind == "to":
            step = cls("to", point=r.vector("to", 2), speed_mps=r.number("speed_mps", None, 0.05, 4.0))
            r.done(("to", "speed_mps"))
        elif kind == "pause_s":
            step = cls("pause", seconds=r.number("pause_s", lo=0.0))
            r.done(("pause_s",))
        elif kind == "turn_deg":
            step = cls("turn", degrees=r.number("turn_deg"))
            r.done(("turn_deg",))
        else:
            step = cls("face", degrees=r.number("face_deg"))
            r.done(("face_deg",))
        return step


@dataclass(frozen=True, slots=True)
class PersonSpec:
    """A person: body size, walking speed, and the scripted path."""

    name: str
    path: tuple[Step, ...]
    height_m: float = 1.75
    build: float = 1.0
    speed_mps: float = 1.2
    target: bool = False
    loop: bool = True
    albedo: float = 0.55
    dropout: float = 0.0

    @classmethod
    def parse(cls, data: Any, where: str, index: int) -> PersonSpec:
        r = _Reader(data, where)
        steps = r.items("path")
        if not steps:
            raise SceneError(r.path("path"), "must list at least the starting step {\"at\": [x, y]}")
        path = tuple(Step.parse(step, f"{r.path('path')}[{i}]", i == 0) for i, step in enumerate(steps))
        albedo, dropout = _material(r, 0.55)
        spec = cls(name=r.text("name", f"person{index}"), path=path, height_m=r.number("height_m", 1.75, 0.8, 2.3),
                   build=r.number("build", 1.0, 0.6, 1.6), speed_mps=r.number("speed_mps", 1.2, 0.05, 4.0),
                   target=r.boolean("target", False), loop=r.boolean("loop", True), albedo=albedo, dropout=dropout)
        r.done(("name", "path", "height_m", "build", "speed_mps", "target", "loop", "albedo", "dropout"))
        return spec


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """A whole scene. Object ids (the truth labels) are 1, 2, ... in the order planes, boxes, people."""

    duration_s: float
    name: str = "scene"
    description: str = ""
    noise: bool = True
    sensor: SensorSpec = SensorSpec()
    robot: PoseSpec = PoseSpec()
    laser: LaserSpec | None = None
    planes: tuple[PlaneSpec, ...] = ()
    boxes: tuple[BoxSpec, ...] = ()
    people: tuple[PersonSpec, ...] = ()
    source: str | None = None

    FIELDS = ("name", "description", "duration_s", "noise", "sensor", "robot", "laser", "planes", "boxes",
              "people")

    @property
    def objects(self) -> list[tuple[int, str, PlaneSpec | BoxSpec | PersonSpec]]:
        """(id, truth kind, spec) of every object, in id order."""
        out: list[tuple[int, str, PlaneSpec | BoxSpec | PersonSpec]] = []
        for plane in self.planes:
            out.append((len(out) + 1, plane.kind, plane))
        for box in self.boxes:
            out.append((len(out) + 1, "box", box))
        for person in self.people:
            out.append((len(out) + 1, "person", person))
        return out


def parse_spec(data: Any, source: str | None = None) -> SceneSpec:
    """Validate a scene (the parsed JSON) into a :class:`SceneSpec`.

    Raises:
        SceneError: naming the first field that does not follow the schema.
    """
    try:
        r = _Reader(data, "")
        laser = r.raw("laser", None)
        spec = SceneSpec(
            name=r.text("name", Path(source).stem if source else "scene"),
            description=r.text("description", ""),
            duration_s=r.number("duration_s", lo=0.0, hi=86400.0, lo_open=True),
            noise=r.boolean("noise", True),
            sensor=SensorSpec.parse(r.raw("sensor", {}), "sensor"),
            robot=PoseSpec.parse(r.raw("robot", {}), "robot"),
            laser=None if laser is None else LaserSpec.parse(laser, "laser"),
            planes=tuple(PlaneSpec.parse(p, f"planes[{i}]", i) for i, p in enumerate(r.items("planes"))),
            boxes=tuple(BoxSpec.parse(b, f"boxes[{i}]", i) for i, b in enumerate(r.items("boxes"))),
            people=tuple(PersonSpec.parse(p, f"people[{i}]", i) for i, p in enumerate(r.items("people"))),
            source=source,
        )
        r.done(SceneSpec.FIELDS)
        _check_whole(spec)
    except SceneError as err:
        if source is not None and err.source is None:
            raise SceneError(err.field, err.reason, source) from None
        raise
    return spec


def _check_whole(spec: SceneSpec) -> None:
    objects = spec.objects
    if len(objects) > MAX_OBJECTS:
        raise SceneError("people", f"a scene holds at most {MAX_OBJECTS} objects, this one {len(objects)}")
    seen: dict[str, str] = {}
    groups = (("planes", spec.planes), ("boxes", spec.boxes), ("people", spec.people))
    for group, items in groups:
        for i, item in enumerate(items):
            if item.name in seen:
                raise SceneError(f"{group}[{i}].name", f"{item.name!r} is already the name of {seen[item.name]}")
            seen[item.name] = f"{group}[{i}]"
    targets = [i for i, p in enumerate(spec.people) if p.target]
    if len(targets) > 1:
        raise SceneError(f"people[{targets[1]}].target", f"only one person may be the target (people[{targets[0]}] is)")


def load_spec(path: str | Path) -> SceneSpec:
    """Read and validate a scene file.

    Raises:
        SceneError: the file is missing, is not JSON, or does not follow the schema.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise SceneError("", f"cannot read scene file: {err.strerror or err}", str(p)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise SceneError("", f"not valid JSON: {err.msg} at line {err.lineno} column {err.colno}", str(p)) from None
    return parse_spec(data, str(p))
