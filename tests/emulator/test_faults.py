"""Wire faults: each kind's effect on the packets, and the exactness of SentFrame.faulted."""

from __future__ import annotations

import itertools

import pytest
from conftest import DEPTH_EP, open_camera, start_depth
from isoharness import IsoClient

from kinect_driver.emulator import T0, Faults
from kinect_driver.emulator.packing import pack11

M, PAYLOAD = 242, 1748


def ideal_packets(emu, k: int) -> list[bytes]:
    """Frame k's packets as the reference says they must be (11-bit depth, first run of the plug)."""
    ts = T0["depth"] + k * 2_000_000
    packed = pack11(emu.sent("depth", ts)).tobytes()
    out = []
    for i in range(M):
        payload = packed[i * PAYLOAD:(i + 1) * PAYLOAD]
        flag = 0x70 | (1 if i == 0 else 5 if i == M - 1 else 2)
        seq = (k * M + i) & 0xFF
        out.append(b"RB" + bytes((0, flag, 0x42, seq)) + (12 + len(payload)).to_bytes(2, "big")
                   + (ts & 0xFFFFFFFF).to_bytes(4, "little") + payload)
    return out


def capture(make_emu, faults: Faults, frames: int, record=True):
    emu = make_emu(faults=faults)
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, record=record) as c:
        start_depth(dev)
        assert c.wait(lambda c: len(emu.history("depth")) > frames + 1, 20)
        # Completions arrive in order: once the transfers spanning frame frames + 1 (plus room for
        # a stall) are back, every packet of the frames examined has been delivered.
        needed = (round((frames + 2) * 800 / 3) + 200) // 16
        assert c.wait(lambda c: c.completions >= needed, 10)
        packets = c.all_packets()
    return emu, packets


def intact(received: list[bytes], ideal: list[bytes]) -> bool:
    """The frame's packets arrived exactly, contiguously, with nothing extra at either edge."""
    m = len(ideal)
    for pos in (i for i, p in enumerate(received) if p == ideal[0]):
        if received[pos:pos + m] == ideal and (pos == 0 or received[pos - 1] != ideal[0]) \
                and (pos + m >= len(received) or received[pos + m] != ideal[-1]):
            return True
    return False


def test_faulted_is_exact_under_mixed_faults(make_emu):
    faults = Faults(loss=0.0005, duplicate=0.0005, reorder=0.0005, corrupt=0.0005, truncate=0.0005, seed=3)
    emu, packets = capture(make_emu, faults, 40)
    received = [p.data for p in packets if p.length]
    history = emu.history("depth")[:40]
    flags = [f.faulted for f in history]
    assert 5 <= sum(flags) <= 35  # a mix of touched and untouched frames
    for f in history:
        assert intact(received, ideal_packets(emu, f.seq)) == (not f.faulted), f
    assert emu.stats("depth")["packets_faulted"] >= sum(flags)
    assert emu.stats("depth")["packets_lost_no_transfer"] == 0


def test_loss(make_emu):
    emu, packets = capture(make_emu, Faults(loss=0.01, seed=1), 10)
    received = [p.data for p in packets if p.length]
    sent = len(emu.history("depth"))
    expected = [p for k in range(sent) for p in ideal_packets(emu, k)]
    expected_set, received_set = set(expected), set(received)
    assert all(r in expected_set for r in received)  # nothing altered or added, only dropped
    it = iter(received)
    assert all(any(r == e for r in it) for e in expected if e in received_set)  # order kept
    missing = [e for e in expected[:M * 10] if e not in received_set]
    assert 5 <= len(missing) <= 60


def test_duplicate(make_emu):
    emu, packets = capture(make_emu, Faults(duplicate=0.01, seed=1), 10)
    received = [p.data for p in packets if p.length]
    pairs = [i for i in range(len(received) - 1) if received[i] == received[i + 1]]
    assert len(pairs) >= 5
    deduped = [p for i, p in enumerate(received) if i == 0 or p != received[i - 1]]
    expected = [p for k in range(10) for p in ideal_packets(emu, k)]
    assert deduped[:len(expected)] == expected


def test_reorder_including_across_frames(make_emu):
    emu, packets = capture(make_emu, Faults(reorder=0.3, seed=1), 20, record="headers")
    data = [p.data for p in packets if p.length]
    seqs = [d[5] for d in data]
    swaps = [i for i in range(len(seqs) - 1) if (seqs[i] - seqs[i + 1]) & 0xFF == 1]
    assert len(swaps) > 100
    assert sorted(seqs[:M * 20]) != seqs[:M * 20]
    # Across a frame boundary: a start-of-frame packet ahead of the previous frame's end.
    flags = [d[3] for d in data]
    crossings = [i for i in range(len(flags) - 1) if flags[i] == 0x71 and flags[i + 1] == 0x75]
    assert crossings
    for i in crossings:
        assert int.from_bytes(data[i][8:12], "little") != int.from_bytes(data[i + 1][8:12], "little")
    history = emu.history("depth")[:20]
    assert all(f.faulted for f in history)
    # Nothing lost: every base packet arrived exactly once.
    assert len(data[:M * 20]) == M * 20


def test_corrupt_changes_only_header_bytes(make_emu):
    emu, packets = capture(make_emu, Faults(corrupt=0.01, seed=2), 8)
    sof = [i for i, p in enumerate(packets) if p.length and p.data[3] == 0x71]
    changed = 0
    # Corruption moves nothing: frame k occupies microframes round(k*800/3) .. + 242.
    for k in range(8):
        start = round(k * 800 / 3)
        ideal = ideal_packets(emu, k)
        for i in range(M):
            got, want = packets[start + i].data, ideal[i]
            assert len(got) == len(want) and got[12:] == want[12:]
            diff = sum(a != b for a, b in zip(got[:12], want[:12]))
            assert diff in (0, 1, 2, 3)
            changed += diff > 0
    assert changed >= 5
    assert sof  # some SOF flags may be corrupted, most survive


def test_truncate_shortens(make_emu):
    emu, packets = capture(make_emu, Faults(truncate=0.01, seed=2), 8)
    short = 0
    for k in range(8):
        start = round(k * 800 / 3)
        ideal = ideal_packets(emu, k)
        for i in range(M):
            got = packets[start + i].data
            assert ideal[i].startswith(got)
            short += len(got) < len(ideal[i])
    assert short >= 5


def test_stall_delays_frames_without_loss(make_emu):
    from kinect_driver.emulator.faults import draw_plan
    from kinect_driver.emulator.packetizer import MODES, Packetizer

    lengths = Packetizer(MODES["11bit"]).lengths
    # Find a fault seed whose first stall falls early (decisions are seeded by (seed, stream, epoch, run, k)).
    base = Faults(stall_ms=20)
    for seed in range(1, 2000):
        faults = Faults(stall_ms=20, seed=seed)
        stalls = [k for k in range(1, 40) if draw_plan(faults, (1, 0, 1, k), lengths, k).stall_before]
        if stalls and stalls[0] >= 3:
            break
    assert base.active and stalls
    emu, packets = capture(make_emu, faults, stalls[0] + 3, record="headers")
    sof = [i for i, p in enumerate(packets) if p.length and p.data[3] == 0x71]
    gaps = [b - a for a, b in itertools.pairwise(sof)]
    k = stalls[0]
    assert gaps[k - 1] - round(k * 800 / 3) + round((k - 1) * 800 / 3) == 20 * 8  # 20 ms of empty microframes
    assert all(g in (266, 267) for i, g in enumerate(gaps) if i != k - 1 and i + 1 not in stalls)
    assert not any(f.faulted for f in emu.history("depth")[:k + 2])
    assert emu.stats("depth")["packets_faulted"] == 0


def test_faults_are_reproducible(make_emu):
    faults = Faults(loss=0.003, duplicate=0.003, corrupt=0.003, seed=9)
    runs = []
    for _ in range(2):
        emu, packets = capture(make_emu, faults, 6, record="headers")
        runs.append(([p.data for p in packets if p.length][:M * 6], [f.faulted for f in emu.history("depth")[:6]]))
    assert runs[0] == runs[1]
    emu, packets = capture(make_emu, Faults(loss=0.003, duplicate=0.003, corrupt=0.003, seed=10), 6,
                           record="headers")
    assert [p.data for p in packets if p.length][:M * 6] != runs[0][0]


@pytest.mark.parametrize("field,value", [
    ("loss", -0.1), ("duplicate", 1.5), ("reorder", "x"), ("corrupt", float("nan")), ("truncate", True),
    ("stall_ms", -1), ("unplug_at_s", -2), ("seed", -1), ("seed", 1.5),
])
def test_faults_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Faults(**{field: value})


def test_faults_refuse_unknown_keys_and_bad_replug():
    with pytest.raises(ValueError, match="lossy"):
        Faults.from_mapping({"lossy": 0.1})
    with pytest.raises(TypeError):
        Faults(lossy=0.1)
    with pytest.raises(ValueError, match="replug_at_s"):
        Faults(replug_at_s=3)
    with pytest.raises(ValueError, match="replug_at_s"):
        Faults(unplug_at_s=3, replug_at_s=2)
    assert Faults.from_mapping({"loss": 0.5}).loss == 0.5
    with pytest.raises(AttributeError):
        Faults().loss = 1  # frozen
