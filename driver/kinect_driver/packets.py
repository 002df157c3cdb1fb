"""Parsing of the camera's isochronous packets, vectorized over all packets of a USB transfer.

Each iso packet holds one Kinect packet: a 12-byte header then payload (``reference/kinect-v1-usb.md``
§3.2)::

    0-1 magic "RB" | 2 pad | 3 flag = stream base | kind | 4 unknown | 5 seq (8-bit, per endpoint)
    6-7 total packet length, big-endian | 8-11 timestamp, 60 MHz, little-endian u32

Zero-length packets are idle microframes. Everything that cannot be a packet of this stream is
counted and left out of the batch handed to the assembler.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .protocol import KIND_EOF, KIND_MOF, KIND_SOF, PACKET_HEADER_SIZE

__all__ = ["PacketBatch", "PacketStats", "parse_packets"]


@dataclass
class PacketStats:
    """What arrived on one endpoint, by kind. Cumulative."""

    packets: int = 0  # non-idle iso packets seen
    idle: int = 0  # zero-length iso packets (microframes with nothing to send)
    usb_errors: int = 0  # iso packets whose status was not COMPLETED, or whose length is impossible
    runts: int = 0  # shorter than a header
    invalid_magic: int = 0
    foreign: int = 0  # flag of another stream
    bad_flag: int = 0  # this stream's flag base with an unknown kind

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class PacketBatch:
    """The plausible packets of one transfer, in arrival order, as parallel arrays."""

    rows: np.ndarray  # index of each packet's slot in the transfer
    kind: np.ndarray  # flag & 0x0F: 1 SOF, 2 MOF, 5 EOF
    seq: np.ndarray  # 8-bit sequence number (as int16, so differences do not wrap)
    timestamp: np.ndarray  # uint32 device ticks
    payload_len: np.ndarray  # bytes after the header that actually arrived
    length_ok: np.ndarray  # bool: the header's length field equals what arrived

    def __len__(self) -> int:
        return int(self.rows.size)


_KIND_OK = np.zeros(16, dtype=bool)
_KIND_OK[[KIND_SOF, KIND_MOF, KIND_EOF]] = True
#: the 12-byte header as a record: one strided view over the transfer reads every packet's fields
_HEADER = np.dtype([("magic", "<u2"), ("pad", "u1"), ("flag", "u1"), ("unknown", "u1"), ("seq", "u1"),
                    ("length", ">u2"), ("timestamp", "<u4")])
_MAGIC = 0x4252  # "RB" read little-endian


def parse_packets(
    slots: np.ndarray, lengths: np.ndarray, statuses: np.ndarray, flag_base: int, stats: PacketStats
) -> PacketBatch:
    """Parse every iso packet of one transfer.

    ``slots`` is the transfer buffer as ``(n_packets, slot_size)`` uint8 (packet *i* starts at row *i*),
    ``lengths``/``statuses`` the per-packet ``actual_length``/``status``. ``stats`` is updated in place.
    """
    n, slot_size = slots.shape
    header = np.ndarray((n,), dtype=_HEADER, buffer=slots, strides=(slots.strides[0],))
    flag = header["flag"]
    lengths = lengths.astype(np.int64, copy=False)
    present = lengths > 0
    usable = present & (statuses == 0) & (lengths <= slot_size)
    sized = usable & (lengths >= PACKET_HEADER_SIZE)
    magic = sized & (header["magic"] == _MAGIC)
    ours = magic & ((flag & 0xF0) == flag_base)
    good = ours & _KIND_OK[flag & 0x0F]
    n_present = int(np.count_nonzero(present))
    n_good = int(np.count_nonzero(good))
    stats.packets += n_present
    stats.idle += n - n_present
    if n_good != n_present:  # something other than this stream's packets: say what
        n_usable, n_sized = int(np.count_nonzero(usable)), int(np.count_nonzero(sized))
        n_magic, n_ours = int(np.count_nonzero(magic)), int(np.count_nonzero(ours))
        stats.usb_errors += n_present - n_usable
        stats.runts += n_usable - n_sized
        stats.invalid_magic += n_sized - n_magic
        stats.foreign += n_magic - n_ours
        stats.bad_flag += n_ours - n_good
    if n_good == n:
        rows, h, arrived = _ALL_ROWS[:n] if n <= _ALL_ROWS.size else np.arange(n), header, lengths
    else:
        rows = np.flatnonzero(good)
        h, arrived = header[rows], lengths[rows]
    return PacketBatch(
        rows=rows,
        kind=h["flag"] & 0x0F,
        seq=h["seq"].astype(np.int16),
        timestamp=h["timestamp"],
        payload_len=arrived - PACKET_HEADER_SIZE,
        length_ok=h["length"] == arrived,
    )


_ALL_ROWS = np.arange(256)
