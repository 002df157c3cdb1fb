"""The camera's control protocol (reference §2): GM commands in, RB replies out, registers, streams.

Commands arrive as vendor OUT requests (0x40, bRequest 0); replies are polled with vendor IN
requests (0xC0, bRequest 0, wLength 512). Each reply answers "not ready" (zero bytes) for one or two
polls, then comes whole in one transfer; replies queue FIFO, so a late reply stays ahead of the next
command's. Malformed commands get a PrimeSense NACK status word instead of data.

Choices where the reference is silent [unverified]: NACK codes per malformation (below); the
register values accepted (those libfreenect writes, §2.6); power-on register values; reply word 1
of CMOS reads (the register number); the bytes of the fixed-params reply other than the zero-plane
floats (filler words 0x5A5A00nn so a parser reading the wrong offset sees nonsense).
"""

from __future__ import annotations

import random
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass

from .bus import UsbFail
from .constants import (
    ACK,
    CMD_MAGIC,
    EP_DEPTH,
    EP_VIDEO,
    LIBUSB_ERROR_PIPE,
    NACK_BAD_COMMAND_SIZE,
    NACK_BAD_PACKET_SIZE,
    NACK_BAD_PARAMS,
    NACK_INVALID_COMMAND,
    NACK_NOT_READY,
    NACK_UNKNOWN_ERROR,
    OP_ALGORITHM_PARAMS,
    OP_CMOS,
    OP_GET_FIXED_PARAMS,
    OP_GET_PARAM,
    OP_SET_PARAM,
    PARAM_DEPTH_INFO,
    PARAM_PADDING,
    PARAM_REGISTRATION,
    REG_DEPTH_FORMAT,
    REG_DEPTH_FPS,
    REG_DEPTH_MIRROR,
    REG_DEPTH_MODE,
    REG_DEPTH_RESOLUTION,
    REG_IMAGE_FORMAT,
    REG_IMAGE_FPS,
    REG_IMAGE_MIRROR,
    REG_IMAGE_RESOLUTION,
    REG_IR_BRIGHTNESS,
    REG_IR_FORMAT,
    REG_IR_FPS,
    REG_IR_MIRROR,
    REG_IR_RESOLUTION,
    REG_NEAR_MODE,
    REG_PROJECTOR_CYCLE,
    REG_VIDEO_MODE,
    REPLY_MAGIC,
)
from .depthmodel import REGISTRATION_FIELDS, Calibration

COMMAND_FAULTS = ("drop", "late", "bad_magic", "wrong_tag", "wrong_cmd", "bad_length", "short", "len512", "nack")
LATE_REPLY_S = 1.5
MAX_COMMAND_BYTES = 0x400

# Values accepted per register (what libfreenect and the kernel driver write); others -> NACK 5.
ALLOWED_VALUES: dict[int, frozenset[int]] = {
    REG_VIDEO_MODE: frozenset({0, 1, 3}),
    REG_DEPTH_MODE: frozenset({0, 2}),
    REG_IMAGE_FORMAT: frozenset({0, 5}),
    REG_IMAGE_RESOLUTION: frozenset({1, 2}),
    REG_IMAGE_FPS: frozenset({15, 30}),
    REG_DEPTH_FORMAT: frozenset({2, 3}),
    REG_DEPTH_RESOLUTION: frozenset({1}),
    REG_DEPTH_FPS: frozenset({30}),
    REG_IR_BRIGHTNESS: frozenset(range(1, 51)),
    REG_DEPTH_MIRROR: frozenset({0, 1}),
    REG_IR_FORMAT: frozenset({0}),
    REG_IR_RESOLUTION: frozenset({1, 2}),
    REG_IR_FPS: frozenset({15, 30}),
    REG_IMAGE_MIRROR: frozenset({0, 1}),
    REG_IR_MIRROR: frozenset({0, 1}),
    REG_PROJECTOR_CYCLE: frozenset({0, 1}),
    REG_NEAR_MODE: frozenset({0x0000, 0x0190}),
}
# Power-on register file: streams off, formats unset (a stream-on write before the format write
# starts nothing), IR brightness 30 and near mode off as the K4W near-mode-off writes suggest.
POWER_ON = {reg: 0 for reg in ALLOWED_VALUES} | {REG_IR_BRIGHTNESS: 0x1E, REG_NEAR_MODE: 0x0190}
CMOS_POWER_ON = {0x0009: 0x0200, 0x0106: 0x4082}  # shutter width; AE | auto-flicker | AWB set


@dataclass
class _Reply:
    data: bytes
    ready_at: float
    not_ready: int
    garbage: bool = False


class CameraFunction:
    """The camera's vendor protocol and register file. Thread-safe."""

    def __init__(self, model: str, calibration: Calibration, wire: object, seed: int) -> None:
        self.model = model
        self.calibration = calibration
        self.wire = wire
        self._rng = random.Random(f"camera-replies/{seed}")
        self._lock = threading.Lock()
        self._replies: deque[_Reply] = deque()
        self._faults: deque[str] = deque()
        self.command_log: list[tuple[int | None, int | None, bytes]] = []
        self.registers: dict[int, int] = dict(POWER_ON)
        self.cmos: dict[int, int] = dict(CMOS_POWER_ON)
        self._depth_on = False
        self._video_on = False

    # -- faults and state for tests ------------------------------------------------------------

    def inject(self, kind: str, count: int = 1) -> None:
        if kind not in COMMAND_FAULTS:
            raise ValueError(f"unknown command fault {kind!r}; known: {list(COMMAND_FAULTS)}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        with self._lock:
            self._faults.extend([kind] * count)

    def power_off(self) -> None:
        """Unplug or reset: registers back to power-on values, replies dropped, streams off."""
        with self._lock:
            self.registers = dict(POWER_ON)
            self.cmos = dict(CMOS_POWER_ON)
            self._replies.clear()
            self._depth_on = self._video_on = False

    def reset(self) -> None:
        """USB reset of the camera: as power-off, and the wire's streams stop."""
        with self._lock:
            depth, video = self._depth_on, self._video_on
        self.power_off()
        if depth:
            self.wire.stop_stream(EP_DEPTH)
        if video:
            self.wire.stop_stream(EP_VIDEO)

    # -- USB -----------------------------------------------------------------------------------

    def control(self, bm_request_type: int, b_request: int, w_value: int, w_index: int,
                data: bytes, w_length: int) -> bytes | int:
        """A vendor control request: returns the IN data, or the OUT byte count."""
        if b_request != 0 or w_value != 0 or w_index != 0 or bm_request_type not in (0x40, 0xC0):
            raise UsbFail(LIBUSB_ERROR_PIPE, "camera stalls unknown vendor requests")
        if bm_request_type == 0x40:
            self._command(bytes(data))
            return len(data)
        return self._poll(w_length)

    def _poll(self, w_length: int) -> bytes:
        with self._lock:
            if not self._replies:
                return b""
            reply = self._replies[0]
            if time.monotonic() < reply.ready_at:
                return b""
            if reply.garbage:
                reply.garbage = False
                return bytes(self._rng.getrandbits(8) for _ in range(512))[:w_length]
            if reply.not_ready > 0:
                reply.not_ready -= 1
                return b""
            self._replies.popleft()
            return reply.data[:w_length]

    def _command(self, data: bytes) -> None:
        with self._lock:
            fault = self._faults.popleft() if self._faults else None
            if len(data) < 8:
                self.command_log.append((None, None, data))
                self._queue(0, 0, NACK_BAD_PACKET_SIZE, b"", fault)
                return
            magic, words, opcode, tag = struct.unpack_from("<2sHHH", data)
            payload = data[8:]
            self.command_log.append((opcode, tag, payload))
            if fault == "nack":
                self._queue(opcode, tag, NACK_NOT_READY, b"", None)
                return
            if magic != CMD_MAGIC:
                status, body = NACK_UNKNOWN_ERROR, b""
            elif words * 2 != len(payload) or len(data) > MAX_COMMAND_BYTES:
                status, body = NACK_BAD_PACKET_SIZE, b""
            else:
                status, body = self._execute(opcode, payload)
            self._queue(opcode, tag, status, body, fault)

    def _queue(self, opcode: int, tag: int, status: int, body: bytes, fault: str | None) -> None:
        """Frame a reply (status word + body) and queue it, applying an injected fault."""
        if fault == "drop":
            return
        payload = struct.pack("<H", status) + body
        if fault == "short":
            payload = payload[:-2]
        length_words = len(payload) // 2 + (1 if fault == "bad_length" else 0)
        magic = b"BR" if fault == "bad_magic" else REPLY_MAGIC
        opcode = (opcode + 1) & 0xFFFF if fault == "wrong_cmd" else opcode
        tag = (tag + 1) & 0xFFFF if fault == "wrong_tag" else tag
        data = magic + struct.pack("<HHH", length_words, opcode, tag) + payload
        assert 8 <= len(data) < 512, "a reply of exactly 512 bytes would read as USB 3 garbage (§10.1)"
        now = time.monotonic()
        self._replies.append(_Reply(
            data=data,
            ready_at=now + LATE_REPLY_S if fault == "late" else now,
            not_ready=0 if fault == "len512" else self._rng.choice((1, 2)),
            garbage=fault == "len512",
        ))

    # -- opcodes -------------------------------------------------------------------------------

    def _execute(self, opcode: int, payload: bytes) -> tuple[int, bytes]:
        words = struct.unpack(f"<{len(payload) // 2}H", payload)
        if opcode == OP_GET_PARAM:
            if len(words) != 1:
                return NACK_BAD_COMMAND_SIZE, b""
            reg = words[0]
            if reg not in self.registers:
                return NACK_BAD_PARAMS, b""
            return ACK, struct.pack("<H", self.registers[reg])
        if opcode == OP_SET_PARAM:
            if len(words) != 2:
                return NACK_BAD_COMMAND_SIZE, b""
            reg, value = words
            if reg not in ALLOWED_VALUES or value not in ALLOWED_VALUES[reg]:
                return NACK_BAD_PARAMS, b""
            self.registers[reg] = value
            self._stream_control(reg, value)
            return ACK, b""
        if opcode == OP_GET_FIXED_PARAMS:
            if len(words) != 5:
                return NACK_BAD_COMMAND_SIZE, b""
            return ACK, self._fixed_params()
        if opcode == OP_ALGORITHM_PARAMS:
            if len(words) != 5:
                return NACK_BAD_COMMAND_SIZE, b""
            # Words 2 and 3 (resolution, fps) are garbage in libfreenect's first request (§10.16):
            # they are not validated.
            param = words[0]
            c = self.calibration
            if param == PARAM_REGISTRATION:
                return ACK, struct.pack("<29i", *(c.registration[name] for name in REGISTRATION_FIELDS))
            if param == PARAM_PADDING:
                return ACK, struct.pack("<3H", c.start_lines, c.end_lines, c.cropping_lines)
            if param == PARAM_DEPTH_INFO:
                return ACK, struct.pack("<H", c.const_shift)
            return NACK_BAD_PARAMS, b""
        if opcode == OP_CMOS:
            if len(words) != 3:
                return NACK_BAD_COMMAND_SIZE, b""
            if words[0] != 1:
                return NACK_BAD_PARAMS, b""
            reg = words[1] & 0x7FFF
            if words[1] & 0x8000:
                self.cmos[reg] = words[2]
            return ACK, struct.pack("<HH", words[1], self.cmos.get(reg, 0))
        return NACK_INVALID_COMMAND, b""

    def _fixed_params(self) -> bytes:
        """Data after the status word: 320 bytes (1414) or 332 (1473, K4W); floats at payload 94..110."""
        size = (322 if self.model == "1414" else 334) - 2
        filler = struct.pack(f"<{size // 4}I", *(0x5A5A0000 | i for i in range(size // 4)))
        data = bytearray(filler[:size].ljust(size, b"\0"))
        c = self.calibration
        struct.pack_into("<4f", data, 92, c.dcmos_emitter_dist, c.dcmos_rcmos_dist, c.reference_distance,
                         c.reference_pixel_size)
        return bytes(data)

    def _stream_control(self, reg: int, value: int) -> None:
        """Stream-on/off register writes start and stop the wire's runs (called with the lock)."""
        if reg == REG_DEPTH_MODE:
            if value == 2 and not self._depth_on:
                fmt = self.registers[REG_DEPTH_FORMAT]
                mode = {3: "11bit", 2: "10bit"}.get(fmt)
                if mode is not None:  # format never written: the camera sends nothing
                    self._depth_on = True
                    self.wire.start_stream(EP_DEPTH, mode)
            elif value == 0 and self._depth_on:
                self._depth_on = False
                self.wire.stop_stream(EP_DEPTH)
        elif reg == REG_VIDEO_MODE:
            if value == 3 and not self._video_on and self.registers[REG_IR_RESOLUTION] == 1:
                self._video_on = True
                self.wire.start_stream(EP_VIDEO, "ir")
            elif value != 3 and self._video_on:
                self._video_on = False
                self.wire.stop_stream(EP_VIDEO)
            # Colour (1) and 1280x1024 IR are not emulated: the endpoint stays silent.
