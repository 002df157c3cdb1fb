"""Depth frame codecs: arrays in, self-describing bytes out, and back.

::

    import depth_codecs as dc
    data = dc.encode(depth_mm, "kdz", units="mm", meta={"seq": 7, "timestamp": ts})
    frame = dc.decode(data)            # Decoded(array, codec, units, seq, timestamp, host_time_ns, remap)
    dc.encode(metres, "jpeg8", quality=90, range="robust")   # float arrays are metres
    dc.codecs()                        # ['jpeg8', 'kdz', 'png16', 'png8', 'raw', 'rvl']

Units: ``"disparity"`` (raw 11-bit, 2047 = none), ``"mm"`` (uint16, 0 = none), ``"m"`` (float32, NaN =
none), ``"ir10"`` (10-bit IR). ``png8``/``jpeg8`` take ``"m"`` or ``"mm"`` and decode to float32 metres;
the lossless codecs (``raw``, ``png16``, ``rvl``, ``kdz``) give back exactly what was encoded.
The container is described in ``docs/wire-format.md``; the codecs and their measured sizes and
speeds in ``docs/codecs.md``. This package imports neither the driver nor the service.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import Codec
from .container import CODEC_IDS, Header, pack, parse
from .errors import CodecError, DecodeError, EncodeError, FrameFileError
from .jpeg import Jpeg8
from .kdz import Kdz
from .png import Png8, Png16
from .raw import Raw
from .rvl import Rvl
from .units import UNITS, check_array
from .zsplit import Zsplit

__all__ = [
    "UNITS",
    "CodecError",
    "DecodeError",
    "Decoded",
    "EncodeError",
    "FrameFileError",
    "codec_info",
    "codecs",
    "decode",
    "encode",
]

_CODECS: dict[str, Codec] = {c.name: c for c in (Raw(), Png16(), Rvl(), Png8(), Jpeg8(), Kdz(), Zsplit())}
assert set(_CODECS) == set(CODEC_IDS)
_META = {"seq": (0, 2**64 - 1), "timestamp": (0, 2**64 - 1), "host_time_ns": (-(2**63), 2**63 - 1)}


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded frame. ``remap`` is ``(lo, hi, clipped)`` (metres, metres, pixels) for png8/jpeg8."""

    array: np.ndarray
    codec: str
    units: str
    seq: int | None = None
    timestamp: int | None = None
    host_time_ns: int | None = None
    remap: tuple[float, float, int] | None = None


def codecs() -> list[str]:
    """The codec names, sorted."""
    return sorted(_CODECS)


def codec_info(name: str) -> dict[str, Any]:
    """What a codec accepts: ``units``, ``lossless``, ``params`` (name → default), ``mask``."""
    codec = _codec(name)
    params = {f: getattr(codec.Params(), f) for f in codec.Params.__dataclass_fields__}
    return {"units": sorted(codec.units), "lossless": codec.lossless, "params": params,
            "mask": codec.has_mask, "decodes_to": "m" if codec.remaps else "as encoded"}


def encode(array: np.ndarray, codec: str, *, units: str | None = None, meta: Mapping[str, int] | None = None,
           **params: Any) -> bytes:
    """Encode one H×W frame (1..4096 per side) as a self-describing byte string.

    Args:
        array: uint16 for ``"disparity"``, ``"mm"``, ``"ir10"``; float32/float64 metres for ``"m"``.
        codec: one of :func:`codecs`.
        units: required for integer arrays; float arrays are metres.
        meta: optional ``seq``, ``timestamp`` (device ticks) and ``host_time_ns``, carried as is.
        **params: the codec's parameters (``docs/codecs.md``); unknown names are refused.

    Raises:
        EncodeError (a ValueError): unknown codec, wrong dtype, shape, units, value range,
            parameter or meta field; the message says what was expected.
    """
    c = _codec(codec)
    p = c.params(params)
    array, units = check_array(array, units, c.units, c.name)
    fields = _meta(meta)
    enc = c.encode(array, units, p)
    h, w = array.shape
    header = Header(c.name, "m" if c.remaps else units, w, h, lo=enc.lo, hi=enc.hi, clipped=enc.clipped, **fields)
    return pack(header, enc.mask, enc.payload)


def decode(data: bytes | bytearray | memoryview) -> Decoded:
    """Decode a frame made by :func:`encode`.

    Every header field, section length, the CRC32 and the inner format's header (PNG IHDR, JPEG
    SOF, zstd content size) are checked against each other before anything is allocated.

    Raises:
        DecodeError (a ValueError): naming what is wrong.
    """
    header, mask, payload = parse(data)
    array = _CODECS[header.codec].decode(header, mask, payload)
    if array.shape != (header.height, header.width):  # pragma: no cover - codecs check this themselves
        raise DecodeError(f"{header.codec} decoded {array.shape}, expected {(header.height, header.width)}")
    remap = (header.lo, header.hi, header.clipped) if _CODECS[header.codec].remaps else None
    return Decoded(array, header.codec, header.units, header.seq, header.timestamp, header.host_time_ns, remap)


def _codec(name: object) -> Codec:
    c = _CODECS.get(name) if isinstance(name, str) else None
    if c is None:
        raise EncodeError(f"unknown codec {name!r}; codecs are {codecs()}")
    return c


def _meta(meta: Mapping[str, int] | None) -> dict[str, int | None]:
    if meta is None:
        return {}
    if not isinstance(meta, Mapping):
        raise EncodeError(f"meta must be a mapping of {list(_META)}, got {type(meta).__name__}")
    unknown = sorted(set(meta) - set(_META))
    if unknown:
        raise EncodeError(f"unknown meta field(s) {unknown}; meta takes {list(_META)}")
    out: dict[str, int | None] = {}
    for key, value in meta.items():
        if value is None:
            continue
        lo, hi = _META[key]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= int(value) <= hi:
            raise EncodeError(f"meta {key} must be an integer {lo}..{hi}, got {value!r}")
        out[key] = int(value)
    return out
