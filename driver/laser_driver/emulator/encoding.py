"""SCIP 2.0 bytes as the sensor writes them, written from the reference (§1.4, §1.5) independently of
the driver's decoder, so that a misreading on one side shows up as a disagreement in the tests."""

from __future__ import annotations

import numpy as np

__all__ = ["BLOCK", "chars", "check", "data_lines", "line", "value_chars"]

BLOCK = 64       # payload characters per data line
OFFSET = 0x30    # '0': each character carries 6 bits above it


def check(content: bytes) -> int:
    """Check character: the low 6 bits of the byte sum, plus 0x30."""
    return OFFSET + (sum(content) % 64)


def line(content: bytes) -> bytes:
    """A line with its check character and LF."""
    return content + bytes([check(content)]) + b"\n"


def chars(value: int, width: int) -> bytes:
    """One value in ``width`` characters, most significant 6 bits first."""
    return bytes(OFFSET + ((value >> shift) & 63) for shift in range(6 * (width - 1), -1, -6))


def value_chars(values: np.ndarray, width: int) -> bytes:
    """Many values at once, concatenated (the payload of a scan before it is cut into lines)."""
    v = np.asarray(values, dtype=np.uint32)
    if v.size and int(v.max()) >= 1 << (6 * width):
        raise ValueError(f"a value does not fit in {width} characters")
    shifts = np.arange(6 * (width - 1), -1, -6, dtype=np.uint32)
    digits = ((v[:, None] >> shifts[None, :]) & 63).astype(np.uint8) + np.uint8(OFFSET)
    return digits.tobytes()


def data_lines(payload: bytes) -> list[bytes]:
    """A payload cut into 64-character blocks, each as a line (check character, LF); values may
    straddle two lines."""
    return [line(payload[i : i + BLOCK]) for i in range(0, len(payload), BLOCK)]
