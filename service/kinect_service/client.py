"""The client library: a served Kinect from anywhere on the network.

::

    from kinect_service.client import RemoteKinect
    with RemoteKinect() as kinect:              # the only service on the network, or RemoteKinect("SERIAL")
        for frame in kinect.frames():           # depth_codecs.Decoded, newest first: a slow reader skips frames
            ...
        kinect.tilt(10)                         # ControlError carrying the service's error JSON if refused
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import zenoh

import depth_codecs

from .keys import Keys
from .messages import ControlError, decode_json
from .worker import find_service
from .zenoh_setup import ZenohOptions, open_client

__all__ = ["ControlError", "RemoteKinect"]


class _Latest:
    """The newest sample of a key (overflow rule: latest wins), with a blocking wait."""

    def __init__(self) -> None:
        self._value: Any = None
        self._fresh = False
        self._cond = threading.Condition()
        self.replaced = 0

    def __call__(self, sample: zenoh.Sample) -> None:  # zenoh's callback thread: store, nothing else
        with self._cond:
            if self._fresh:
                self.replaced += 1
            self._value, self._fresh = sample.payload.to_bytes(), True
            self._cond.notify_all()

    def get(self, timeout: float | None) -> bytes:
        with self._cond:
            if not self._cond.wait_for(lambda: self._fresh, timeout):
                raise TimeoutError(f"nothing arrived within {timeout:g} s")
            self._fresh = False
            return self._value


class RemoteKinect:
    """A Kinect served by ``kinectd serve``. Close it (or use ``with``) to leave the session."""

    CONTROL_TIMEOUT_S = 5.0

    def __init__(
        self,
        device: str | None = None,
        *,
        connect: Sequence[str] = (),
        zenoh_config: str | None = None,
        wait: float | None = 10.0,
    ) -> None:
        """``device``: the serial of the service to use (default: the only one). ``wait``: seconds to
        wait for the service to appear (None: forever)."""
        self._options = ZenohOptions(connect=tuple(connect), config_file=zenoh_config)
        self.session = open_client(self._options, wait=wait, what="client")
        try:
            self.serial = find_service(self.session, device, wait)
        except BaseException:
            self.session.close()
            raise
        self.keys = Keys(self.serial)
        self._subscribers: dict[str, tuple[Any, _Latest]] = {}
        self._status = _Latest()
        self._declared = [self.session.declare_subscriber(self.keys.status, self._status)]
        self._calibration: dict[str, Any] | None = None
        self._closed = False

    # --- frames ------------------------------------------------------------------------------------
    def _latest(self, stream: str) -> _Latest:
        if stream not in ("depth", "ir"):
            raise ValueError(f'stream must be "depth" or "ir", got {stream!r}')
        if stream not in self._subscribers:
            latest = _Latest()
            self._subscribers[stream] = (self.session.declare_subscriber(self.keys.stream(stream), latest), latest)
        return self._subscribers[stream][1]

    def read(self, stream: str = "depth", timeout: float | None = 2.0) -> depth_codecs.Decoded:
        """The newest frame not read yet (waiting up to ``timeout`` s); DecodeError for a corrupt one."""
        return depth_codecs.decode(self._latest(stream).get(timeout))

    def frames(self, stream: str = "depth", timeout: float | None = 5.0) -> Iterator[depth_codecs.Decoded]:
        """Decoded frames until closed; frames that arrive while the caller is busy are skipped."""
        latest = self._latest(stream)
        while not self._closed:
            yield depth_codecs.decode(latest.get(timeout))

    def frames_skipped(self, stream: str = "depth") -> int:
        """Frames replaced by newer ones before they were read."""
        return self._subscribers[stream][1].replaced if stream in self._subscribers else 0

    # --- state -------------------------------------------------------------------------------------
    @property
    def calibration(self) -> dict[str, Any]:
        """The device's calibration (queried once, then cached)."""
        if self._calibration is None:
            self._calibration = self._query(self.keys.calibration, None)
        return self._calibration

    def status(self, timeout: float = 2.0) -> dict[str, Any]:
        """The next status message (the service publishes one per second)."""
        return decode_json(self._status.get(timeout), "status")

    # --- control -----------------------------------------------------------------------------------
    def tilt(self, degrees: float) -> dict[str, Any]:
        return self._control("tilt", {"degrees": degrees})

    def led(self, color: str) -> dict[str, Any]:
        return self._control("led", {"color": color})

    def mode(self, *, depth: str | None = None, ir: bool | None = None) -> dict[str, Any]:
        return self._control("mode", {k: v for k, v in (("depth", depth), ("ir", ir)) if v is not None})

    def codec(self, *, depth: str | None = None, ir: str | None = None) -> dict[str, Any]:
        return self._control("codec", {k: v for k, v in (("depth", depth), ("ir", ir)) if v is not None})

    def _control(self, verb: str, request: dict[str, Any]) -> dict[str, Any]:
        return self._query(self.keys.control(verb), {"v": 1, **request})

    def _query(self, key: str, request: dict[str, Any] | None) -> dict[str, Any]:
        payload = json.dumps(request).encode() if request is not None else None
        replies = self.session.get(key, payload=payload, timeout=self.CONTROL_TIMEOUT_S,
                                   priority=zenoh.Priority.INTERACTIVE_HIGH)
        for reply in replies:
            if reply.ok is not None:
                return decode_json(reply.ok.payload.to_bytes(), "reply")
            raise ControlError(decode_json(reply.err.payload.to_bytes(), "error reply"))
        raise TimeoutError(f"no reply from {key} within {self.CONTROL_TIMEOUT_S:g} s")

    # --- closing -----------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for entity in [*self._declared, *(s for s, _ in self._subscribers.values())]:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self.session.close()

    def __enter__(self) -> RemoteKinect:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

