"""The camera's command channel: GM/RB commands over vendor control transfers, with bounded polling.

libfreenect polls for a reply forever and reuses a tag after a failure (``reference/kinect-v1-usb.md``
§2.3); here every command has a deadline, the tag advances whatever happens, and a reply carrying a
tag we gave up on is recognised as late and discarded — so a late reply can never answer the next
command, and a reply that breaks the protocol raises :class:`ProtocolError`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

from .depth import Calibration, parse_const_shift, parse_fixed_params, parse_padding, parse_registration
from .errors import CommandTimeoutError, ProtocolError
from .protocol import (
    ALGORITHM_REPLY_SIZE,
    FIXED_PARAMS_REPLY_SIZE,
    GET_PARAM_REPLY_SIZE,
    REPLY_POLL_SIZE,
    REQUEST_TYPE_IN,
    REQUEST_TYPE_OUT,
    SET_PARAM_REPLY_SIZE,
    AlgorithmParam,
    Opcode,
    StreamMode,
    build_command,
    parse_reply,
    words,
)
from .usb import UsbDevice

__all__ = ["CameraControl"]

log = logging.getLogger(__name__)

_HEADER_TAG = slice(6, 8)


class CameraControl:
    """Commands to one opened camera. Thread-safe: one command at a time."""

    #: default reply deadline; the Linux kernel driver uses 500 ms for the same requests
    TIMEOUT_S = 1.0
    _POLL_FIRST_S, _POLL_MAX_S = 0.0002, 0.005

    def __init__(self, device: UsbDevice, model: str) -> None:
        self.device = device
        self.model = model
        self._tag = 0
        self._abandoned: deque[int] = deque(maxlen=64)  # tags whose replies we stopped waiting for
        self._lock = threading.Lock()
        self.late_replies = 0  # replies to abandoned commands, discarded

    def command(self, opcode: int, payload: bytes = b"", *, expect: int | None = None, timeout: float | None = None) -> bytes:
        """Send one command and return its reply payload (the status word first).

        ``expect`` is the exact payload size the reply must have. Raises :class:`CommandTimeoutError`
        if no reply comes in time and :class:`ProtocolError` for a malformed reply or a NACK.
        """
        timeout = self.TIMEOUT_S if timeout is None else timeout
        with self._lock:
            tag = self._tag
            self._tag = (self._tag + 1) & 0xFFFF
            try:
                reply = self._exchange(opcode, tag, build_command(opcode, tag, payload), timeout)
            except BaseException:
                self._abandoned.append(tag)
                raise
        if expect is not None and len(reply) != expect:
            raise ProtocolError(
                f"reply to opcode {opcode:#06x} has {len(reply)} payload bytes, expected {expect} "
                f"(model {self.model})"
            )
        return reply

    def _exchange(self, opcode: int, tag: int, request: bytes, timeout: float) -> bytes:
        deadline = time.monotonic() + timeout
        self.device.ctrl_out(REQUEST_TYPE_OUT, 0, 0, 0, request, timeout)
        pause = self._POLL_FIRST_S
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise CommandTimeoutError(f"the camera did not answer opcode {opcode:#06x} (tag {tag:#06x}) within {timeout:g} s")
            data = self.device.ctrl_in(REQUEST_TYPE_IN, 0, 0, 0, REPLY_POLL_SIZE, remaining)
            if len(data) == 0 or len(data) == REPLY_POLL_SIZE:
                # not ready yet, or the 512-byte garbage some USB 3 hosts return: poll again
                time.sleep(min(pause, max(0.0, deadline - time.monotonic())))
                pause = min(pause * 2, self._POLL_MAX_S)
                continue
            if len(data) >= 8 and data[:2] == b"RB":
                reply_tag = data[_HEADER_TAG][0] | data[_HEADER_TAG][1] << 8
                if reply_tag != tag and reply_tag in self._abandoned:
                    self.late_replies += 1
                    log.debug("discarded a late reply to tag %#06x", reply_tag)
                    continue
            return parse_reply(data, opcode, tag)

    # --- registers ---------------------------------------------------------------------------------
    def write_register(self, register: int, value: int) -> None:
        self.command(Opcode.SET_PARAM, words(register, value), expect=SET_PARAM_REPLY_SIZE)

    def read_register(self, register: int) -> int:
        reply = self.command(Opcode.GET_PARAM, words(register), expect=GET_PARAM_REPLY_SIZE)
        return reply[2] | reply[3] << 8

    def write_registers(self, writes: tuple[tuple[int, int], ...]) -> None:
        for register, value in writes:
            self.write_register(register, value)

    # --- the open sequence (§2.8) ------------------------------------------------------------------
    def read_calibration(self) -> Calibration:
        """Padding, zero plane, registration and constant shift, with each model's exact reply sizes."""
        resolution, fps = 1, 30  # libfreenect sends uninitialised values in the first request (§2.8)
        padding = parse_padding(
            self.command(Opcode.ALGORITHM_PARAMS, words(AlgorithmParam.PADDING, 0, resolution, fps, 0),
                         expect=ALGORITHM_REPLY_SIZE[AlgorithmParam.PADDING])
        )
        fixed_size = FIXED_PARAMS_REPLY_SIZE[self.model]
        zero_plane = parse_fixed_params(self.command(Opcode.GET_FIXED_PARAMS, words(0, 0, 0, 0, 0)), fixed_size)
        try:
            registration = parse_registration(
                self.command(Opcode.ALGORITHM_PARAMS, words(AlgorithmParam.REGISTRATION, 0, resolution, fps, 0))
            )
        except ProtocolError as err:  # libfreenect too only logs this one: depth works without it
            log.warning("registration parameters unavailable: %s", err)
            registration = {}
        const_shift = parse_const_shift(
            self.command(Opcode.ALGORITHM_PARAMS, words(AlgorithmParam.DEPTH_INFO, 0, resolution, fps, 0),
                         expect=ALGORITHM_REPLY_SIZE[AlgorithmParam.DEPTH_INFO])
        )
        return Calibration(
            **zero_plane,
            const_shift=const_shift,
            pad_start_lines=padding[0],
            pad_end_lines=padding[1],
            pad_cropping_lines=padding[2],
            registration=registration,
            source="device",
        )

    def start_stream(self, mode: StreamMode) -> None:
        self.write_registers(mode.start)

    def stop_stream(self, mode: StreamMode) -> None:
        self.write_registers(mode.stop)
