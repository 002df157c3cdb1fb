"""JSON payloads of the service (fixed by DESIGN.md): control requests and their errors, status, results.

Every JSON payload carries ``"v": 1``. Requests may omit ``v``; numbers may be int or float. An invalid
request is answered with ``reply_err`` carrying ``{"v": 1, "error": text, "field": name}``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "VERSION",
    "ControlError",
    "RequestError",
    "decode_json",
    "encode_json",
    "error_payload",
    "parse_codec",
    "parse_led",
    "parse_mode",
    "parse_request",
    "parse_tilt",
]

VERSION = 1
TILT_LIMIT_DEG = 27.0
LED_COLORS = ("off", "green", "red", "yellow", "blink_green", "blink_red_yellow")
DEPTH_MODES = ("11bit", "mm")


class RequestError(ValueError):
    """A control request that cannot be carried out; ``field`` names what is wrong."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field

    def payload(self) -> dict[str, Any]:
        return {"v": VERSION, "error": str(self), "field": self.field}


class ControlError(RuntimeError):
    """A control call the service refused; ``reply`` is the service's error JSON."""

    def __init__(self, reply: Mapping[str, Any]) -> None:
        super().__init__(f"{reply.get('error', 'refused')} (field {reply.get('field')})")
        self.reply = dict(reply)
        self.field = reply.get("field")


def encode_json(payload: Mapping[str, Any]) -> bytes:
    return json.dumps({"v": VERSION, **payload}, separators=(",", ":")).encode()


def decode_json(data: bytes, what: str = "payload") -> dict[str, Any]:
    try:
        value = json.loads(data)
    except (ValueError, UnicodeDecodeError) as err:
        raise RequestError(f"{what} is not JSON: {err}", None) from err
    if not isinstance(value, dict):
        raise RequestError(f"{what} must be a JSON object, got {type(value).__name__}", None)
    return value


def error_payload(err: RequestError) -> bytes:
    return json.dumps(err.payload(), separators=(",", ":")).encode()


def parse_request(data: bytes | None, allowed: Iterable[str], required: Iterable[str] = ()) -> dict[str, Any]:
    """The request object, with ``v`` checked and unknown or missing fields refused."""
    request = decode_json(data or b"", "request")
    version = request.pop("v", VERSION)
    if version != VERSION:
        raise RequestError(f"unsupported message version {version!r}; this service speaks v{VERSION}", "v")
    allowed = set(allowed)
    for name in request:
        if name not in allowed:
            raise RequestError(f"unknown field {name!r}; allowed: {', '.join(sorted(allowed))}", name)
    for name in required:
        if name not in request:
            raise RequestError(f"missing field {name!r}", name)
    return request


def _number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RequestError(f"{field} must be a number, got {value!r}", field)
    value = float(value)
    if not math.isfinite(value):
        raise RequestError(f"{field} must be finite, got {value!r}", field)
    return value


def parse_tilt(data: bytes | None) -> float:
    degrees = _number(parse_request(data, ("degrees",), ("degrees",))["degrees"], "degrees")
    if abs(degrees) > TILT_LIMIT_DEG:
        raise RequestError(f"degrees must be within -{TILT_LIMIT_DEG:g}..+{TILT_LIMIT_DEG:g}, got {degrees:g}", "degrees")
    return degrees


def parse_led(data: bytes | None) -> str:
    color = parse_request(data, ("color",), ("color",))["color"]
    if color not in LED_COLORS:
        raise RequestError(f"color must be one of {', '.join(LED_COLORS)}, got {color!r}", "color")
    return color


@dataclass(frozen=True)
class ModeRequest:
    depth: str | None = None
    ir: bool | None = None


def parse_mode(data: bytes | None) -> ModeRequest:
    request = parse_request(data, ("depth", "ir"))
    if not request:
        raise RequestError("give depth and/or ir", "depth")
    depth = request.get("depth")
    if depth is not None and depth not in DEPTH_MODES:
        raise RequestError(f"depth must be one of {', '.join(DEPTH_MODES)}, got {depth!r}", "depth")
    ir = request.get("ir")
    if ir is not None and not isinstance(ir, bool):
        raise RequestError(f"ir must be true or false, got {ir!r}", "ir")
    return ModeRequest(depth, ir)


def parse_codec(data: bytes | None, allowed: Mapping[str, Iterable[str]]) -> dict[str, str]:
    """``{"depth": name, "ir": name}`` (either may be omitted); ``allowed`` maps stream → codec names."""
    request = parse_request(data, ("depth", "ir"))
    if not request:
        raise RequestError("give depth and/or ir", "depth")
    for stream, codec in request.items():
        names = list(allowed[stream])
        if codec not in names:
            raise RequestError(f"{stream} codec must be one of {', '.join(names)}, got {codec!r}", stream)
    return request
