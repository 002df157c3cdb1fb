"""``emu://`` URLs (DESIGN.md): the emulator's configuration as one string.

``emu://SCENE?seed=1&model=1414&pace=realtime&loss=0.001&duplicate=0&reorder=0&corrupt=0&truncate=0
&stall_ms=0&unplug_at_s=5&replug_at_s=7&fault_seed=1`` and ``emu://replay?dir=PATH&scale=1``. SCENE is
a built-in name (``pattern``, ``replay``, ``empty_room``, ``walk``, ``crossing``, ``chase``) or a scene
file path (``emu:///abs/scene.json``).
Defaults are the constructor's, except ``pace``, which is ``realtime`` for URLs. Also accepted:
``kernel_driver`` (0/1), ``access`` (ok/denied), ``provide_firmware`` (0/1), ``usb_used`` (bytes per
microframe of the USB controller's periodic bandwidth other devices already hold; 6000 is all). Unknown or repeated
parameters and bad values raise ValueError naming the parameter.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qsl, unquote, urlsplit

from .constants import MODELS
from .controller import HIGH_SPEED_PERIODIC_BYTES, HostController
from .faults import Faults

SCENE_PARAMS = {"replay": ("dir", "scale")}
_FAULT_PARAMS = {"loss": "loss", "duplicate": "duplicate", "reorder": "reorder", "corrupt": "corrupt",
                 "truncate": "truncate", "stall_ms": "stall_ms", "unplug_at_s": "unplug_at_s",
                 "replug_at_s": "replug_at_s", "fault_seed": "seed"}
_COMMON = ("seed", "model", "pace", "kernel_driver", "access", "provide_firmware", "usb_used")


@dataclass(frozen=True)
class EmulatorUrl:
    """A parsed ``emu://`` URL: keyword arguments for :class:`~kinect_driver.emulator.Emulator`."""

    scene: str
    seed: int = 1
    model: str = "1414"
    pace: str = "realtime"
    faults: Faults = field(default_factory=Faults)
    kernel_driver: bool = True
    access: str = "ok"
    provide_firmware: bool = True
    usb_used: int = 0
    scene_params: dict[str, Any] = field(default_factory=dict)

    def kwargs(self) -> dict[str, Any]:
        return {"scene": self.scene, "seed": self.seed, "model": self.model, "pace": self.pace,
                "faults": self.faults, "kernel_driver": self.kernel_driver, "access": self.access,
                "provide_firmware": self.provide_firmware, "scene_params": dict(self.scene_params),
                "controller": HostController(used_elsewhere=self.usb_used)}


def _int(name: str, text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise ValueError(f"emu:// parameter {name!r} must be an integer, got {text!r}") from None


def _float(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"emu:// parameter {name!r} must be a number, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"emu:// parameter {name!r} must be finite, got {text!r}")
    return value


def _bool(name: str, text: str) -> bool:
    lowered = text.lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"emu:// parameter {name!r} must be 0/1/true/false, got {text!r}")


def _choice(options: tuple[str, ...]) -> Callable[[str, str], str]:
    def parse(name: str, text: str) -> str:
        if text not in options:
            raise ValueError(f"emu:// parameter {name!r} must be one of {list(options)}, got {text!r}")
        return text
    return parse


_PARSERS: dict[str, Callable[[str, str], Any]] = {
    "seed": _int, "model": _choice(MODELS), "pace": _choice(("realtime", "unpaced")),
    "kernel_driver": _bool, "access": _choice(("ok", "denied")), "provide_firmware": _bool,
    "loss": _float, "duplicate": _float, "reorder": _float, "corrupt": _float, "truncate": _float,
    "stall_ms": _float, "unplug_at_s": _float, "replug_at_s": _float, "fault_seed": _int,
    "dir": lambda name, text: text, "scale": _float, "usb_used": _int,
}


def parse_url(url: str) -> EmulatorUrl:
    """Parse an ``emu://`` URL; ValueError (naming the parameter) for anything not understood."""
    if not isinstance(url, str):
        raise ValueError(f"emulator URL must be a string, got {type(url).__name__}")
    parts = urlsplit(url)
    if parts.scheme != "emu":
        raise ValueError(f"not an emu:// URL: {url!r}")
    if parts.fragment:
        raise ValueError(f"emu:// URLs take no fragment: {url!r}")
    # emu://pattern names a built-in; emu:///abs/scene.json or emu://./rel/scene.json a file.
    scene = unquote(parts.netloc if parts.path in ("", "/") else parts.netloc + parts.path)
    if not scene:
        raise ValueError(f"emu:// URL names no scene: {url!r}")
    allowed = set(_COMMON) | set(_FAULT_PARAMS) | set(SCENE_PARAMS.get(scene, ()))
    seen: dict[str, Any] = {}
    for name, text in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
        if name not in allowed:
            hint = "" if name not in _PARSERS else f" (not a parameter of scene {scene!r})"
            raise ValueError(f"unknown emu:// parameter {name!r}{hint}; known: {sorted(allowed)}")
        if name in seen:
            raise ValueError(f"emu:// parameter {name!r} given twice")
        if text == "":
            raise ValueError(f"emu:// parameter {name!r} has no value")
        seen[name] = _PARSERS[name](name, text)
    fault_args = {_FAULT_PARAMS[k]: v for k, v in seen.items() if k in _FAULT_PARAMS}
    if "stall_ms" in fault_args and float(fault_args["stall_ms"]).is_integer():
        fault_args["stall_ms"] = int(fault_args["stall_ms"])
    try:
        faults = Faults(**fault_args)
    except ValueError as err:
        message = str(err).replace("Faults.seed", "fault_seed").replace("Faults.", "")
        raise ValueError(f"emu:// parameter {message}") from None
    scene_params = {k: seen[k] for k in SCENE_PARAMS.get(scene, ()) if k in seen}
    common = {k: seen[k] for k in _COMMON if k in seen}
    if not 0 <= common.get("usb_used", 0) <= HIGH_SPEED_PERIODIC_BYTES:
        raise ValueError(f"emu:// parameter 'usb_used' must be in [0, {HIGH_SPEED_PERIODIC_BYTES}] bytes per "
                         f"microframe, got {common['usb_used']}")
    return EmulatorUrl(scene=scene, faults=faults, scene_params=scene_params, **common)
