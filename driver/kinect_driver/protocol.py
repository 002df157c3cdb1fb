"""The camera's command protocol and stream tables: pure data and pure functions, no I/O.

Commands travel as vendor control transfers on the camera's endpoint 0: an OUT request carries
``"GM" | len (16-bit words) | opcode | tag`` and a payload of 16-bit little-endian words; the device
answers to IN polls with ``"RB" | len | opcode | tag`` and a payload whose first word is a PrimeSense
status code (0 = ACK). Facts from ``reference/kinect-v1-usb.md`` §2–3.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from .errors import ProtocolError

__all__ = [
    "DEPTH_10BIT",
    "DEPTH_11BIT",
    "IR_10BIT",
    "MODES",
    "NACK_NAMES",
    "AlgorithmParam",
    "Opcode",
    "Register",
    "StreamMode",
    "build_command",
    "parse_reply",
]

COMMAND_MAGIC = b"GM"
REPLY_MAGIC = b"RB"
HEADER_SIZE = 8
#: bmRequestType of a command (vendor, device, OUT) and of a reply poll (vendor, device, IN)
REQUEST_TYPE_OUT = 0x40
REQUEST_TYPE_IN = 0xC0
#: wLength of a reply poll. A poll that returns exactly this many bytes is garbage seen on some USB 3
#: hosts (libfreenect #311) and is polled again.
REPLY_POLL_SIZE = 0x200
#: the device's command buffer: header + payload must stay below it
MAX_COMMAND_SIZE = 0x400


class Opcode(IntEnum):
    """Camera command opcodes (names from PrimeSense's host protocol)."""

    GET_PARAM = 0x02
    SET_PARAM = 0x03
    GET_FIXED_PARAMS = 0x04
    ALGORITHM_PARAMS = 0x16
    CMOS_REGISTER = 0x95


class AlgorithmParam(IntEnum):
    """``param_id`` of an ALGORITHM_PARAMS request, and the reply payload size it must produce."""

    DEPTH_INFO = 0x00  # const shift
    REGISTRATION = 0x40
    PADDING = 0x41


#: expected reply payload sizes (including the 2-byte status word)
ALGORITHM_REPLY_SIZE = {AlgorithmParam.DEPTH_INFO: 4, AlgorithmParam.REGISTRATION: 118, AlgorithmParam.PADDING: 8}
FIXED_PARAMS_REPLY_SIZE = {"1414": 322, "1473": 334, "k4w": 334}
GET_PARAM_REPLY_SIZE = 4
SET_PARAM_REPLY_SIZE = 2


class Register(IntEnum):
    """Camera registers written with SET_PARAM (PrimeSense parameter IDs; values in §2.6)."""

    VIDEO_STREAM = 0x05  # 0 off, 1 colour, 3 IR
    DEPTH_STREAM = 0x06  # 0 off, 2 on
    IMAGE_FORMAT = 0x0C
    IMAGE_RESOLUTION = 0x0D
    IMAGE_FPS = 0x0E
    DEPTH_FORMAT = 0x12  # 3 = 11-bit packed, 2 = 10-bit packed
    DEPTH_RESOLUTION = 0x13  # 1 = 640x480
    DEPTH_FPS = 0x14  # 0x1E = 30
    IR_BRIGHTNESS = 0x15  # PrimeSense DEPTH_AGC; libfreenect's "IR brightness", 1..50
    DEPTH_MIRROR = 0x17
    IR_FORMAT = 0x19  # 0 = 10-bit packed
    IR_RESOLUTION = 0x1A  # 1 = 640x488
    IR_FPS = 0x1B
    IMAGE_MIRROR = 0x47
    IR_MIRROR = 0x48
    PROJECTOR_CYCLE = 0x105  # written 0 before depth or IR start ("disable auto-cycle of projector")
    NEAR_MODE = 0x2EF  # K4W only


DEPTH_STREAM_OFF, DEPTH_STREAM_ON = 0x00, 0x02
VIDEO_STREAM_OFF, VIDEO_STREAM_IR = 0x00, 0x03
RESOLUTION_640 = 0x01
FPS_30 = 0x1E

#: PrimeSense NACK codes (status word of a reply)
NACK_NAMES = {
    1: "unknown error",
    2: "invalid command",
    3: "bad packet CRC",
    4: "bad packet size",
    5: "bad parameters",
    6: "I2C transaction failed",
    7: "file not found",
    8: "file create failure",
    9: "file write failure",
    10: "file delete failure",
    11: "file read failure",
    12: "bad command size",
    13: "not ready",
    14: "overflow",
    15: "overlay not loaded",
    16: "file system locked",
}

# --- iso stream packets (§3) -------------------------------------------------------------------------
PACKET_HEADER_SIZE = 12
PACKET_MAGIC = 0x5242  # bytes "RB" read little-endian
KIND_SOF, KIND_MOF, KIND_EOF = 0x1, 0x2, 0x5
DEPTH_FLAG_BASE, VIDEO_FLAG_BASE = 0x70, 0x80
DEPTH_ENDPOINT, VIDEO_ENDPOINT = 0x82, 0x81
#: the camera's frame clock: 60 MHz device ticks, 30 frames per second
TICKS_PER_SECOND = 60_000_000
TICKS_PER_FRAME = TICKS_PER_SECOND // 30


@dataclass(frozen=True)
class StreamMode:
    """Everything the driver needs to know about one stream format, derived from §2.9 and §3.4."""

    name: str
    stream: str  # "depth" | "ir"
    endpoint: int
    flag_base: int
    width: int
    height: int
    bits: int
    payload_size: int  # payload bytes of every packet but the last
    start: tuple[tuple[int, int], ...]  # register writes that start it, in order
    stop: tuple[tuple[int, int], ...]
    no_reading: int | None  # pixel value meaning "no reading", if the format has one

    @property
    def frame_bytes(self) -> int:
        return self.width * self.height * self.bits // 8

    @property
    def packets_per_frame(self) -> int:
        return math.ceil(self.frame_bytes / self.payload_size)

    @property
    def last_payload_size(self) -> int:
        return self.frame_bytes - (self.packets_per_frame - 1) * self.payload_size

    @property
    def max_packet_size(self) -> int:
        return PACKET_HEADER_SIZE + self.payload_size


def _depth_start(fmt: int) -> tuple[tuple[int, int], ...]:
    return (
        (Register.PROJECTOR_CYCLE, 0),
        (Register.DEPTH_STREAM, DEPTH_STREAM_OFF),
        (Register.DEPTH_FORMAT, fmt),
        (Register.DEPTH_RESOLUTION, RESOLUTION_640),
        (Register.DEPTH_FPS, FPS_30),
        (Register.DEPTH_STREAM, DEPTH_STREAM_ON),
        (Register.DEPTH_MIRROR, 0),
    )


DEPTH_11BIT = StreamMode(
    name="11bit", stream="depth", endpoint=DEPTH_ENDPOINT, flag_base=DEPTH_FLAG_BASE, width=640, height=480,
    bits=11, payload_size=1748, start=_depth_start(3), stop=((Register.DEPTH_STREAM, DEPTH_STREAM_OFF),),
    no_reading=2047,
)
DEPTH_10BIT = StreamMode(
    name="10bit", stream="depth", endpoint=DEPTH_ENDPOINT, flag_base=DEPTH_FLAG_BASE, width=640, height=480,
    bits=10, payload_size=1748, start=_depth_start(2), stop=((Register.DEPTH_STREAM, DEPTH_STREAM_OFF),),
    no_reading=1023,  # presumed (all ones); not established by the reference (§4.4)
)
IR_10BIT = StreamMode(
    name="ir10", stream="ir", endpoint=VIDEO_ENDPOINT, flag_base=VIDEO_FLAG_BASE, width=640, height=488,
    bits=10, payload_size=1908,
    start=(
        (Register.IR_FORMAT, 0),
        (Register.IR_RESOLUTION, RESOLUTION_640),
        (Register.IR_FPS, FPS_30),
        (Register.PROJECTOR_CYCLE, 0),
        (Register.VIDEO_STREAM, VIDEO_STREAM_IR),
        (Register.IR_MIRROR, 0),
    ),
    stop=((Register.VIDEO_STREAM, VIDEO_STREAM_OFF),),
    no_reading=None,
)

MODES = {m.name: m for m in (DEPTH_11BIT, DEPTH_10BIT, IR_10BIT)}

_HEADER = struct.Struct("<2sHHH")


def build_command(opcode: int, tag: int, payload: bytes) -> bytes:
    """The bytes of one command: header then payload (an even number of bytes)."""
    if len(payload) % 2:
        raise ValueError(f"command payload must be whole 16-bit words, got {len(payload)} bytes")
    if len(payload) > MAX_COMMAND_SIZE - HEADER_SIZE:
        raise ValueError(f"command payload of {len(payload)} bytes exceeds the device's buffer")
    return _HEADER.pack(COMMAND_MAGIC, len(payload) // 2, opcode & 0xFFFF, tag & 0xFFFF) + payload


def words(*values: int) -> bytes:
    """Little-endian 16-bit words, the unit of every command payload."""
    return struct.pack(f"<{len(values)}H", *(v & 0xFFFF for v in values))


def parse_reply(data: bytes, opcode: int, tag: int) -> bytes:
    """Validate one reply to the command (opcode, tag) and return its payload (status word included).

    Raises :class:`ProtocolError` naming what is wrong: short reply, magic, opcode, tag, length
    field, or a NACK in the status word.
    """
    if len(data) < HEADER_SIZE:
        raise ProtocolError(f"reply of {len(data)} bytes is shorter than its {HEADER_SIZE}-byte header")
    magic, length_words, r_opcode, r_tag = _HEADER.unpack_from(data)
    if magic != REPLY_MAGIC:
        raise ProtocolError(f"reply magic {magic!r} is not {REPLY_MAGIC!r}")
    if r_tag != tag & 0xFFFF:
        raise ProtocolError(
            f"reply tag {r_tag:#06x} does not answer command tag {tag & 0xFFFF:#06x} "
            "(a late reply to an earlier command?)"
        )
    if r_opcode != opcode:
        raise ProtocolError(f"reply opcode {r_opcode:#06x} does not match command opcode {opcode:#06x}")
    if length_words * 2 != len(data) - HEADER_SIZE:
        raise ProtocolError(
            f"reply length field says {length_words * 2} payload bytes but {len(data) - HEADER_SIZE} arrived"
        )
    payload = bytes(data[HEADER_SIZE:])
    if len(payload) >= 2:
        status = payload[0] | payload[1] << 8
        if status:
            name = NACK_NAMES.get(status, "unknown code")
            raise ProtocolError(f"camera refused opcode {opcode:#06x}: NACK {status} ({name})")
    return payload
