"""SCIP 2.0, the Hokuyo URG line protocol: check characters, the 2/3/4-character encodings, replies,
parameter lines and command strings. Pure code: no I/O, no threads, no clocks.

Facts from ``reference/laser-and-base.md`` §1.4–1.8 (Hokuyo's SCIP 2.0 specification and urg_c):

* host → sensor: ``<command><parameters>[;<tag>]`` LF. The tag (≤ 16 letters, digits, space, ``. _ + @``)
  is echoed back, so replies can be matched to requests;
* sensor → host: the echo line, ``<2-char status><check>`` LF, data lines ``<≤ 64 chars><check>`` LF,
  and an empty line (so every reply ends in LF LF);
* check character = ``(byte sum of the line before it) & 0x3F) + 0x30``, always in ``0x30..0x6F``;
* values are cut into 6-bit groups, most significant first, each + 0x30: 2 chars (12 bits, MS/GS
  ranges), 3 chars (18 bits, MD/GD ranges), 4 chars (24 bits, timestamps).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from .errors import ChecksumError, ProtocolError

__all__ = [
    "CHAR_OFFSET",
    "MAX_BLOCK",
    "TIMER_MASK",
    "Reply",
    "SensorParams",
    "SensorStatus",
    "VersionInfo",
    "build_command",
    "check_char",
    "decode",
    "decode_values",
    "encode",
    "parse_lines",
    "parse_params",
    "parse_status",
    "parse_version",
    "scan_command",
    "split_reply",
    "status_text",
]

log = logging.getLogger(__name__)

LF = 0x0A
CHAR_OFFSET = 0x30
#: payload characters per data line (the last line of a reply holds 1..64)
MAX_BLOCK = 64
#: the sensor's millisecond timer has 24 bits (wraps every 16 777.216 s, about 4 h 40 min)
TIMER_BITS = 24
TIMER_MASK = (1 << TIMER_BITS) - 1
#: the longest echo a reply can carry: 15 characters of MD parameters + ';' + a 16-character tag
MAX_ECHO = 32

_TAG = re.compile(r"[A-Za-z0-9 ._+@]{0,16}")


# -- check characters and encodings ----------------------------------------------------------------


def check_char(content: bytes) -> int:
    """The check character of a line's content (everything before the check character)."""
    return (sum(content) & 0x3F) + CHAR_OFFSET


def encode(value: int, width: int) -> bytes:
    """``value`` in SCIP's ``width``-character encoding (2, 3 or 4 characters of 6 bits)."""
    if width not in (2, 3, 4):
        raise ValueError(f"width must be 2, 3 or 4 characters, got {width}")
    if not 0 <= value < 1 << (6 * width):
        raise ValueError(f"{value} does not fit in {width} characters (0..{(1 << (6 * width)) - 1})")
    return bytes(((value >> (6 * (width - 1 - i))) & 0x3F) + CHAR_OFFSET for i in range(width))


def decode(chars: bytes) -> int:
    """The value of one 2/3/4-character group.

    Raises:
        ProtocolError: a character outside ``'0'..'o'`` (0x30–0x6F), or a wrong length.
    """
    if len(chars) not in (2, 3, 4):
        raise ProtocolError(f"an encoded value has 2, 3 or 4 characters, got {len(chars)}: {chars!r}")
    value = 0
    for c in chars:
        d = c - CHAR_OFFSET
        if not 0 <= d < 0x40:
            raise ProtocolError(f"character {chr(c)!r} is outside SCIP's range '0'..'o' in {chars!r}")
        value = (value << 6) | d
    return value


def decode_values(chars: np.ndarray, width: int) -> np.ndarray:
    """Decode a run of ``width``-character values at once (uint8 array of characters → uint32 values).

    Raises:
        ProtocolError: the length is not a multiple of ``width``, or a character is out of range.
    """
    if width not in (2, 3):
        raise ValueError(f"ranges use 2 or 3 characters, got {width}")
    if chars.size % width:
        raise ProtocolError(f"{chars.size} characters do not split into {width}-character values")
    digits = chars - np.uint8(CHAR_OFFSET)          # wraps below 0x30, so one comparison checks both ends
    if digits.size and int(digits.max()) >= 0x40:
        bad = int(chars[int(np.argmax(digits >= 0x40))])
        raise ProtocolError(f"character 0x{bad:02x} is outside SCIP's range '0'..'o' in the scan data")
    groups = digits.reshape(-1, width).astype(np.uint32)
    if width == 3:
        return (groups[:, 0] << 12) | (groups[:, 1] << 6) | groups[:, 2]
    return (groups[:, 0] << 6) | groups[:, 1]


# -- commands --------------------------------------------------------------------------------------


def build_command(command: str, tag: str | None = None) -> bytes:
    """The bytes to send for a command (``"VV"``, ``"MD0044072501000"`` …), with an optional echo tag."""
    if not command.isascii() or not command.isprintable() or ";" in command:
        raise ValueError(f"not a SCIP command: {command!r}")
    if tag is not None:
        if not _TAG.fullmatch(tag):
            raise ValueError(f"a tag is at most 16 letters, digits, spaces or . _ + @; got {tag!r}")
        command = f"{command};{tag}"
    return command.encode("ascii") + b"\n"


def scan_command(first_step: int, last_step: int, cluster: int = 1, *, chars: int = 3, stream: bool = True,
                 interval: int = 0, count: int = 0) -> str:
    """``MD``/``MS`` (``stream``) or ``GD``/``GS`` (one scan) with its fixed-width parameters.

    ``chars`` 3 → MD/GD (18-bit ranges), 2 → MS/GS (12-bit, saturating at 4095 mm). ``interval`` is
    the number of scans skipped between transmitted ones (0–9) and ``count`` the number of scans
    (1–99; 0 = until QT); both only for streams.
    """
    if chars not in (2, 3):
        raise ValueError(f"chars must be 3 (MD/GD) or 2 (MS/GS), got {chars}")
    if not 0 <= first_step <= last_step <= 9999:
        raise ValueError(f"need 0 <= first_step <= last_step <= 9999, got {first_step}..{last_step}")
    if not 0 <= cluster <= 99:
        raise ValueError(f"cluster must be 0..99, got {cluster}")
    name = ("M" if stream else "G") + ("D" if chars == 3 else "S")
    text = f"{name}{first_step:04d}{last_step:04d}{cluster:02d}"
    if stream:
        if not 0 <= interval <= 9:
            raise ValueError(f"interval must be 0..9 scans skipped, got {interval}")
        if not 0 <= count <= 99:
            raise ValueError(f"count must be 0..99 (0 = continuous), got {count}")
        text += f"{interval:d}{count:02d}"
    return text


# -- replies ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply: the echo (the command line as sent, with ``;tag``), the status, and its data lines
    (each still ending in its check character, without LF)."""

    echo: str
    status: str
    lines: tuple[bytes, ...]


def split_reply(block: bytes) -> Reply:
    """A whole reply (ending in LF LF) → :class:`Reply`, the status line's check character verified.

    A one-character status (SCIP 1.1's answer, or a sensor's answer to ``SCIP2.0``) carries no check
    character and is returned as it is.

    Raises:
        ProtocolError: no status line, a status line of the wrong length, or bytes outside ASCII.
        ChecksumError: the status line's check character is wrong.
    """
    if not block.endswith(b"\n\n"):
        raise ProtocolError(f"a reply ends with an empty line; got {block[-8:]!r}")
    parts = block[:-2].split(b"\n")
    if len(parts) < 2:
        raise ProtocolError(f"a reply has an echo and a status line; got {block[:40]!r}")
    echo, status = parts[0], parts[1]
    if len(echo) > MAX_ECHO or not echo.isascii():
        raise ProtocolError(f"not a SCIP echo: {echo[:40]!r}")
    if len(status) == 1:
        return Reply(echo.decode("ascii"), status.decode("ascii", "replace"), tuple(parts[2:]))
    if len(status) != 3:
        raise ProtocolError(f"a status line is 2 characters and a check character; got {status!r}")
    if status[2] != check_char(status[:2]):
        raise ChecksumError(f"status line {status!r} of {echo!r}: check character should be "
                            f"{chr(check_char(status[:2]))!r}", bad_lines=1)
    return Reply(echo.decode("ascii"), status[:2].decode("ascii"), tuple(parts[2:]))


def parse_lines(lines: tuple[bytes, ...], *, strict: bool) -> dict[str, str]:
    """``KEY:value;<check>`` lines (VV, PP, II) → {KEY: value}.

    The check character covers ``KEY:value`` without the ``;``; like urg_c, a check over the line
    including the ``;`` is accepted too. With ``strict=False`` a line with a wrong check character, or
    one that is no ``KEY:value`` line (a known quirk of the classic URG-04LX), is logged and kept or
    skipped instead of raising.

    Raises:
        ChecksumError, ProtocolError: (``strict``) a bad check character, or a line that is no parameter.
    """
    out: dict[str, str] = {}
    for line in lines:
        if len(line) < 3 or b":" not in line:
            if strict:
                raise ProtocolError(f"not a KEY:value line: {line!r}")
            log.warning("ignoring a parameter line that is no KEY:value line: %r", line)
            continue
        content, check = line[:-1], line[-1]
        body = content[:-1] if content.endswith(b";") else content
        if check not in (check_char(body), check_char(content)):
            if strict:
                raise ChecksumError(f"parameter line {line!r}: check character should be {chr(check_char(body))!r}")
            log.warning("parameter line %r has a wrong check character; value kept", line)
        key, _, value = body.partition(b":")
        out[key.decode("ascii", "replace")] = value.decode("ascii", "replace")
    return out


def _int(params: Mapping[str, str], key: str) -> int:
    text = params.get(key)
    if text is None:
        raise ProtocolError(f"the PP reply has no {key} line")
    try:
        return int(text)
    except ValueError as err:
        raise ProtocolError(f"PP {key} is not a number: {text!r}") from err


@dataclass(frozen=True, slots=True)
class VersionInfo:
    """The ``VV`` reply: vendor, product, firmware, protocol and the unit's serial (``SERI``)."""

    vendor: str
    product: str
    firmware: str
    protocol: str
    serial: str
    raw: Mapping[str, str] = field(default_factory=dict, repr=False)


@dataclass(frozen=True, slots=True)
class SensorParams:
    """The ``PP`` reply: the model, the valid distances (mm) and the step geometry.

    Steps count anticlockwise seen from above; step ``afrt`` looks straight ahead; ``amin..amax`` can
    be measured; ``ares`` steps make a full turn; the motor turns at ``scan_rpm``.
    """

    model: str
    dmin_mm: int
    dmax_mm: int
    ares: int
    amin: int
    amax: int
    afrt: int
    scan_rpm: int
    raw: Mapping[str, str] = field(default_factory=dict, repr=False)

    @property
    def scan_period_s(self) -> float:
        """Seconds per revolution (one scan): 0.1 s for a URG-04LX at 600 rpm."""
        return 60.0 / self.scan_rpm

    @property
    def step_rad(self) -> float:
        """The angle between two steps (rad)."""
        return 2.0 * math.pi / self.ares

    def angle_rad(self, step: float) -> float:
        """The direction of a step (rad): 0 straight ahead, positive to the left (anticlockwise)."""
        return (step - self.afrt) * self.step_rad


@dataclass(frozen=True, slots=True)
class SensorStatus:
    """The ``II`` reply. ``time_ms`` is the sensor's timer (None when the line is missing or unreadable)."""

    model: str
    laser_on: bool | None
    scan_speed: str
    measuring_mode: str
    bit_rate: str
    time_ms: int | None
    status: str
    raw: Mapping[str, str] = field(default_factory=dict, repr=False)


def parse_version(lines: tuple[bytes, ...]) -> VersionInfo:
    """The ``VV`` data lines (lenient: wrong check characters are logged, as urg_c accepts them)."""
    p = parse_lines(lines, strict=False)
    return VersionInfo(p.get("VEND", ""), p.get("PROD", ""), p.get("FIRM", ""), p.get("PROT", ""),
                       p.get("SERI", ""), MappingProxyType(p))


def parse_params(lines: tuple[bytes, ...]) -> SensorParams:
    """The ``PP`` data lines (strict: the driver's geometry comes from them).

    Raises:
        ChecksumError, ProtocolError: a damaged line, a missing or inconsistent parameter.
    """
    p = parse_lines(lines, strict=True)
    params = SensorParams(p.get("MODL", ""), _int(p, "DMIN"), _int(p, "DMAX"), _int(p, "ARES"), _int(p, "AMIN"),
                          _int(p, "AMAX"), _int(p, "AFRT"), _int(p, "SCAN"), MappingProxyType(p))
    if not (0 < params.ares <= 9999 and 0 <= params.amin <= params.afrt <= params.amax < 10000
            and 0 <= params.dmin_mm < params.dmax_mm and params.scan_rpm > 0):
        raise ProtocolError(f"inconsistent sensor parameters: {params}")
    return params


def parse_status(lines: tuple[bytes, ...]) -> SensorStatus:
    """The ``II`` data lines (lenient). ``TIME`` is read as 6 hex digits, or as a 4-character value."""
    p = parse_lines(lines, strict=False)
    laser = p.get("LASR", "").strip().upper()
    laser_on = True if laser.startswith("ON") else False if laser.startswith("OFF") else None
    time_text = p.get("TIME", "")
    time_ms: int | None
    try:
        time_ms = int(time_text, 16) if len(time_text) == 6 else decode(time_text.encode("ascii"))
    except (ValueError, ProtocolError):
        time_ms = None
    return SensorStatus(p.get("MODL", ""), laser_on, p.get("SCSP", ""), p.get("MESM", ""), p.get("SBPS", ""),
                        time_ms, p.get("STAT", ""), MappingProxyType(p))


# -- status codes ----------------------------------------------------------------------------------

_COMMON = {
    "0A": "the sensor cannot create the reply",
    "0B": "buffer shortage, or the same command is already being processed",
    "0C": "insufficient parameters",
    "0D": "undefined command",
    "0E": "undefined command",
    "0F": "insufficient parameters",
    "0G": "the tag is longer than 16 characters",
    "0H": "the tag has invalid characters",
    "0I": "the sensor is in firmware-update mode (send RS and power-cycle it)",
}
_SCAN = {
    "01": "start step is not a number",
    "02": "end step is not a number",
    "03": "cluster count is not a number",
    "04": "end step is out of range",
    "05": "end step is smaller than the start step",
    "06": "scan interval is not a number",
    "07": "number of scans is not a number",
    "10": "the laser is off (send BM first)",
}


def status_text(command: str, status: str) -> str:
    """A readable meaning of a status a command was answered with."""
    if status in _COMMON:
        return _COMMON[status]
    if command[:1] in ("M", "G") and status in _SCAN:
        return _SCAN[status]
    if command.startswith("BM") and status == "01":
        return "laser malfunction"
    if status.isdigit():
        n = int(status)
        if 21 <= n <= 49:
            return "processing stopped to verify an error"
        if 50 <= n <= 97:
            return "hardware trouble (laser or motor)"
        if n == 98:
            return "resumed after confirming normal laser operation"
    return "unknown status"
