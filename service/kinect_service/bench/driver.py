"""Driver: unpacking, frame assembly, the whole stack, CPU at 30 fps, real-time drops, unplug.

``kinectd bench driver [--quick]`` prints one JSON line per figure.

unpack: numpy unpack11/unpack10 against a plain C loop compiled and timed in the same run.
assembler: packets per second through parse_packets + FrameAssembler on in-memory transfers.
stack: frames per second through pyusb + the async iso engine + assembler + unpack, emulator unpaced.
cpu: the driver's own CPU at 30 fps depth + IR, emulator paced in real time; the emulator's own thread
     CPU (Emulator.cpu_seconds) is subtracted from the process's.
realtime: frames dropped and packets lost over runs of depth + IR paced in real time.
unplug: how long after an unplug the reader gets DeviceGoneError.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import kinect_driver as kd
from kinect_driver.assembler import FrameAssembler
from kinect_driver.emulator import Emulator
from kinect_driver.packets import PacketStats, parse_packets
from kinect_driver.protocol import DEPTH_11BIT
from kinect_driver.unpack import unpack10, unpack11

from . import emit

C_LOOP = Path(__file__).resolve().parent / "unpack11_loop.c"


def median_ms(fn, data, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(data)
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def bench_unpack(repeat: int) -> None:
    rng = np.random.default_rng(0)
    depth = rng.integers(0, 256, 422_400, dtype=np.uint8).tobytes()
    ir = rng.integers(0, 256, 390_400, dtype=np.uint8).tobytes()
    numpy_ms = median_ms(unpack11, depth, repeat)
    emit("unpack", "unpack11_ms_per_frame", numpy_ms, unit="ms", repeat=repeat)
    emit("unpack", "unpack10_ir_ms_per_frame", median_ms(unpack10, ir, repeat), unit="ms", repeat=repeat)
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        emit("unpack", "c_loop_ms_per_frame", float("nan"), note="no C compiler: comparison skipped")
        return
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "unpack11_loop"
        subprocess.run([compiler, "-O2", str(C_LOOP), "-o", str(exe)], check=True)
        out = subprocess.run([str(exe)], input=depth, capture_output=True, check=True).stdout.decode().split()
    c_ms, c_check = float(out[0]), int(out[1])
    check = 0
    for v in unpack11(depth).ravel()[:1000].tolist():
        check = (check * 31 + v) & 0xFFFFFFFFFFFFFFFF
    emit("unpack", "c_loop_ms_per_frame", c_ms, unit="ms", compiler=Path(compiler).name, flags="-O2")
    emit("unpack", "numpy_over_c", numpy_ms / c_ms, unit="ratio", limit=6.0, c_checksum=c_check)


def _transfers(frames: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """In-memory iso transfers of an 11-bit depth stream: 16 packets of 1920-byte slots each."""
    mode = DEPTH_11BIT
    rng = np.random.default_rng(1)
    packed = rng.integers(0, 256, mode.frame_bytes, dtype=np.uint8)
    rows = []
    seq = 0
    for k in range(frames):
        for i in range(mode.packets_per_frame):
            payload = packed[i * mode.payload_size : (i + 1) * mode.payload_size]
            kind = 1 if i == 0 else 5 if i == mode.packets_per_frame - 1 else 2
            slot = np.zeros(1920, dtype=np.uint8)
            size = 12 + payload.size
            slot[:12] = [0x52, 0x42, 0, 0x70 | kind, 0x42, seq & 0xFF, size >> 8, size & 0xFF,
                         *((1000 + k * 2_000_000) & 0xFFFFFFFF).to_bytes(4, "little")]
            slot[12:size] = payload
            rows.append((slot, size))
            seq += 1
        rows.extend([(np.zeros(1920, dtype=np.uint8), 0)] * 25)  # idle microframes
    out = []
    for start in range(0, len(rows) - 15, 16):
        chunk = rows[start : start + 16]
        out.append((np.stack([c[0] for c in chunk]), np.array([c[1] for c in chunk], dtype=np.uint32),
                    np.zeros(16, dtype=np.int32)))
    return out


def bench_assembler(frames: int) -> None:
    transfers = _transfers(frames)
    for path in ("feed_transfer", "parse_packets+feed"):
        asm, stats = FrameAssembler(DEPTH_11BIT), PacketStats()
        t = time.perf_counter()
        done = 0
        for slots, lengths, statuses in transfers:
            if path == "feed_transfer":  # what the driver runs: with the fast path for clean transfers
                done += len(asm.feed_transfer(slots, lengths, statuses, stats))
            else:
                done += len(asm.feed(parse_packets(slots, lengths, statuses, 0x70, stats), slots))
        elapsed = time.perf_counter() - t
        emit("assembler", "packets_per_s", stats.packets / elapsed, unit="packets/s", path=path, frames=done,
             needed=7260 + 6150)
        emit("assembler", "us_per_transfer", elapsed / len(transfers) * 1e6, unit="us", path=path,
             packets_per_transfer=16)


def _read_n(stream: kd.FrameStream, n: int, out: list) -> None:
    for _ in range(n):
        out.append(stream.read(timeout=5.0).seq)


def bench_stack(frames: int) -> None:
    with Emulator(scene="pattern", seed=1, pace="unpaced") as emu, kd.open(backend=emu) as dev:
        with dev.start_depth("11bit") as depth:
            depth.read(timeout=5.0)
            t = time.perf_counter()
            for _ in range(frames):
                depth.read(timeout=5.0)
            elapsed = time.perf_counter() - t
            stats = depth.stats
        emit("stack", "depth_frames_per_s_unpaced", frames / elapsed, unit="fps", frames=frames,
             dropped=stats.frames_dropped, overwritten=stats.frames_overwritten)
        with dev.start_depth("11bit") as depth, dev.start_ir() as ir:
            seqs: list[int] = []
            t = time.perf_counter()
            reader = threading.Thread(target=_read_n, args=(ir, frames, seqs))
            reader.start()
            for _ in range(frames):
                depth.read(timeout=5.0)
            reader.join()
            elapsed = time.perf_counter() - t
        emit("stack", "depth_plus_ir_frames_per_s_unpaced", 2 * frames / elapsed, unit="fps", frames=2 * frames)


def bench_cpu(seconds: float, transfers: int | None = None, packets: int | None = None) -> None:
    with Emulator(scene="pattern", seed=1, pace="realtime") as emu, kd.open(backend=emu) as dev:
        options = {"transfers": transfers, "packets_per_transfer": packets}
        with dev.start_depth("11bit", **options) as depth, dev.start_ir(**options) as ir:
            counts = {"depth": 0, "ir": 0}

            def read(stream: kd.FrameStream) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    stream.read(timeout=2.0)
                    counts[stream.stream] += 1

            for s in (depth, ir):  # warm up
                s.read(timeout=5.0)
            own0 = depth.stats.cpu_seconds + ir.stats.cpu_seconds
            cpu0, emu0, wall0 = time.process_time(), emu.cpu_seconds(), time.monotonic()
            threads = [threading.Thread(target=read, args=(s,)) for s in (depth, ir)]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            wall = time.monotonic() - wall0
            process_cpu, emulator_cpu = time.process_time() - cpu0, emu.cpu_seconds() - emu0
            dstats, istats = depth.stats, ir.stats
            own = dstats.cpu_seconds + istats.cpu_seconds - own0
    emit("cpu", "driver_cpu_percent_of_one_core", own / wall * 100, unit="%", seconds=round(wall, 2),
         how="thread CPU inside the driver's transfer callbacks and read()",
         depth_fps=round(counts["depth"] / wall, 2), ir_fps=round(counts["ir"] / wall, 2),
         process_minus_emulator_thread_percent=round((process_cpu - emulator_cpu) / wall * 100, 1),
         emulator_cpu_percent=round(emulator_cpu / wall * 100, 1),
         depth_dropped=dstats.frames_dropped, ir_dropped=istats.frames_dropped,
         packets_lost=dstats.packets_lost + istats.packets_lost, work="assemble + unpack 11-bit depth and 10-bit IR",
         in_flight=f"{depth._iso.transfers} x {depth._iso.packets}")


def bench_realtime(runs: int, seconds: float, transfers: int | None = None, packets: int | None = None) -> None:
    dropped = lost = frames = 0
    for run in range(runs):
        with Emulator(scene="pattern", seed=run, pace="realtime") as emu, kd.open(backend=emu) as dev:
            options = {"transfers": transfers, "packets_per_transfer": packets}
            with dev.start_depth(**options) as depth, dev.start_ir(**options) as ir:
                in_flight = f"{depth._iso.transfers} x {depth._iso.packets}"

                def read(stream: kd.FrameStream, end: float) -> None:
                    while time.monotonic() < end:
                        stream.read(timeout=2.0)

                end = time.monotonic() + seconds
                threads = [threading.Thread(target=read, args=(s, end)) for s in (depth, ir)]
                for th in threads:
                    th.start()
                for th in threads:
                    th.join()
                for s in (depth, ir):
                    st = s.stats
                    dropped += st.frames_dropped + st.frames_overwritten
                    lost += st.packets_lost
                    frames += st.frames_delivered
    emit("realtime", "frames_dropped", dropped, unit="frames", runs=runs, seconds_each=seconds, frames=frames,
         packets_lost=lost, streams="depth 11-bit + IR at 30 fps", in_flight=in_flight)


def bench_unplug(trials: int) -> None:
    latencies = []
    for trial in range(trials):
        with Emulator(scene="pattern", seed=trial, pace="realtime") as emu, kd.open(backend=emu) as dev:
            with dev.start_depth() as depth:
                depth.read(timeout=5.0)
                emu.unplug()
                t = time.monotonic()
                try:
                    while True:
                        depth.read(timeout=3.0)
                except kd.DeviceGoneError:
                    latencies.append(time.monotonic() - t)
    emit("unplug", "device_gone_after_s_max", max(latencies), unit="s", median=round(statistics.median(latencies), 4),
         trials=trials, limit=1.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke check)")


def run(args: argparse.Namespace) -> int:
    q = args.quick
    bench_unpack(50 if q else 300)
    bench_assembler(20 if q else 120)
    bench_stack(60 if q else 300)
    bench_cpu(3.0 if q else 10.0)
    bench_realtime(1 if q else 3, 3.0 if q else 10.0)
    bench_unplug(2 if q else 5)
    return 0
