"""The codec contract: the base class validates, each codec implements two hooks.

:class:`Codec` owns everything every codec must do the same way — which units it takes, parsing its
parameters into a frozen dataclass that refuses unknown keys, the cap on its payload and the mask
rule — and subclasses implement only :meth:`Codec._encode` and :meth:`Codec._decode`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from .container import Header
from .errors import DecodeError, EncodeError

__all__ = ["Codec", "Encoded", "NoParams", "check_int", "parse_params"]


@dataclass(frozen=True, slots=True)
class Encoded:
    """What a codec's encoder hands the container."""

    payload: bytes
    mask: bytes = b""
    lo: float = 0.0
    hi: float = 0.0
    clipped: int = 0


@dataclass(frozen=True, slots=True)
class NoParams:
    """A codec without parameters."""


def check_int(name: str, value: object, lo: int, hi: int) -> int:
    """``value`` as an int in lo..hi, else ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= int(value) <= hi:
        raise ValueError(f"{name} must be an integer {lo}..{hi}, got {value!r}")
    return int(value)


def parse_params(cls: type, params: Mapping[str, Any], codec: str) -> Any:
    """Build a params dataclass from keyword arguments; unknown names and bad values → EncodeError."""
    known = [f.name for f in fields(cls)]
    unknown = sorted(set(params) - set(known))
    if unknown:
        takes = f"it takes {known}" if known else "it takes none"
        raise EncodeError(f"codec {codec!r} has no parameter {', '.join(map(repr, unknown))}; {takes}")
    try:
        return cls(**params)
    except (TypeError, ValueError) as err:
        raise EncodeError(f"codec {codec!r}: {err}") from err


class Codec(ABC):
    """One codec. Subclasses set the class attributes and implement ``_encode`` and ``_decode``.

    ``_encode`` gets an array already checked by :func:`depth_codecs.units.check_array`; ``_decode``
    gets a header whose fields the container has checked and sections whose lengths this class has
    checked against the codec's caps.
    """

    name: ClassVar[str]
    units: ClassVar[frozenset[str]]
    lossless: ClassVar[bool]
    remaps: ClassVar[bool] = False  # png8/jpeg8: lo/hi/clipped are meaningful, output is metres
    has_mask: ClassVar[bool] = False
    Params: ClassVar[type] = NoParams

    def params(self, params: Mapping[str, Any]) -> Any:
        return parse_params(self.Params, params, self.name)

    def encode(self, array: np.ndarray, units: str, params: Any) -> Encoded:
        return self._encode(array, units, params)

    def decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray:
        """Check what the container cannot know about this codec, then decode."""
        if header.units not in ({"m"} if self.remaps else self.units):
            raise DecodeError(f"codec {self.name!r} does not carry units {header.units!r}")
        if not self.remaps and (header.lo != 0.0 or header.hi != 0.0 or header.clipped != 0):
            raise DecodeError(f"codec {self.name!r} has no remap, but lo/hi/clipped are set")
        if self.has_mask != (len(mask) > 0):
            raise DecodeError(f"codec {self.name!r} {'needs' if self.has_mask else 'has no'} mask, "
                              f"got {len(mask)} mask bytes")
        cap = self.max_payload(header.width, header.height)
        if len(payload) > cap:
            raise DecodeError(f"{self.name} payload is {len(payload)} bytes, over the {cap} a "
                              f"{header.width}×{header.height} frame can need")
        return self._decode(header, mask, payload)

    def max_payload(self, width: int, height: int) -> int:
        """The largest payload a frame of this size can legitimately have."""
        return 4 * width * height + 4096

    @abstractmethod
    def _encode(self, array: np.ndarray, units: str, params: Any) -> Encoded: ...

    @abstractmethod
    def _decode(self, header: Header, mask: memoryview, payload: memoryview) -> np.ndarray: ...
