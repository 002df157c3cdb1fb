"""Reading real depth frames from disk: 16-bit PNG/TIFF, organized PCD, raw-disparity PGM.

Each reader returns one H×W array in a unit :func:`depth_codecs.encode` accepts:

* :func:`read_depth_image` — 16-bit PNG or TIFF → ``"mm"`` (uint16, 0 = none), with the file's scale
  (``units_per_m``: 1000 for mm, TUM's 5000), SUN RGB-D's bit rotation and extra invalid values
  (7-Scenes' 65535).
* :func:`read_pcd` — organized PCL PCD (``ascii``, ``binary``, ``binary_compressed``) → ``"m"``
  (float32, NaN = none), the ``z`` field. :func:`metres_to_mm` gives the sensor's integer mm.
* :func:`read_pgm` — NYU-style 16-bit PGM of raw Kinect disparity → ``"disparity"`` (2047 = none).

:func:`real_frames` walks a folder laid out like ``shared/data/real`` and yields every depth frame in
mm, applying each dataset's convention (:data:`CONVENTIONS`).
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .errors import FrameFileError

__all__ = [
    "CONVENTIONS",
    "Convention",
    "RealFrame",
    "lzf_decompress",
    "metres_to_mm",
    "read_depth_image",
    "read_pcd",
    "read_pgm",
    "real_frames",
]

MAX_SIDE = 4096  # the container's cap; a depth file larger than this is not a depth frame we can encode
DISPARITY_NONE = 2047


# --- 16-bit PNG / TIFF -------------------------------------------------------------------------------
def read_depth_image(path: str | Path, *, units_per_m: float = 1000.0, bit_rotation: int = 0,
                     invalid: tuple[int, ...] = (0,)) -> np.ndarray:
    """A single-channel 16-bit PNG or TIFF → uint16 millimetres, 0 = none.

    Args:
        units_per_m: the file's scale (1000: already mm; TUM RGB-D: 5000). Other scales are rounded
            to the nearest mm.
        bit_rotation: rotate each 16-bit value right by this many bits first (SUN RGB-D: 3).
        invalid: stored values that mean "no reading" (7-Scenes: 0 and 65535).

    Raises:
        FrameFileError: unreadable, not 2-D uint16, larger than 4096 per side, or mm beyond 65535.
    """
    if not units_per_m > 0:
        raise ValueError(f"units_per_m must be > 0, got {units_per_m!r}")
    if not 0 <= bit_rotation < 16:
        raise ValueError(f"bit_rotation must be 0..15, got {bit_rotation!r}")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FrameFileError(f"{path}: OpenCV cannot read it as an image")
    if image.dtype != np.uint16 or image.ndim != 2:
        raise FrameFileError(f"{path}: expected a single-channel 16-bit image, got {image.dtype} {image.shape}")
    _check_side(path, image.shape)
    bad = np.isin(image, np.asarray(invalid, dtype=np.uint16))
    if bit_rotation:
        image = ((image >> bit_rotation) | (image << (16 - bit_rotation))).astype(np.uint16)
    if units_per_m != 1000.0:
        mm = np.rint(image.astype(np.float64) * (1000.0 / units_per_m))
        if mm.max(initial=0) > 65535:
            raise FrameFileError(f"{path}: {mm.max():.0f} mm does not fit uint16 at {units_per_m} units/m")
        image = mm.astype(np.uint16)
    image[bad] = 0
    return image


# --- PCD -----------------------------------------------------------------------------------------------
_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4",
              ("U", 8): "u8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8"}
_PCD_MAX_HEADER = 4096


def read_pcd(path: str | Path) -> np.ndarray:
    """The ``z`` field of an organized PCD file as an H×W float32 array in metres, NaN = none.

    ``binary_compressed`` needs LZF: python-lzf when installed (``pip install kinectd[pcd]``), else
    this module's own decoder (slower, same result).

    Raises:
        FrameFileError: not a PCD, not organized, no float ``z`` field, or a size that does not add up.
    """
    data = Path(path).read_bytes()
    header, body = _pcd_header(path, data)
    fields, sizes, types, counts = header["FIELDS"], header["SIZE"], header["TYPE"], header["COUNT"]
    width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
    if height <= 1:
        raise FrameFileError(f"{path}: not an organized cloud (HEIGHT {height})")
    _check_side(path, (height, width))
    n = width * height
    if "POINTS" in header and int(header["POINTS"][0]) != n:
        raise FrameFileError(f"{path}: POINTS {header['POINTS'][0]} != WIDTH × HEIGHT = {n}")
    if "z" not in fields:
        raise FrameFileError(f"{path}: no z field (fields {fields})")
    dtypes = []
    for name, size, kind, count in zip(fields, sizes, types, counts):
        code = _PCD_TYPES.get((kind, int(size)))
        if code is None:
            raise FrameFileError(f"{path}: field {name} has unsupported TYPE {kind} SIZE {size}")
        dtypes.append((name, "<" + code, int(count)))
    zi = fields.index("z")
    if dtypes[zi][1][1] != "f" or dtypes[zi][2] != 1:
        raise FrameFileError(f"{path}: z must be one float value per point")
    mode = header["DATA"][0]
    if mode == "ascii":
        z = _pcd_ascii_z(path, body, dtypes, zi, n)
    elif mode == "binary":
        record = np.dtype([(name, code, (count,)) if count > 1 else (name, code) for name, code, count in dtypes])
        if len(body) < record.itemsize * n:
            raise FrameFileError(f"{path}: binary data has {len(body)} bytes, expected {record.itemsize * n}")
        z = np.frombuffer(body, dtype=record, count=n)["z"]
    elif mode == "binary_compressed":
        if len(body) < 8:
            raise FrameFileError(f"{path}: binary_compressed data is truncated")
        csize, usize = (int(v) for v in np.frombuffer(body, "<u4", 2))
        field_bytes = [np.dtype(code).itemsize * count * n for _, code, count in dtypes]
        if usize != sum(field_bytes) or csize > len(body) - 8:
            raise FrameFileError(f"{path}: compressed sizes {csize}/{usize} do not match the header")
        raw = lzf_decompress(body[8 : 8 + csize], usize)
        start = sum(field_bytes[:zi])  # field-major: all values of each field in turn
        z = np.frombuffer(raw, dtype=dtypes[zi][1], count=n, offset=start)
    else:
        raise FrameFileError(f"{path}: unsupported DATA {mode!r}")
    return np.ascontiguousarray(z, dtype=np.float32).reshape(height, width)


def _pcd_header(path: str | Path, data: bytes) -> tuple[dict[str, list[str]], bytes]:
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0 or end > _PCD_MAX_HEADER:
            raise FrameFileError(f"{path}: no PCD header ending in DATA within {_PCD_MAX_HEADER} bytes")
        line = data[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in header:
            raise FrameFileError(f"{path}: PCD header lacks {key}")
    header.setdefault("COUNT", ["1"] * len(header["FIELDS"]))
    if not len(header["FIELDS"]) == len(header["SIZE"]) == len(header["TYPE"]) == len(header["COUNT"]):
        raise FrameFileError(f"{path}: FIELDS, SIZE, TYPE and COUNT differ in length")
    return header, data[pos:]


def _pcd_ascii_z(path: str | Path, body: bytes, dtypes: list[tuple[str, str, int]], zi: int, n: int) -> np.ndarray:
    per_point = sum(count for _, _, count in dtypes)
    tokens = body.split()
    if len(tokens) < per_point * n:
        raise FrameFileError(f"{path}: ascii data has {len(tokens)} values, expected {per_point * n}")
    column = sum(count for _, _, count in dtypes[:zi])
    try:
        return np.array(tokens[column : per_point * n : per_point], dtype=np.float64).astype(np.float32)
    except ValueError as err:
        raise FrameFileError(f"{path}: a z value is not a number") from err


def metres_to_mm(z: np.ndarray) -> np.ndarray:
    """Float metres (NaN/inf = none) → uint16 mm (0 = none), rounded; PCL's PrimeSense clouds were made
    from integer mm, so this recovers the sensor's values exactly."""
    z = np.asarray(z, dtype=np.float64)
    mm = np.rint(z * 1000.0)
    ok = np.isfinite(mm) & (mm > 0) & (mm <= 65535)
    return np.where(ok, mm, 0).astype(np.uint16)


def lzf_decompress(data: bytes, size: int) -> bytes:
    """LZF (liblzf) decompression to exactly ``size`` bytes; python-lzf's C code when installed.

    The fallback walks LZF's tokens (a literal run or a back-reference each), not bytes one by one.

    Raises:
        FrameFileError: corrupt data, or output that is not exactly ``size`` bytes.
    """
    try:
        import lzf
    except ImportError:
        return _lzf_decompress_py(data, size)
    out = lzf.decompress(data, size)
    if out is None or len(out) != size:
        raise FrameFileError(f"LZF data does not decompress to {size} bytes")
    return out


def _lzf_decompress_py(data: bytes, size: int) -> bytes:
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            length = ctrl + 1
            if i + length > n:
                raise FrameFileError("LZF literal run past the end of the data")
            out += data[i : i + length]
            i += length
        else:  # back-reference: length in the top 3 bits (7 = extended), 13-bit offset
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    raise FrameFileError("LZF data truncated in a back-reference")
                length += data[i]
                i += 1
            if i >= n:
                raise FrameFileError("LZF data truncated in a back-reference")
            offset = ((ctrl & 0x1F) << 8) + data[i] + 1
            i += 1
            length += 2
            if offset > len(out):
                raise FrameFileError("LZF back-reference before the start of the output")
            start = len(out) - offset
            if offset >= length:
                out += out[start : start + length]
            else:  # overlapping copy repeats the last `offset` bytes
                chunk = bytes(out[start:])
                out += (chunk * (length // offset + 1))[:length]
        if len(out) > size:
            raise FrameFileError(f"LZF data decompresses past {size} bytes")
    if len(out) != size:
        raise FrameFileError(f"LZF data decompresses to {len(out)} bytes, expected {size}")
    return bytes(out)


# --- PGM -----------------------------------------------------------------------------------------------
_PGM_HEADER = re.compile(rb"\AP5(?:\s+|#[^\n]*\n)+(\d+)(?:\s+|#[^\n]*\n)+(\d+)(?:\s+|#[^\n]*\n)+(\d+)\s")


def read_pgm(path: str | Path, *, byteorder: str = "auto") -> np.ndarray:
    """A 16-bit binary PGM (P5) of raw Kinect disparity → uint16, 2047 = none (NYU Depth v2's raw dumps).

    Netpbm stores 16-bit samples big-endian; NYU's toolbox byte-swaps its files after reading, so
    ``"auto"`` takes the order under which every sample fits 11 bits (big-endian if both or neither do).

    Raises:
        FrameFileError: not a 16-bit P5 file, truncated, or samples above 2047.
    """
    if byteorder not in ("auto", "big", "little"):
        raise ValueError(f"byteorder must be 'auto', 'big' or 'little', got {byteorder!r}")
    data = Path(path).read_bytes()
    m = _PGM_HEADER.match(data)
    if m is None:
        raise FrameFileError(f"{path}: not a binary PGM (P5) file")
    width, height, maxval = (int(g) for g in m.groups())
    if maxval < 256 or maxval > 65535:
        raise FrameFileError(f"{path}: maxval {maxval}: expected a 16-bit PGM")
    _check_side(path, (height, width))
    body = data[m.end() : m.end() + 2 * width * height]
    if len(body) != 2 * width * height:
        raise FrameFileError(f"{path}: {len(body)} sample bytes, expected {2 * width * height}")
    big = np.frombuffer(body, ">u2").reshape(height, width)
    if byteorder == "auto":
        little = big.byteswap()
        byteorder = "little" if big.max() > DISPARITY_NONE and little.max() <= DISPARITY_NONE else "big"
    image = (big.byteswap() if byteorder == "little" else big).astype(np.uint16)
    if image.max() > DISPARITY_NONE:
        raise FrameFileError(f"{path}: sample {image.max()} is not 11-bit disparity")
    return image


# --- a folder of real frames ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Convention:
    """How the depth files matching ``pattern`` (a file-name glob) store depth."""

    pattern: str
    kind: str  # "image" (read_depth_image), "pcd" or "pgm"
    units_per_m: float = 1000.0
    bit_rotation: int = 0
    invalid: tuple[int, ...] = (0,)


#: the datasets in ``shared/data/real`` (see each folder's README); first match wins
CONVENTIONS: tuple[Convention, ...] = (
    Convention("TUM_depth.png", "image", units_per_m=5000.0),
    Convention("SUN_depth.png", "image", bit_rotation=3),
    Convention("*.depth.png", "image", invalid=(0, 65535)),  # 7-Scenes
    Convention("*_depth.tif*", "image"),  # PCL ImageGrabber
    Convention("*.pcd", "pcd"),
    Convention("*.pgm", "pgm"),
)


@dataclass(frozen=True, slots=True)
class RealFrame:
    """One real frame: ``mm`` is uint16 mm (0 = none); ``disparity`` is set only for PGM sources."""

    path: Path
    dataset: str
    mm: np.ndarray | None
    disparity: np.ndarray | None = None


def real_frames(root: str | Path, conventions: tuple[Convention, ...] = CONVENTIONS) -> Iterator[RealFrame]:
    """Every depth file under ``root`` that matches a convention, in sorted path order."""
    root = Path(root)
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        conv = next((c for c in conventions if fnmatch.fnmatch(path.name, c.pattern)), None)
        if conv is None:
            continue
        dataset = path.parent.name if path.parent != root else root.name
        if conv.kind == "image":
            mm = read_depth_image(path, units_per_m=conv.units_per_m, bit_rotation=conv.bit_rotation,
                                  invalid=conv.invalid)
            yield RealFrame(path, dataset, mm)
        elif conv.kind == "pcd":
            yield RealFrame(path, dataset, metres_to_mm(read_pcd(path)))
        else:
            yield RealFrame(path, dataset, None, read_pgm(path))


def _check_side(path: str | Path, shape: tuple[int, ...]) -> None:
    if not all(1 <= s <= MAX_SIDE for s in shape):
        raise FrameFileError(f"{path}: {shape[1]}×{shape[0]} is outside 1..{MAX_SIDE} per side")
