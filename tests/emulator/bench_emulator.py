"""Emulator cost benchmark: prints JSON lines of figures.

    .venv/bin/python tests/emulator/bench_emulator.py [--seconds 5]

realtime: depth 11-bit + IR at 30 fps for N seconds, the wire thread's CPU time (rendering, packing,
pacing, copying) as a share of one core. unpaced: frames per second per stream when the consumer
resubmits at once (bounded by this Python test client as much as by the emulator).
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from pathlib import Path

import usb.core
import usb.util

sys.path.insert(0, str(Path(__file__).parent))
from isoharness import IsoClient

from kinect_driver.emulator import Emulator


def command(dev, opcode: int, words: list[int], tag: int) -> bytes:
    dev.ctrl_transfer(0x40, 0, 0, 0, b"GM" + struct.pack("<HHH", len(words), opcode, tag)
                      + struct.pack(f"<{len(words)}H", *words))
    for _ in range(1000):
        reply = bytes(dev.ctrl_transfer(0xC0, 0, 0, 0, 512))
        if reply and len(reply) != 512:
            return reply
    raise RuntimeError("no reply")


def start_streams(dev) -> None:
    sequence = [(0x105, 0), (0x06, 0), (0x12, 3), (0x13, 1), (0x14, 30), (0x06, 2), (0x17, 0),
                (0x19, 0), (0x1A, 1), (0x1B, 30), (0x105, 0), (0x05, 3), (0x48, 0)]
    for tag, (reg, value) in enumerate(sequence):
        command(dev, 0x03, [reg, value], tag)


def run(pace: str, seconds: float) -> dict:
    with Emulator(pace=pace) as emu:
        dev = usb.core.find(idProduct=0x02AE, backend=emu.backend)
        dev.detach_kernel_driver(0)
        usb.util.claim_interface(dev, 0)
        depth = IsoClient(dev, 0x82, record=False)
        ir = IsoClient(dev, 0x81, record=False)
        start_streams(dev)
        time.sleep(0.5)  # warm-up: caches, first frames
        cpu0, wall0 = emu.cpu_seconds(), time.monotonic()
        frames0 = {s: emu.stats(s)["frames_sent"] for s in ("depth", "ir")}
        time.sleep(seconds)
        cpu, wall = emu.cpu_seconds() - cpu0, time.monotonic() - wall0
        frames = {s: emu.stats(s)["frames_sent"] - frames0[s] for s in ("depth", "ir")}
        lost = {s: emu.stats(s)["packets_lost_no_transfer"] for s in ("depth", "ir")}
        depth.stop()
        ir.stop()
        usb.util.dispose_resources(dev)
    return {"bench": "emulator", "pace": pace, "seconds": round(wall, 2),
            "wire_cpu_share_of_one_core": round(cpu / wall, 3),
            "fps": {s: round(n / wall, 1) for s, n in frames.items()},
            "wire_cpu_ms_per_frame": round(1000 * cpu / max(sum(frames.values()), 1), 2),
            "packets_lost_no_transfer": lost}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    for pace in ("realtime", "unpaced"):
        print(json.dumps(run(pace, args.seconds)), flush=True)


if __name__ == "__main__":
    main()
