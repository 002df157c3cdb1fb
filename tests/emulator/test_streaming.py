"""Isochronous streaming through iso_lib with the test's own ctypes client (isoharness.py)."""

from __future__ import annotations

import ctypes
import itertools
import time

import numpy as np
import pytest
import usb.util
from conftest import DEPTH_EP, VIDEO_EP, Tags, frames_of, open_camera, start_depth, start_ir, write_reg
from isoharness import IsoClient, LibusbTransfer, Timeval, descriptors, header, unpack

from kinect_driver.emulator import T0

DEPTH11 = dict(packets=242, payload=1748, last=1132, flag=0x70, bits=11, shape=(480, 640))
DEPTH10 = dict(packets=220, payload=1748, last=1188, flag=0x70, bits=10, shape=(480, 640))
IR = dict(packets=205, payload=1908, last=1168, flag=0x80, bits=10, shape=(488, 640))


def check_frames(emu, stream, frames, spec, first_k=0):
    """Every frame: packet count, sizes, flags, header fields, one timestamp, exact pixels."""
    history = {f.timestamp: f for f in emu.history(stream)}
    seqs = []
    for i, frame in enumerate(frames):
        m = spec["packets"]
        assert len(frame) == m
        hdrs = [header(p.data) for p in frame]
        assert all(h["magic"] == b"RB" and h["pad"] == 0 and h["byte4"] == 0x42 for h in hdrs)
        flags = [h["flag"] for h in hdrs]
        assert flags == [spec["flag"] | 1] + [spec["flag"] | 2] * (m - 2) + [spec["flag"] | 5]
        sizes = [len(p.data) - 12 for p in frame]
        assert sizes == [spec["payload"]] * (m - 1) + [spec["last"]]
        assert all(h["length"] == len(p.data) for h, p in zip(hdrs, frame))
        stamps = {h["ts"] for h in hdrs}
        assert len(stamps) == 1
        ts64 = T0[stream] + (first_k + i) * 2_000_000
        assert stamps == {ts64 & 0xFFFFFFFF}
        assert ts64 in history and history[ts64].seq == first_k + i and not history[ts64].faulted
        seqs.extend(h["seq"] for h in hdrs)
        payload = b"".join(p.data[12:] for p in frame)
        pixels = unpack(payload, spec["bits"], spec["shape"][0] * spec["shape"][1]).reshape(spec["shape"])
        assert np.array_equal(pixels, emu.sent(stream, ts64))
    # One sequence number per packet, continuing across frames.
    assert all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(seqs))


def stream_frames(emu, ep, start, count, record=True, **client):
    dev = open_camera(emu)
    with IsoClient(dev, ep, record=record, **client) as c:
        start(dev)
        m = {DEPTH_EP: 242, VIDEO_EP: 205}[ep]
        assert c.wait(lambda c: c.packet_count >= m * count + m, 20)
        packets = c.all_packets()
    return dev, packets


def test_depth_11bit(emu):
    _, packets = stream_frames(emu, DEPTH_EP, start_depth, 4)
    check_frames(emu, "depth", frames_of(packets, 4), DEPTH11)


def test_depth_10bit(emu):
    _, packets = stream_frames(emu, DEPTH_EP, lambda d: start_depth(d, fmt=2), 3)
    frames = frames_of(packets, 3)
    check_frames(emu, "depth", frames, DEPTH10)
    assert (emu.sent("depth", T0["depth"]) == 1023).any()


def test_ir(emu):
    _, packets = stream_frames(emu, VIDEO_EP, start_ir, 3)
    check_frames(emu, "ir", frames_of(packets, 3), IR)


@pytest.mark.parametrize("model", ["1473", "k4w"])
def test_other_models_stream(make_emu, model):
    emu = make_emu(model=model)
    _, packets = stream_frames(emu, DEPTH_EP, start_depth, 2)
    check_frames(emu, "depth", frames_of(packets, 2), DEPTH11)


def test_microframe_schedule_and_idle_packets(emu):
    """Frame k's SOF sits in microframe round(k * 800 / 3) of the stream; idle microframes are empty."""
    _, packets = stream_frames(emu, DEPTH_EP, start_depth, 6, record="headers")
    sof = [i for i, p in enumerate(packets) if p.length and p.data[3] == 0x71]
    assert sof[:7] == [round(k * 800 / 3) for k in range(7)]
    for k in range(6):
        run = packets[sof[k]:sof[k + 1]]
        assert [p.length > 0 for p in run] == [True] * 242 + [False] * (len(run) - 242)
        assert all(p.status == 0 for p in run)


def test_both_streams_and_timestamp_wrap(emu):
    """T0 puts the 32-bit wrap early (depth frame 150, IR frame 100); history keeps 64 bits."""
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, record="headers") as d, IsoClient(dev, VIDEO_EP, record="headers") as v:
        tags = Tags()
        start_depth(dev, tags=tags)
        start_ir(dev, tags=tags)
        assert d.wait(lambda c: c.packet_count >= 242 * 153, 30)
        assert v.wait(lambda c: c.packet_count >= 205 * 103, 30)
        depth, ir = frames_of(d.all_packets()), frames_of(v.all_packets())
    for frames, stream, wrap in ((depth, "depth", 150), (ir, "ir", 100)):
        stamps = [header(f[-1].data)["ts"] for f in frames]
        assert stamps[wrap] < stamps[wrap - 1]  # the 32-bit counter wrapped here, and only here
        assert all(b > a for i, (a, b) in enumerate(itertools.pairwise(stamps)) if i + 1 != wrap)
        hist = emu.history(stream)
        assert hist[wrap].timestamp == T0[stream] + wrap * 2_000_000 > 2**32 > hist[wrap - 1].timestamp
        assert [h.timestamp & 0xFFFFFFFF for h in hist[:len(stamps)]] == stamps
    assert T0["depth"] != T0["ir"]


def test_transfers_stay_pending_while_stream_off_unpaced(emu):
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP) as c:
        time.sleep(0.15)
        assert c.completions == 0 and c.outstanding == 16
        start_depth(dev)
        assert c.wait(lambda c: c.packet_count >= 242 * 2, 10)
        write_reg(dev, 0x06, 0, 99)
        time.sleep(0.05)
        done = c.completions
        time.sleep(0.15)
        assert c.completions == done and c.outstanding == 16
    frames = emu.history("depth")
    assert frames and frames[0].seq == 0


def test_restart_counts_frames_from_zero(emu):
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, record="headers") as c:
        start_depth(dev)
        assert c.wait(lambda c: c.packet_count >= 242 * 3, 10)
        write_reg(dev, 0x06, 0, 50)
        time.sleep(0.05)
        first = len(emu.history("depth"))
        start_depth(dev, tags=Tags())
        assert c.wait(lambda c: len(emu.history("depth")) >= first + 2, 10)
    hist = emu.history("depth")
    assert hist[first].seq == 0 and hist[first].timestamp == T0["depth"]


def test_realtime_pacing(make_emu):
    emu = make_emu(pace="realtime")
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, record=False) as c:
        start_depth(dev)
        t0, n0 = time.monotonic(), c.completions
        time.sleep(1.0)
        elapsed, n = time.monotonic() - t0, c.completions - n0
    assert 0.7 * 500 < n / elapsed < 1.3 * 500  # 16-packet transfers at 8000 microframes/s
    frames = emu.stats("depth")["frames_sent"]
    assert 20 <= frames <= 40


def test_realtime_completes_idle_transfers_while_off(make_emu):
    emu = make_emu(pace="realtime")
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP) as c:
        assert c.wait(lambda c: c.completions >= 50, 5)
        assert all(p.length == 0 for p in c.all_packets())


def test_realtime_loses_packets_without_transfers(make_emu):
    emu = make_emu(pace="realtime")
    dev = open_camera(emu)
    start_depth(dev)
    time.sleep(0.3)  # ~9 frames with no transfer queued
    lost_before = emu.stats("depth")["packets_lost_no_transfer"]
    assert lost_before >= 242 * 5
    with IsoClient(dev, DEPTH_EP) as c:
        assert c.wait(lambda c: c.packet_count >= 242 * 6, 10)
        packets = c.all_packets()
    hist = emu.history("depth")
    received = {}
    for p in packets:
        if p.length:
            received.setdefault(header(p.data)["ts"], []).append(p)
    complete = {ts for ts, ps in received.items() if len(ps) == 242}
    assert len(complete) >= 4
    for f in hist:
        ts = f.timestamp & 0xFFFFFFFF
        if ts in complete:
            assert not f.faulted
        elif f.timestamp < max(h.timestamp for h in hist if (h.timestamp & 0xFFFFFFFF) in complete):
            assert f.faulted  # its packets (all or some) had no transfer to land in
    assert hist[0].faulted and hist[0].seq == 0


def test_unpaced_slow_consumer_loses_nothing(emu):
    dev = open_camera(emu)
    with IsoClient(dev, DEPTH_EP, transfers=2, resubmit=False) as c:
        start_depth(dev)
        for _ in range(60):  # resubmit late and one at a time
            assert c.wait(lambda c: c.outstanding < 2, 5)
            time.sleep(0.002)
            for addr in c.transfers:
                if c.lib.libusb_submit_transfer(addr) == 0:
                    with c.lock:
                        c.outstanding += 1
        assert emu.stats("depth")["packets_lost_no_transfer"] == 0
    hist = emu.history("depth")
    assert len(hist) >= 2 and not any(f.faulted for f in hist[:-1])


# -- libusb semantics of the table ---------------------------------------------------------------

def make_transfer(lib, handle, ep, packets=4, length=1920, buf=None):
    addr = lib.libusb_alloc_transfer(packets)
    t = LibusbTransfer.from_address(addr)
    buf = buf or ctypes.create_string_buffer(packets * length)
    t.dev_handle, t.endpoint, t.type, t.length = handle.value, ep, 1, ctypes.sizeof(buf)
    t.buffer, t.num_iso_packets = ctypes.addressof(buf), packets
    for d in descriptors(t):
        d.length = length
    return addr, t, buf


def test_submit_errors(emu):
    dev = open_camera(emu)
    lib = dev.backend.iso_lib
    handle = dev._ctx.handle.handle
    keep = []

    def submit(**changes):
        addr, t, buf = make_transfer(lib, handle, DEPTH_EP)
        keep.append(buf)
        for name, value in changes.items():
            if name == "packet_length":
                descriptors(t)[0].length = value
            else:
                setattr(t, name, value)
        return lib.libusb_submit_transfer(addr), addr

    assert submit(type=2)[0] == -2                       # not isochronous
    assert submit(packet_length=2048)[0] == -2           # above the endpoint's 1920
    assert submit(length=100)[0] == -2                   # buffer shorter than the packets
    assert submit(dev_handle=0x1234)[0] == -2            # unknown handle
    assert submit(endpoint=0x83)[0] == -5                # no such endpoint
    code, addr = submit()
    assert code == 0
    assert lib.libusb_submit_transfer(addr) == -6        # already submitted
    assert lib.libusb_cancel_transfer(addr) == 0
    assert lib.libusb_cancel_transfer(addr) == -5        # no longer submitted once cancelled
    got = []
    lib.libusb_handle_events_timeout_completed(dev.backend.ctx, ctypes.pointer(Timeval(1, 0)), None)
    got.append(LibusbTransfer.from_address(addr).status)
    assert got == [3]                                    # CANCELLED
    usb.util.release_interface(dev, 0)
    assert submit()[0] == -5                             # interface not claimed


def test_k4w_alt0_refuses_iso(make_emu):
    emu = make_emu(model="k4w")
    dev = open_camera(emu)
    dev.set_interface_altsetting(0, 0)
    lib = dev.backend.iso_lib
    addr, _, buf = make_transfer(lib, dev._ctx.handle.handle, DEPTH_EP)
    assert lib.libusb_submit_transfer(addr) == -2        # wMaxPacketSize 0 at alt 0
    dev.set_interface_altsetting(0, 1)
    assert lib.libusb_submit_transfer(addr) == 0


def test_handle_events_returns_at_once_when_completed(emu):
    lib = emu.backend.iso_lib
    flag = ctypes.c_int(1)
    t0 = time.monotonic()
    assert lib.libusb_handle_events_timeout_completed(emu.backend.ctx, ctypes.pointer(Timeval(2, 0)),
                                                      ctypes.pointer(flag)) == 0
    assert time.monotonic() - t0 < 0.5
    flag.value = 0
    t0 = time.monotonic()
    lib.libusb_handle_events_timeout_completed(emu.backend.ctx, ctypes.pointer(Timeval(0, 200_000)),
                                               ctypes.pointer(flag))
    assert 0.15 < time.monotonic() - t0 < 2.0
    # interrupt wakes a waiting thread early
    import threading

    threading.Timer(0.1, lib.libusb_interrupt_event_handler, (emu.backend.ctx,)).start()
    t0 = time.monotonic()
    lib.libusb_handle_events_timeout_completed(emu.backend.ctx, ctypes.pointer(Timeval(5, 0)), None)
    assert time.monotonic() - t0 < 2.0


def test_packets_in_uneven_slots_and_overflow(emu):
    """Packet i sits at the sum of the configured lengths before it; a slot too small overflows."""
    dev = open_camera(emu)
    lib = dev.backend.iso_lib
    lengths = [1920, 1000, 1920, 1920, 1920, 1920, 1920, 1920]
    buf = ctypes.create_string_buffer(sum(lengths))
    addr, t, _ = make_transfer(lib, dev._ctx.handle.handle, DEPTH_EP, packets=8, buf=buf)
    for d, n in zip(descriptors(t), lengths):
        d.length = n
    start_depth(dev)
    assert lib.libusb_submit_transfer(addr) == 0
    lib.libusb_handle_events_timeout_completed(dev.backend.ctx, ctypes.pointer(Timeval(2, 0)), None)
    d = descriptors(t)
    assert t.status == 0
    assert [x.actual_length for x in d] == [1760, 1000] + [1760] * 6
    assert d[1].status == 6 and d[0].status == 0  # OVERFLOW in the short slot
    offsets = np.cumsum([0, *lengths[:-1]])
    raw = ctypes.string_at(buf, sum(lengths))
    assert [raw[o:o + 2] for o in offsets] == [b"RB"] * 8
    assert [raw[o + 5] for o in offsets] == list(range(8))
    assert t.actual_length == sum(x.actual_length for x in d)


class _BusyClient(IsoClient):
    """A client whose callback burns a fixed amount of its thread's CPU per completed transfer."""

    BURN_S = 0.002

    def _on_complete(self, tp) -> None:
        end = time.thread_time() + self.BURN_S
        while time.thread_time() < end:
            pass
        super()._on_complete(tp)


def test_libusb_cpu_counts_submit_and_event_handling_but_not_the_callbacks(make_emu):
    emu = make_emu(pace="realtime")
    dev = open_camera(emu)
    before = emu.libusb_cpu_seconds()
    with _BusyClient(dev, DEPTH_EP, record=False) as c:
        start_depth(dev)
        assert c.wait(lambda c: c.completions >= 200, 20)
        burned = c.completions * _BusyClient.BURN_S
    spent = emu.libusb_cpu_seconds() - before
    assert spent > 0.0  # 200+ submits and their event handling cost something
    assert spent < 0.5 * burned, (spent, burned)  # the callbacks' 0.4 s and more are the client's, not libusb's
