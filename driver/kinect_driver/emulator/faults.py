"""Seeded, reproducible wire faults: the configuration and the per-frame fault plan.

Every decision for frame k of a stream run is drawn from a generator seeded by
``(Faults.seed, stream, plug epoch, run, k)``, so a fault pattern does not depend on timing, on how
many packets were lost for want of a transfer, or on the order threads ran in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .constants import HEADER_SIZE

# On average one stall per this many frame boundaries (when stall_ms > 0).
STALL_EVERY_FRAMES = 150
_PROBABILITIES = ("loss", "duplicate", "reorder", "corrupt", "truncate")


@dataclass(frozen=True, slots=True)
class Faults:
    """Wire faults, as probabilities per packet plus timed events.

    Attributes:
        loss: a packet is dropped.
        duplicate: a packet is sent twice in a row (same bytes, same seq).
        reorder: a packet swaps places with the next packet of the same endpoint (across a frame
            boundary too).
        corrupt: 1-3 of its 12 header bytes are changed to different values; the payload is intact.
        truncate: it is cut to a random length in [0, size).
        stall_ms: at seeded random frame boundaries (on average one in 150) the stream sends only
            zero-length packets for this many milliseconds; nothing is lost, later frames are late.
        unplug_at_s: wall-clock seconds after the Emulator was created at which the Kinect is
            unplugged (None: never).
        replug_at_s: wall-clock seconds after creation at which it is plugged back (needs unplug_at_s).
        seed: seed of every fault decision.
    """

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    stall_ms: float = 0
    unplug_at_s: float | None = None
    replug_at_s: float | None = None
    seed: int = 1

    def __post_init__(self) -> None:
        for name in _PROBABILITIES:
            value = getattr(self, name)
            if not _is_number(value) or not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"Faults.{name} must be a probability in [0, 1], got {value!r}")
        if not _is_number(self.stall_ms) or not 0 <= float(self.stall_ms) <= 60_000:
            raise ValueError(f"Faults.stall_ms must be in [0, 60000] ms, got {self.stall_ms!r}")
        for name in ("unplug_at_s", "replug_at_s"):
            value = getattr(self, name)
            if value is not None and (not _is_number(value) or float(value) < 0):
                raise ValueError(f"Faults.{name} must be None or seconds >= 0, got {value!r}")
        if self.replug_at_s is not None:
            if self.unplug_at_s is None:
                raise ValueError("Faults.replug_at_s needs Faults.unplug_at_s")
            if self.replug_at_s <= self.unplug_at_s:
                raise ValueError("Faults.replug_at_s must be later than Faults.unplug_at_s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Faults.seed must be an integer >= 0, got {self.seed!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Faults:
        """Build from a mapping, refusing keys that are not fields (ValueError naming the key)."""
        names = {f.name for f in fields(cls)}
        for key in values:
            if key not in names:
                raise ValueError(f"unknown fault parameter {key!r}; known: {sorted(names)}")
        return cls(**dict(values))

    @property
    def packet_faults(self) -> bool:
        """True when any per-packet probability is non-zero."""
        return any(getattr(self, name) > 0 for name in _PROBABILITIES)

    @property
    def active(self) -> bool:
        """True when frames can be touched at all (per-packet faults or stalls)."""
        return self.packet_faults or self.stall_ms > 0


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(slots=True)
class FramePlan:
    """What the wire does to one frame's packets.

    ``rows`` lists, in wire order, the base packet each wire packet carries (index into the frame's
    ``m`` packets; -1 = the first wire packet of the next frame, m = the last of the previous one:
    cross-frame reorders). ``lengths`` are the wire lengths; ``corrupt`` maps a wire index to
    (header positions, additive deltas mod 256).
    """

    rows: np.ndarray
    lengths: np.ndarray
    corrupt: dict[int, tuple[np.ndarray, np.ndarray]]
    touched: bool
    stall_before: bool
    # Reorder flag on the last wire packet: swap it with the next frame's first wire packet.
    swap_out_last: bool = False
    identity: bool = False
    # Base packets a fault touched (lost, duplicated, moved, corrupted, truncated).
    faulted_packets: int = 0
    # Per wire packet, which frame its base packet belongs to, relative to this one (-1, 0, +1);
    # None while no cross-frame reorder touched the frame.
    src: np.ndarray | None = None


def identity_plan(lengths: np.ndarray) -> FramePlan:
    """The plan of a frame no fault touches."""
    return FramePlan(rows=np.arange(len(lengths)), lengths=lengths, corrupt={}, touched=False,
                     stall_before=False, identity=True)


def draw_plan(faults: Faults, key: tuple[int, ...], base_lengths: np.ndarray, k: int) -> FramePlan:
    """Draw the fault plan of one frame (``key`` = stream, epoch, run, k) for its base packets."""
    m = len(base_lengths)
    rng = np.random.default_rng([faults.seed, *key])
    u = rng.random((5, m))
    lost = u[0] < faults.loss
    dup = u[1] < faults.duplicate
    reo = u[2] < faults.reorder
    cor = u[3] < faults.corrupt
    tru = u[4] < faults.truncate
    stall = bool(faults.stall_ms > 0 and k > 0 and rng.random() < 1.0 / STALL_EVERY_FRAMES)
    if not (lost.any() or dup.any() or reo.any() or cor.any() or tru.any()):
        plan = identity_plan(base_lengths)
        plan.stall_before = stall
        return plan

    lengths = base_lengths.copy()
    if tru.any():
        idx = np.nonzero(tru)[0]
        lengths[idx] = rng.integers(0, base_lengths[idx])
    corrupt_base: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i in np.nonzero(cor)[0]:
        count = int(rng.integers(1, 4))
        positions = rng.choice(HEADER_SIZE, size=count, replace=False)
        deltas = rng.integers(1, 256, size=count)
        corrupt_base[int(i)] = (positions, deltas)

    hit = lost | dup | cor | tru
    kept = np.nonzero(~lost)[0]
    rows = np.repeat(kept, np.where(dup[kept], 2, 1))
    wire_lengths = lengths[rows]
    corrupt = {w: corrupt_base[int(r)] for w, r in enumerate(rows) if int(r) in corrupt_base}

    # Reorder flags sit on the first wire copy of each flagged packet; a packet swapped into a
    # position does not start a swap of its own.
    first_copy = np.ones(len(rows), dtype=bool)
    first_copy[1:] = rows[1:] != rows[:-1]
    flagged = np.nonzero(first_copy & reo[rows])[0] if len(rows) else np.array([], dtype=int)
    swap_out_last = False
    skip = -1
    for p in flagged:
        p = int(p)
        if p <= skip:
            continue
        if p == len(rows) - 1:
            swap_out_last = True
            break
        hit[rows[p]] = hit[rows[p + 1]] = True
        rows[p], rows[p + 1] = rows[p + 1], rows[p]
        wire_lengths[p], wire_lengths[p + 1] = wire_lengths[p + 1], wire_lengths[p]
        a, b = corrupt.pop(p, None), corrupt.pop(p + 1, None)
        if a is not None:
            corrupt[p + 1] = a
        if b is not None:
            corrupt[p] = b
        skip = p + 1
    return FramePlan(rows=rows, lengths=wire_lengths, corrupt=corrupt, touched=bool(hit.any()),
                     stall_before=stall, swap_out_last=swap_out_last, faulted_packets=int(hit.sum()))


def link_reorder(prev: FramePlan, nxt: FramePlan) -> None:
    """Carry out ``prev``'s cross-frame reorder: its last wire packet swaps with ``nxt``'s first.

    Both frames are then touched (one had a packet moved out, and one moved in, each). Nothing
    happens when ``nxt`` sends no packet at all.
    """
    if not prev.swap_out_last or len(nxt.rows) == 0 or len(prev.rows) == 0:
        # Nothing to swap with: the flagged packet simply goes out in order.
        prev.swap_out_last = False
        return
    prev.faulted_packets += 1
    nxt.faulted_packets += 1
    for plan in (prev, nxt):
        if plan.identity:
            plan.rows = plan.rows.copy()
            plan.lengths = plan.lengths.copy()
            plan.identity = False
        if plan.src is None:
            plan.src = np.zeros(len(plan.rows), dtype=np.int8)
        plan.touched = True
    last = len(prev.rows) - 1
    prev.rows[last], nxt.rows[0] = nxt.rows[0], prev.rows[last]
    prev.lengths[last], nxt.lengths[0] = nxt.lengths[0], prev.lengths[last]
    prev.src[last], nxt.src[0] = nxt.src[0] + 1, prev.src[last] - 1
    a, b = prev.corrupt.pop(last, None), nxt.corrupt.pop(0, None)
    if a is not None:
        nxt.corrupt[0] = a
    if b is not None:
        prev.corrupt[last] = b
    prev.swap_out_last = False
