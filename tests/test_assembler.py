"""Frame assembly from byte fixtures: the clean path, every fault rule, and property-based fuzzing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinect_driver.assembler import FrameAssembler
from kinect_driver.packets import PacketStats, parse_packets
from kinect_driver.protocol import DEPTH_10BIT, DEPTH_11BIT, IR_10BIT, StreamMode

from . import wirekit
from .wirekit import Packet

MODES = [DEPTH_11BIT, DEPTH_10BIT, IR_10BIT]


def random_frames(mode: StreamMode, count: int, seed: int = 0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, mode.frame_bytes, dtype=np.uint8).tobytes() for _ in range(count)]


def run(mode: StreamMode, packets: list[Packet | None], assembler: FrameAssembler | None = None):
    assembler = assembler or FrameAssembler(mode)
    stats = PacketStats()
    out = []
    for slots, lengths, statuses in wirekit.transfers(packets):
        batch = parse_packets(slots, lengths, statuses, mode.flag_base, stats)
        out.extend(assembler.feed(batch, slots))
    return out, assembler, stats


def make(mode: StreamMode, count: int = 3, seed: int = 0, **kw):
    frames = random_frames(mode, count, seed)
    return frames, wirekit.stream(frames, mode.flag_base, mode.payload_size, **kw)


def positions(packets, frame):
    return [i for i, p in enumerate(packets) if p is not None and p.frame == frame]


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_clean_stream_gives_every_frame_exactly(mode):
    frames, packets = make(mode, 4, seq0=250)  # the 8-bit sequence number wraps inside frame 0
    out, asm, stats = run(mode, packets)
    assert [f.complete for f in out] == [True] * 4
    assert [f.seq for f in out] == [0, 1, 2, 3]
    assert [f.timestamp for f in out] == [1000 + k * 2_000_000 for k in range(4)]
    for f, sent in zip(out, frames):
        assert f.data.tobytes() == sent
        assert f.lost_packets == 0
    assert asm.stats.frames_complete == 4 and asm.stats.packets_lost == 0
    assert stats.idle > 0 and stats.invalid_magic == 0


def test_layout_matches_reference():
    from .golden import FRAME_LAYOUT

    by_name = {"11bit": DEPTH_11BIT, "10bit": DEPTH_10BIT, "ir10": IR_10BIT}
    for name, packets, payload, last in FRAME_LAYOUT:
        mode = by_name[name]
        assert (mode.packets_per_frame, mode.payload_size, mode.last_payload_size) == (packets, payload, last)


def test_starting_mid_frame_waits_for_a_start_of_frame():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3)
    out, asm, _ = run(mode, packets[100:])
    assert [f.data.tobytes() for f in out] == frames[1:]
    assert asm.stats.unsynced_packets == mode.packets_per_frame - 100


def test_a_lost_packet_makes_its_frame_incomplete_and_only_that_one():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3)
    victim = positions(packets, 1)[57]
    del packets[victim]
    out, asm, _ = run(mode, packets)
    assert [f.complete for f in out] == [True, False, True]
    assert np.flatnonzero(out[1].missing).tolist() == [57]
    assert out[1].lost_packets == 1 and asm.stats.packets_lost == 1
    assert out[2].data.tobytes() == frames[2] and out[2].seq == 2


def test_a_long_gap_resyncs_at_the_next_frame():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3)
    p = positions(packets, 1)
    del packets[p[10] : p[30]]
    out, asm, _ = run(mode, packets)
    complete = [f for f in out if f.complete]
    assert [f.data.tobytes() for f in complete] == [frames[0], frames[2]]
    assert [f.seq for f in complete] == [0, 2]
    assert asm.stats.resyncs == 1


def test_a_whole_frame_lost_shows_as_a_seq_gap():
    mode = IR_10BIT
    frames, packets = make(mode, 4)
    packets = [p for p in packets if p is None or p.frame != 2]
    out, asm, _ = run(mode, packets)
    assert [f.seq for f in out if f.complete] == [0, 1, 3]
    assert asm.stats.frames_skipped >= 1


def test_duplicates_and_adjacent_swaps_are_repaired():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3)
    p = positions(packets, 0)
    packets.insert(p[20] + 1, packets[p[20]])  # a duplicate
    p = positions(packets, 1)
    packets[p[40]], packets[p[41]] = packets[p[41]], packets[p[40]]  # a reorder
    out, asm, _ = run(mode, packets)
    assert [f.complete for f in out] == [True, True, True]
    assert [f.data.tobytes() for f in out] == frames
    assert asm.stats.duplicates == 1 and asm.stats.late_packets == 1


def test_a_swap_across_the_frame_boundary_loses_only_the_first_frame():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3, idle=0)
    eof0 = positions(packets, 0)[-1]
    packets[eof0], packets[eof0 + 1] = packets[eof0 + 1], packets[eof0]
    out, _, _ = run(mode, packets)
    complete = [f for f in out if f.complete]
    assert [f.data.tobytes() for f in complete] == frames[1:]


@pytest.mark.parametrize("where", ["first", "middle", "last"])
def test_a_truncated_packet_makes_the_frame_incomplete(where):
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    index = {"first": 0, "middle": 100, "last": -1}[where]
    i = positions(packets, 0)[index]
    packets[i] = Packet(packets[i].data[:-7], 0)
    out, _, _ = run(mode, packets)
    assert not out[0].complete and out[0].lost_packets == 1
    assert out[-1].complete and out[-1].data.tobytes() == frames[1]


def test_a_packet_longer_than_its_place_is_not_accepted():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    i = positions(packets, 0)[-1]
    data = bytearray(packets[i].data + b"\x00" * 8)
    data[6:8] = len(data).to_bytes(2, "big")  # a consistent header: the size is what is wrong
    packets[i] = Packet(bytes(data), 0)
    out, _, _ = run(mode, packets)
    assert not out[0].complete and out[1].complete


def test_usb_error_packets_count_as_lost():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    i = positions(packets, 0)[3]
    packets[i] = Packet(packets[i].data, 0, status=1)
    out, _, stats = run(mode, packets)
    assert [f.complete for f in out] == [False, True]
    assert stats.usb_errors == 1


def test_the_last_packets_timestamp_must_agree_with_its_predecessors():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    i = positions(packets, 0)[-1]
    data = bytearray(packets[i].data)
    data[8] ^= 0x01
    packets[i] = Packet(bytes(data), 0)
    out, asm, _ = run(mode, packets)
    assert [f.complete for f in out] == [False, True]
    assert asm.stats.timestamp_mismatches == 1


def test_foreign_and_garbled_packets_are_counted_not_used():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    video = wirekit.frame_packets(b"\x00" * 5000, 0x80, 1908, 0, 0, -1)
    packets[5:5] = video
    packets.insert(10, Packet(b"XX" + bytes(100), -1))
    packets.insert(11, Packet(b"RB", -1))
    out, _, stats = run(mode, packets)
    assert [f.complete for f in out] == [True, True]
    assert stats.foreign == len(video) and stats.invalid_magic == 1 and stats.runts == 1


def _corrupt(packet: Packet, byte: int, value: int) -> Packet:
    data = bytearray(packet.data)
    data[byte] = value
    return Packet(bytes(data), packet.frame)


@pytest.mark.parametrize("byte", range(12))
@pytest.mark.parametrize("where", [0, 1, 120, -3, -2, -1])
def test_any_single_header_byte_damage_never_yields_a_wrong_frame(byte, where):
    mode = DEPTH_11BIT
    frames, packets = make(mode, 3, seed=byte)
    i = positions(packets, 1)[where]
    original = packets[i].data[byte]
    for value in {(original + d) & 0xFF for d in (1, 2, 3, 5, 128, 255)} | {0, 0xFF, 0x71, 0x72, 0x75}:
        if value == original:
            continue
        damaged = list(packets)
        damaged[i] = _corrupt(packets[i], byte, value)
        out, _, _ = run(mode, damaged)
        by_ts = {1000 + k * 2_000_000: frames[k] for k in range(3)}
        for f in out:
            if f.complete:
                assert f.data.tobytes() == by_ts[f.timestamp]
        assert [f.timestamp for f in out if f.complete][:1] == [1000]
        assert out[-1].complete and out[-1].timestamp == 1000 + 2 * 2_000_000  # the next frame is clean


# --- property-based fuzzing -------------------------------------------------------------------------
def apply_faults(packets: list[Packet | None], events) -> tuple[list[Packet | None], set[int]]:
    """Apply (index, kind, byte, value, cut) events: at most one per packet, one corruption per frame."""
    touched: set[int] = set()
    corrupted_frames: set[int] = set()
    out: list[Packet | None] = list(packets)
    for index, kind, byte, value, cut in sorted(events, reverse=True):  # back to front: indexes stay valid
        if index >= len(out):
            continue
        p = out[index]
        if p is None or index in touched or index + 1 in touched:
            continue
        if kind == "drop":
            del out[index]
        elif kind == "dup":
            out.insert(index, p)
        elif kind == "swap" and index + 1 < len(out) and out[index + 1] is not None:
            out[index], out[index + 1] = out[index + 1], out[index]
            touched.add(index + 1)
        elif kind == "truncate":
            out[index] = Packet(p.data[: min(cut, len(p.data) - 1)], p.frame)
        elif kind == "corrupt" and p.frame not in corrupted_frames and p.data[byte] != value:
            corrupted_frames.add(p.frame)
            out[index] = _corrupt(p, byte, value)
        else:
            continue
        touched.add(index)
    faulted = {p.frame for i, p in enumerate(packets) if p is not None and i in touched}
    return out, faulted


fault_cases = st.tuples(
    st.sampled_from([m.name for m in MODES]),
    st.integers(2, 4),  # frames
    st.integers(0, 5),  # content seed
    st.integers(0, 255),  # first sequence number
    st.integers(0, 30),  # idle microframes between frames
    st.lists(
        st.tuples(st.integers(0, 1100), st.sampled_from(["drop", "dup", "swap", "truncate", "corrupt"]),
                  st.integers(0, 11), st.integers(0, 255), st.integers(0, 1900)),
        max_size=12,
    ),
)


@settings(max_examples=int(__import__("os").environ.get("FUZZ_EXAMPLES", 200)), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fault_cases)
def test_faults_never_yield_a_wrong_complete_frame_and_clean_frames_always_arrive(case):
    name, count, seed, seq0, idle, events = case
    mode = {m.name: m for m in MODES}[name]
    frames = random_frames(mode, count, seed)
    packets = wirekit.stream(frames, mode.flag_base, mode.payload_size, seq0=seq0, idle=idle)
    packets, faulted = apply_faults(packets, events)
    out, _, _ = run(mode, packets)
    by_ts = {1000 + k * 2_000_000: (k, frames[k]) for k in range(len(frames))}
    delivered = set()
    for f in out:
        if f.complete:
            k, sent = by_ts[f.timestamp]
            assert f.data.tobytes() == sent
            assert f.seq == k
            delivered.add(k)
    clean = set(range(len(frames))) - faulted
    assert clean <= delivered


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=1920), min_size=1, max_size=64), st.sampled_from(MODES))
def test_garbage_never_raises_and_never_completes_a_frame(chunks, mode):
    packets = [Packet(c, -1) if c else None for c in chunks]
    out, _, _ = run(mode, packets)
    assert not any(f.complete for f in out)


def run_transfers(mode: StreamMode, packets: list[Packet | None]):
    """The stream's own path: whole transfers through feed_transfer (with its fast path)."""
    assembler, stats, out = FrameAssembler(mode), PacketStats(), []
    for slots, lengths, statuses in wirekit.transfers(packets):
        out.extend(assembler.feed_transfer(slots, lengths, statuses, stats))
    return out, assembler, stats


@settings(max_examples=int(__import__("os").environ.get("FUZZ_EXAMPLES", 200)), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(fault_cases)
def test_the_transfer_fast_path_gives_exactly_what_the_packet_path_gives(case):
    name, count, seed, seq0, idle, events = case
    mode = {m.name: m for m in MODES}[name]
    frames = random_frames(mode, count, seed)
    packets, _ = apply_faults(wirekit.stream(frames, mode.flag_base, mode.payload_size, seq0=seq0, idle=idle), events)
    slow, slow_asm, slow_stats = run(mode, packets)
    fast, fast_asm, fast_stats = run_transfers(mode, packets)
    assert [(f.timestamp, f.seq, f.complete, f.lost_packets) for f in fast] == \
        [(f.timestamp, f.seq, f.complete, f.lost_packets) for f in slow]
    for a, b in zip(fast, slow):
        assert np.array_equal(a.missing, b.missing)
        rows = mode.payload_size
        intact = np.repeat(~a.missing, rows)[: mode.frame_bytes]  # missing packets' bytes are undefined
        assert np.array_equal(a.data[intact], b.data[intact])
    assert fast_asm.stats == slow_asm.stats and fast_stats == slow_stats


def test_the_fast_path_is_taken_for_clean_middle_of_frame_transfers():
    mode = DEPTH_11BIT
    frames, packets = make(mode, 2)
    asm, stats = FrameAssembler(mode), PacketStats()
    taken = 0
    original = asm.feed

    def counting_feed(*args):
        nonlocal taken
        taken += 1
        return original(*args)

    asm.feed = counting_feed
    transfers = list(wirekit.transfers(packets))
    out = [f for t in transfers for f in asm.feed_transfer(*t, stats)]
    assert [f.data.tobytes() for f in out] == frames
    assert taken <= len(transfers) // 4  # only transfers at frame boundaries take the packet path
