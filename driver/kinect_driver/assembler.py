"""Frame assembly: packets of one stream in, frames out. Pure code: no USB, no threads, no clocks.

The rules follow libfreenect's ``stream_process`` (``reference/kinect-v1-usb.md`` §3.5) — wait for a
start-of-frame packet, follow the 8-bit packet sequence number, resynchronise on a gap of more than 5
packets or on a flag that disagrees with the packet's position — with deliberate differences, because
a frame we deliver must be exactly the frame the camera sent:

* A frame is **complete** only if every one of its packets arrived once, in its place, with the
  header's length field equal to what arrived and exactly the payload size its position requires.
  libfreenect delivers frames with lost packets (stale data in the gaps), copies short packets, and
  declares a frame done when a gap runs past its end; here all of those frames are *incomplete*.
* A packet up to :attr:`FrameAssembler.MAX_LATE` behind the expected sequence number is a duplicate or
  a late (reordered) packet: it fills its place if that place is still empty, is ignored if it repeats
  what is there, and makes the frame incomplete if it contradicts it. libfreenect resyncs instead.
* If the last packet's timestamp disagrees with the two packets before it while those agree, the
  frame's header was damaged and it is incomplete (every packet of a frame carries the frame's
  timestamp; a device whose packets carry distinct timestamps never trips this rule).

The common case — consecutive packets in sequence with the expected flags — is handled for a whole run
of packets at once with numpy; only packets that break the pattern take the per-packet path.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .packets import PacketBatch, PacketStats, parse_packets
from .protocol import KIND_EOF, KIND_MOF, KIND_SOF, PACKET_HEADER_SIZE, TICKS_PER_FRAME, StreamMode

__all__ = ["AssembledFrame", "AssemblerStats", "FrameAssembler"]

_IGNORE_UNKNOWN_BYTE = np.uint64(~(0xFF << 32) & 0xFFFFFFFFFFFFFFFF)  # header byte 4: meaning unknown


@dataclass
class AssemblerStats:
    """Counters of one stream's assembly. Cumulative since the stream started."""

    frames_complete: int = 0
    frames_incomplete: int = 0  # finished with packets missing, damaged or contradictory
    frames_skipped: int = 0  # frames of which no packet arrived, inferred from timestamps
    packets_lost: int = 0  # sequence-number gaps (counted modulo 256 for gaps that lose sync)
    resyncs: int = 0
    flag_mismatches: int = 0
    duplicates: int = 0
    late_packets: int = 0  # reordered packets put in their place
    conflicts: int = 0  # a repeated packet that disagrees with the first copy
    timestamp_mismatches: int = 0
    frames_merged: int = 0  # pieces of a frame already finished (after a damaged SOF flag)
    unsynced_packets: int = 0  # dropped while waiting for a start of frame

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class AssembledFrame:
    """A finished frame: packed bytes as the camera sent them, plus what is known about it."""

    data: np.ndarray  # uint8, the packed frame (mode.frame_bytes)
    timestamp: int  # 32-bit device ticks: the last packet's (for incomplete frames: the last one received)
    complete: bool
    seq: int  # frames started since the assembler was created or reset
    missing: np.ndarray  # bool per packet position: did not arrive intact
    lost_packets: int


class _FrameBuffer:
    __slots__ = ("good", "got", "rows", "ts")

    def __init__(self, n: int, payload: int) -> None:
        self.rows = np.empty((n, payload), dtype=np.uint8)
        self.got = np.zeros(n, dtype=bool)
        self.good = np.zeros(n, dtype=bool)
        self.ts = np.zeros(n, dtype=np.uint32)


class FrameAssembler:
    """Assembles the frames of one stream mode from parsed packet batches.

    ``feed`` returns the frames finished by the batch, complete or not; the caller decides whether
    incomplete frames are dropped or delivered marked.
    """

    MAX_GAP = 5  # libfreenect's limit: a larger sequence gap loses sync
    MAX_LATE = 2  # a packet this far behind is a duplicate or an adjacent swap

    def __init__(self, mode: StreamMode) -> None:
        self.mode = mode
        self.stats = AssemblerStats()
        self._n = mode.packets_per_frame
        self._payload = mode.payload_size
        self._expected_len = np.full(self._n, mode.payload_size, dtype=np.int64)
        self._expected_len[-1] = mode.last_payload_size
        self._kind_at = np.full(self._n, KIND_MOF, dtype=np.uint8)
        self._kind_at[0] = KIND_SOF
        self._kind_at[-1] = KIND_EOF
        self._steps = np.arange(max(self._n, 256), dtype=np.int16)
        # header bytes 0-7 of a full middle-of-frame packet with sequence number s, read as one
        # little-endian u64: "RB", pad 0, flag, (unknown byte, masked), s, big-endian length
        self._full_packet = PACKET_HEADER_SIZE + mode.payload_size
        base = 0x4252 | (mode.flag_base | KIND_MOF) << 24 | (self._full_packet >> 8) << 48 | (self._full_packet & 0xFF) << 56
        self._mof_words = np.array([base | seq << 40 for seq in range(256)], dtype=np.uint64)
        self.reset()

    def reset(self) -> None:
        """Forget any partial frame and sync, as when a stream (re)starts. Counters are kept."""
        self._synced = False
        self._ever_synced = False
        self._first_unsynced_seq: int | None = None  # last packet seen before the very first SOF
        self._first_unsynced_ts: int | None = None
        self._expected = 0
        self._pos = 0
        self._frame: _FrameBuffer | None = None
        self._next_seq = 0
        self._last_complete: tuple[int, int] | None = None  # (timestamp, seq) of the last complete frame
        self._last_finished_ts: int | None = None

    # --- feeding -----------------------------------------------------------------------------------
    def feed_transfer(
        self, slots: np.ndarray, lengths: np.ndarray, statuses: np.ndarray, stats: PacketStats
    ) -> list[AssembledFrame]:
        """Consume one iso transfer as it came off the bus: ``parse_packets`` then :meth:`feed`.

        Most transfers hold nothing but full middle-of-frame packets in sequence; those are checked
        with one comparison of their first 8 header bytes against what the sequence predicts and
        placed with one copy, the same result in a fraction of the operations.
        """
        n = lengths.size
        if self._synced and self._pos > 0 and self._pos + n < self._n and self._frame is not None:
            words = np.ndarray((n,), dtype="<u8", buffer=slots, strides=(slots.strides[0],))
            expected = self._mof_words[(self._expected + self._steps[:n]) & 0xFF]
            if (
                ((words & _IGNORE_UNKNOWN_BYTE) == expected).all()
                and (lengths == self._full_packet).all()
                and not statuses.any()
            ):
                f, p0 = self._frame, self._pos
                f.rows[p0 : p0 + n] = slots[:, PACKET_HEADER_SIZE : PACKET_HEADER_SIZE + self._payload]
                f.got[p0 : p0 + n] = True
                f.good[p0 : p0 + n] = True
                f.ts[p0 : p0 + n] = np.ndarray((n,), dtype="<u4", buffer=slots, offset=8, strides=(slots.strides[0],))
                self._pos += n
                self._expected = (self._expected + n) & 0xFF
                stats.packets += n
                return []
        return self.feed(parse_packets(slots, lengths, statuses, self.mode.flag_base, stats), slots)

    def feed(self, batch: PacketBatch, slots: np.ndarray) -> list[AssembledFrame]:
        """Consume one transfer's packets (``slots`` is the transfer as ``(n, slot_size)`` uint8)."""
        if slots.shape[1] < PACKET_HEADER_SIZE + self._payload:
            raise ValueError(f"iso packet slots of {slots.shape[1]} bytes cannot hold {self.mode.name} packets")
        out: list[AssembledFrame] = []
        i, m = 0, len(batch)
        while i < m:
            if self._synced:
                k = self._run_length(batch, i, m)
                if k:
                    self._place_run(batch, slots, i, k, out)
                    i += k
                    continue
            self._one(batch, slots, i, out)
            i += 1
        return out

    def _run_length(self, batch: PacketBatch, i: int, m: int) -> int:
        """How many packets from i on are exactly what the sequence expects (stopping at frame end)."""
        limit = min(m - i, self._n - self._pos)
        expected_seq = (self._expected + self._steps[:limit]) & 0xFF
        ok = (batch.seq[i : i + limit] == expected_seq) & (
            batch.kind[i : i + limit] == self._kind_at[self._pos : self._pos + limit]
        )
        return limit if ok.all() else int(ok.argmin())

    def _place_run(self, batch: PacketBatch, slots: np.ndarray, i: int, k: int, out: list) -> None:
        if self._frame is None:
            self._frame = _FrameBuffer(self._n, self._payload)
        f, p0, p1 = self._frame, self._pos, self._pos + k
        f.rows[p0:p1] = slots[batch.rows[i : i + k], PACKET_HEADER_SIZE : PACKET_HEADER_SIZE + self._payload]
        f.got[p0:p1] = True
        f.good[p0:p1] = (batch.payload_len[i : i + k] == self._expected_len[p0:p1]) & batch.length_ok[i : i + k]
        f.ts[p0:p1] = batch.timestamp[i : i + k]
        self._pos = p1
        self._expected = (self._expected + k) & 0xFF
        if p1 == self._n:
            self._finish(out)

    def _one(self, batch: PacketBatch, slots: np.ndarray, i: int, out: list) -> None:
        """The per-packet path: sync, gaps, late packets, flag checks."""
        kind, seq = int(batch.kind[i]), int(batch.seq[i])
        if not self._synced:
            if kind != KIND_SOF:
                self.stats.unsynced_packets += 1
                if not self._ever_synced:
                    self._first_unsynced_seq = seq
                    self._first_unsynced_ts = int(batch.timestamp[i])
                return
            if (
                not self._ever_synced
                and self._first_unsynced_seq is not None
                and 0 < (seq - self._first_unsynced_seq) & 0xFF < 128
            ):
                # the stream's first frame began before its start of frame reached us: it counts
                self._next_seq += 1
                self.stats.frames_incomplete += 1
                self._last_finished_ts = self._first_unsynced_ts
            self._sync(seq)
        gap = (seq - self._expected) & 0xFF
        if gap and gap <= self.MAX_GAP:
            self.stats.packets_lost += gap
            if self._pos + gap >= self._n:  # the gap runs past the end of this frame
                next_pos = self._pos + gap - self._n
                self._finish(out)
                self._frame = _FrameBuffer(self._n, self._payload)
                self._pos = next_pos
            else:
                self._pos += gap
            self._expected = seq
        elif gap >= 256 - self.MAX_LATE:
            if self._late(batch, slots, i, kind, 256 - gap):
                return
            # a start of frame that fits nowhere: the stream moved on without us, begin again from it
            self._resync(out)
            self._sync(seq)
        elif gap:
            self.stats.packets_lost += gap
            self._resync(out)
            if kind != KIND_SOF:
                return
            self._sync(seq)
        if kind != self._kind_at[self._pos]:
            self.stats.flag_mismatches += 1
            self._resync(out)
            if kind != KIND_SOF:
                return
            self._sync(seq)
        if self._frame is None:
            self._frame = _FrameBuffer(self._n, self._payload)
        self._put(self._frame, self._pos, batch, slots, i)
        self._pos += 1
        self._expected = (seq + 1) & 0xFF
        if self._pos == self._n:
            self._finish(out)

    def _late(self, batch: PacketBatch, slots: np.ndarray, i: int, kind: int, back: int) -> bool:
        """A packet ``back`` places behind the expected one. False: an SOF to resync on."""
        f, place = self._frame, self._pos - back
        if f is None or place < 0 or kind != self._kind_at[place]:
            if kind == KIND_SOF:
                return False
            self.stats.duplicates += 1  # belongs to a frame already finished, or is nonsense
            return True
        if not f.got[place]:
            self._put(f, place, batch, slots, i)
            self.stats.late_packets += 1
            return True
        row = batch.rows[i]
        same = (
            np.array_equal(f.rows[place], slots[row, PACKET_HEADER_SIZE : PACKET_HEADER_SIZE + self._payload])
            and f.ts[place] == batch.timestamp[i]
            and bool(f.good[place])
            == bool(batch.length_ok[i] and batch.payload_len[i] == self._expected_len[place])
        )
        if same:
            self.stats.duplicates += 1
        else:
            f.good[place] = False
            self.stats.conflicts += 1
        return True

    def _put(self, f: _FrameBuffer, place: int, batch: PacketBatch, slots: np.ndarray, i: int) -> None:
        f.rows[place] = slots[batch.rows[i], PACKET_HEADER_SIZE : PACKET_HEADER_SIZE + self._payload]
        f.got[place] = True
        f.good[place] = bool(batch.length_ok[i]) and int(batch.payload_len[i]) == int(self._expected_len[place])
        f.ts[place] = batch.timestamp[i]

    # --- frame boundaries --------------------------------------------------------------------------
    def _sync(self, seq: int) -> None:
        self._synced = self._ever_synced = True
        self._expected = seq
        self._pos = 0
        self._frame = _FrameBuffer(self._n, self._payload)

    def _resync(self, out: list) -> None:
        self.stats.resyncs += 1
        if self._frame is not None:
            self._finish(out)
        self._synced = False
        self._pos = 0

    def _finish(self, out: list) -> None:
        f, self._frame, self._pos = self._frame, None, 0
        if f is None:
            return
        intact = f.got & f.good
        complete = bool(intact.all())
        n = self._n
        if complete and n >= 3 and f.ts[n - 2] == f.ts[n - 3] and f.ts[n - 1] != f.ts[n - 2]:
            complete = False
            intact[n - 1] = False
            self.stats.timestamp_mismatches += 1
        received = np.flatnonzero(f.got)
        timestamp = int(f.ts[n - 1]) if f.got[n - 1] else (int(f.ts[received[-1]]) if received.size else None)
        if not complete and timestamp is not None and timestamp == self._last_finished_ts:
            # more packets of the frame just finished, after a resync on a damaged start-of-frame flag:
            # the same frame, not a new one
            self.stats.frames_merged += 1
            return
        if complete:
            self.stats.frames_complete += 1
        else:
            self.stats.frames_incomplete += 1
        seq = self._assign_seq(timestamp if complete else None)
        self._last_finished_ts = timestamp
        if timestamp is None:
            return  # a frame we only know started: it counts, but there is nothing to deliver
        missing = ~intact
        out.append(
            AssembledFrame(
                data=f.rows.reshape(-1)[: self.mode.frame_bytes],
                timestamp=timestamp,
                complete=complete,
                seq=seq,
                missing=missing,
                lost_packets=int(np.count_nonzero(missing)),
            )
        )

    def _assign_seq(self, complete_timestamp: int | None) -> int:
        """Frames the device started since reset.

        Counted one per finished frame, and — once a complete frame anchors it — from the device clock
        (frames are 2 000 000 ticks apart), which also counts frames of which nothing arrived.
        """
        seq = self._next_seq
        if complete_timestamp is not None:
            if self._last_complete is not None:
                last_ts, last_seq = self._last_complete
                ratio = ((complete_timestamp - last_ts) & 0xFFFFFFFF) / TICKS_PER_FRAME
                frames = round(ratio)
                if 1 <= frames <= 1_000_000 and abs(ratio - frames) < 0.25:
                    if last_seq + frames > seq:
                        self.stats.frames_skipped += last_seq + frames - seq
                    seq = last_seq + frames
            self._last_complete = (complete_timestamp, seq)
        self._next_seq = seq + 1
        return seq
