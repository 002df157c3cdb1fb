"""End to end through pyusb's real core, the async iso engine and the emulator: frames as sent, or not at all."""

from __future__ import annotations

import itertools
import threading
import time
import zlib

import numpy as np
import pytest

import kinect_driver as kd
from kinect_driver.emulator import Emulator, Faults

FAULTS = dict(loss=0.001, duplicate=0.001, reorder=0.001, corrupt=0.001, truncate=0.001)


class Recorder(threading.Thread):
    """Reads a stream as fast as it can, keeping only (seq, timestamp, crc) so it never falls behind."""

    def __init__(self, stream: kd.FrameStream, count: int, keep: int = 0) -> None:
        super().__init__(daemon=True)
        self.stream, self.count, self.keep = stream, count, keep
        self.frames: list[tuple[int, int, int, bool]] = []
        self.kept: list[kd.Frame] = []
        self.error: BaseException | None = None
        self.stats: kd.StreamStats | None = None

    def run(self) -> None:
        try:
            while len(self.frames) < self.count:
                f = self.stream.read(timeout=10.0)
                self.frames.append((f.seq, f.timestamp, zlib.crc32(f.data.tobytes()), f.complete))
                if len(self.kept) < self.keep:
                    self.kept.append(f)
            self.stats = self.stream.stats  # when the last frame was read, before the queue overflows
        except BaseException as err:
            self.error = err


def record(dev: kd.KinectDevice, depth: int, ir: int, **kw) -> tuple[Recorder, Recorder, kd.StreamStats, kd.StreamStats]:
    with dev.start_depth(**kw) as d, dev.start_ir(**kw) as i:
        readers = [Recorder(d, depth), Recorder(i, ir)]
        for r in readers:
            r.start()
        for r in readers:
            r.join(120)
            assert r.error is None, r.error
        return readers[0], readers[1], readers[0].stats, readers[1].stats


def assert_equal_to_sent(emu: Emulator, stream: str, frames) -> None:
    for seq, ts, crc, complete in frames:
        assert complete
        assert zlib.crc32(emu.sent(stream, ts).tobytes()) == crc, f"{stream} frame seq {seq} differs from what was sent"


@pytest.mark.parametrize("pace", ["unpaced", "realtime"])
def test_without_faults_nothing_is_dropped_and_seq_has_no_gaps(pace):
    n = 300 if pace == "unpaced" else 75
    with Emulator(scene="pattern", seed=2, pace=pace) as emu, kd.open(backend=emu) as dev:
        depth, ir, dstats, istats = record(dev, n, n)
    for rec, stats in ((depth, dstats), (ir, istats)):
        seqs = [f[0] for f in rec.frames]
        gaps = [(a, b) for a, b in itertools.pairwise(seqs) if b != a + 1]
        assert not gaps, f"{stats.stream}: seq gaps {gaps}; emulator {emu.stats(stats.stream)}; {stats}"
        assert seqs[0] == 0
        assert stats.frames_dropped == 0 and stats.frames_overwritten == 0 and stats.packets_lost == 0
        assert stats.invalid_magic == 0
    assert_equal_to_sent(emu, "depth", depth.frames[:40])
    assert_equal_to_sent(emu, "ir", ir.frames[:40])


@pytest.mark.slow
def test_with_seeded_faults_no_delivered_frame_differs_and_every_clean_frame_arrives():
    faults = Faults(**FAULTS, seed=7)
    with Emulator(scene="pattern", seed=3, pace="unpaced", faults=faults) as emu, kd.open(backend=emu) as dev:
        depth, ir, dstats, istats = record(dev, 1000, 500, queue_size=64)
        for stream, rec in (("depth", depth), ("ir", ir)):
            assert_equal_to_sent(emu, stream, rec.frames)
            delivered = {ts for _, ts, _, _ in rec.frames}
            last = max(delivered)
            history = [h for h in emu.history(stream) if h.timestamp <= last]
            clean = {h.timestamp for h in history if not h.faulted}
            faulted = [h for h in history if h.faulted]
            assert faulted, "the faults should have touched some frames"
            assert clean <= delivered, f"{stream}: {len(clean - delivered)} clean frames were not delivered"
            # seq counts the frames the device started: it is the emulator's frame index
            index = {h.timestamp: h.seq for h in emu.history(stream)}
            assert [seq for seq, *_ in rec.frames] == [index[ts] for _, ts, _, _ in rec.frames]
    assert dstats.packets_lost > 0 and dstats.assembler["duplicates"] > 0


def test_marked_frames_carry_the_no_reading_value_where_packets_are_missing():
    faults = Faults(loss=0.004, seed=5)
    with Emulator(scene="pattern", seed=4, pace="unpaced", faults=faults) as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("11bit", incomplete="mark", queue_size=64) as depth:
            frames = [depth.read(timeout=5.0) for _ in range(60)]
        marked = [f for f in frames if not f.complete]
        assert marked, "loss=0.004 over 60 frames should mark some"
        for f in marked:
            sent = emu.sent("depth", f.timestamp)
            differs = f.data != sent
            assert np.all(f.data[differs] == 2047)
            holes = int(np.count_nonzero((f.data == 2047) & (sent != 2047)))
            assert 0 < holes <= f.lost_packets * 1748 * 8 // 11 + 2 * f.lost_packets
        for f in frames:
            if f.complete:
                assert np.array_equal(f.data, emu.sent("depth", f.timestamp))


def test_millimetre_mode_applies_the_devices_own_table():
    with Emulator(scene="pattern", seed=1, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        table = dev.depth_calibration.raw_to_mm_table
        with dev.start_depth("mm") as depth:
            f = depth.read(timeout=5.0)
        raw = emu.sent("depth", f.timestamp)
        assert f.mode == "mm" and np.array_equal(f.data, table[raw])
        valid = f.data > 0
        assert valid.mean() > 0.5 and 400 < np.median(f.data[valid]) < 8000


def test_ten_bit_depth_streams_too():
    with Emulator(scene="pattern", seed=1, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("10bit") as depth:
            f = depth.read(timeout=5.0)
        assert f.data.max() <= 1023
        assert np.array_equal(f.data, emu.sent("depth", f.timestamp))


def test_a_slow_reader_gets_the_latest_frames():
    with Emulator(scene="pattern", seed=1, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth(queue_size=2) as depth:
            first = depth.read(timeout=5.0)
            time.sleep(0.5)
            later = depth.read(timeout=5.0)
            assert later.seq > first.seq + 2
            assert depth.stats.frames_overwritten > 0


def test_iteration_ends_when_the_stream_is_stopped():
    with Emulator(scene="pattern", seed=1, pace="realtime") as emu, kd.open(backend=emu) as dev:
        depth = dev.start_depth()
        threading.Timer(0.5, depth.stop).start()
        seen = sum(1 for _ in depth)
        assert 5 <= seen <= 40
        with pytest.raises(kd.StreamClosedError):
            depth.read(timeout=0.1)
        depth.stop()  # twice is fine
        with dev.start_depth() as again:  # the endpoint is free again
            again.read(timeout=5.0)


def test_read_times_out_when_no_frame_comes():
    with Emulator(scene="pattern", seed=1, pace="realtime") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth() as depth:
            depth.read(timeout=5.0)
            dev.camera.write_register(0x06, 0)  # the camera stops sending behind the stream's back
            time.sleep(0.2)
            while True:
                try:
                    depth.read(timeout=0.3)
                except kd.KinectTimeoutError as err:
                    assert isinstance(err, TimeoutError)
                    break


def test_one_stream_of_each_kind_at_a_time():
    with Emulator(scene="pattern", pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth(), pytest.raises(kd.KinectError, match="already running"):
            dev.start_depth("mm")
        with pytest.raises(ValueError, match="11bit, mm, 10bit"):
            dev.start_depth("12bit")
        with pytest.raises(ValueError, match="incomplete"):
            dev.start_ir(incomplete="keep")


def _idle_packets(faults: Faults, frames: int) -> tuple[int, list[int], kd.StreamStats]:
    with Emulator(scene="pattern", seed=6, pace="unpaced", faults=faults) as emu, kd.open(backend=emu) as dev:
        with dev.start_depth(queue_size=frames) as depth:
            seqs = [depth.read(timeout=2.0).seq for _ in range(frames)]
            stats = depth.stats
        assert not any(h.faulted for h in emu.history("depth")[:frames])
    return stats.packets["idle"], seqs, stats


def test_a_stalling_camera_sends_nothing_for_a_while_and_loses_no_frame():
    # unpaced, a stall is its microframes of zero-length packets (realtime: the same, on the wall clock)
    idle, seqs, stats = _idle_packets(Faults(stall_ms=150, seed=3), 450)
    baseline, _, _ = _idle_packets(Faults(), 450)
    assert seqs == list(range(450))
    assert stats.frames_dropped == 0 and stats.packets_lost == 0
    assert idle - baseline >= 1200  # at least one 150 ms stall: 1200 microframes
