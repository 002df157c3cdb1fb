"""Depth codecs on real and emulated frames, with the ROS, PNG, zstd, JPEG-LS and JPEG-XL anchors.

``kinectd bench codecs [--data DIR] [--plot FILE] [--quick] [--format json|markdown]``

Frames: every depth frame under ``--data`` (default ``../shared/data/real`` beside the checkout), as
uint16 mm, as 11-bit disparity (mm → the nearest raw value of the Kinect's default calibration, the
inverse of ``raw_to_mm_table`` over its monotonic part) and as float metres; plus emulator frames
(``frame_for``, 11-bit, and their mm). Every codec and anchor runs on the same frames in the same
process, interleaved frame by frame, one thread; per frame the median of ``--repeat`` encodes and
decodes. One JSON line per (frame set, codec) row: bytes per frame (mean), ratio to the
uncompressed array, bits per pixel, encode and decode ms (median over frames), mean and max absolute
(mm) and relative error over valid pixels, NaN flips (pixels whose validity changed), and whether a
lossless row round-tripped bit-exact. Then the acceptance figures of kdz against OpenCV PNG16 level 3
over the real mm and disparity frames together.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zstandard

import depth_codecs as dc
from depth_codecs.io import real_frames
from kinect_driver.depth import DEFAULT_CALIBRATION, raw_to_mm

from . import emit

DEFAULT_DATA = Path(__file__).resolve().parents[4] / "shared" / "data" / "real"
BYTES_LIMIT, SPEED_LIMIT = 0.8, 3.0  # issue 4's acceptance for the fast codec against PNG16 level 3

# ROS compressedDepth 32FC1 defaults (compressed_depth_publisher.cpp): depth_quantization, depth_max
ROS_Z0, ROS_DEPTH_MAX = 100.0, 10.0


# --- frames -----------------------------------------------------------------------------------------
def mm_to_disparity(mm: np.ndarray) -> np.ndarray:
    """uint16 mm → the nearest 11-bit raw value under DEFAULT_CALIBRATION (2047 where none or out of range)."""
    table = DEFAULT_CALIBRATION.raw_to_mm_table.astype(np.int64)
    raw = np.flatnonzero(table)
    drops = np.flatnonzero(np.diff(table[raw]) < 0)
    if drops.size:  # keep the monotonic part only
        raw = raw[: drops[0] + 1]
    t = table[raw]
    v = mm.astype(np.int64)
    i = np.clip(np.searchsorted(t, v), 1, len(t) - 1)
    nearer_left = (v - t[i - 1]) <= (t[i] - v)
    out = raw[np.where(nearer_left, i - 1, i)].astype(np.uint16)
    out[(v == 0) | (v < t[0]) | (v > t[-1])] = 2047
    return out


def mm_to_metres(mm: np.ndarray) -> np.ndarray:
    m = mm.astype(np.float32) / np.float32(1000.0)
    m[mm == 0] = np.nan
    return m


@dataclass
class FrameSet:
    name: str
    units: str
    frames: list[np.ndarray]
    real: bool


def load_sets(data: Path, quick: bool, emulator_frames: int) -> list[FrameSet]:
    mm = [f.mm if f.mm is not None else raw_to_mm(f.disparity) for f in real_frames(data)] if data.is_dir() else []
    if quick:
        mm = mm[::6]
    sets = []
    if mm:
        sets += [FrameSet("real mm", "mm", mm, True),
                 FrameSet("real disparity", "disparity", [mm_to_disparity(m) for m in mm], True),
                 FrameSet("real m", "m", [mm_to_metres(m) for m in mm], True)]
    try:
        from kinect_driver.emulator import frame_for
    except ImportError:  # pragma: no cover - the emulator ships with the driver
        frame_for = None
    if frame_for is not None and emulator_frames:
        disp = [frame_for("pattern", 1, "depth", "11bit", 3 * k) for k in range(emulator_frames)]
        emm = [raw_to_mm(d) for d in disp]
        sets += [FrameSet("emulator disparity", "disparity", disp, False),
                 FrameSet("emulator mm", "mm", emm, False),
                 FrameSet("emulator m", "m", [mm_to_metres(m) for m in emm], False)]
    return sets


# --- codecs and anchors -----------------------------------------------------------------------------
@dataclass
class Entry:
    """One row: how to encode (array → bytes) and decode (bytes → array) a frame set's frames."""

    name: str
    kind: str  # "codec" | "anchor"
    units: frozenset[str]
    encode: Callable[[np.ndarray, str], bytes]
    decode: Callable[[bytes], np.ndarray]
    lossless: bool
    note: str = ""


def _ours(codec: str, label: str | None = None, **params: object) -> Entry:
    info = dc.codec_info(codec)
    # the remap codecs also take mm, but decode to metres: they run on the metre sets
    units = frozenset({"m"}) if info["decodes_to"] == "m" else frozenset(info["units"])
    return Entry(label or codec, "codec", units,
                 lambda a, u: dc.encode(a, codec, units=u, **params), lambda b: dc.decode(b).array,
                 info["lossless"], note=", ".join(f"{k}={v}" for k, v in params.items()))


def _png(level: int) -> Entry:
    return Entry(f"OpenCV PNG16 L{level}", "anchor", frozenset({"mm", "disparity"}),
                 lambda a, u: cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, level])[1].tobytes(),
                 lambda b: cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED), True,
                 note="the array as given (disparity holes 2047)" + (", ROS 2 compressedDepth default" * (level == 3)))


def _zstd(level: int) -> Entry:
    c, d = zstandard.ZstdCompressor(level=level), zstandard.ZstdDecompressor()
    return Entry(f"zstd {level} raw bytes", "anchor", frozenset({"mm", "disparity"}),
                 lambda a, u: c.compress(a.tobytes()),
                 lambda b: np.frombuffer(d.decompress(b), np.uint16), True)


def _ros_32fc1() -> Entry:
    a = np.float32(ROS_Z0 * (ROS_Z0 + 1.0))
    b = np.float32(1.0 - a / np.float32(ROS_DEPTH_MAX))

    def enc(m: np.ndarray, units: str) -> bytes:
        with np.errstate(divide="ignore", invalid="ignore"):
            q = a / m + b  # float32 as in codec.cpp; the float → ushort cast truncates
            ok = np.isfinite(m) & (m < ROS_DEPTH_MAX)
            q = np.where(ok, np.clip(np.trunc(q), 0, 65535), 0).astype(np.uint16)
        return bytes(12) + cv2.imencode(".png", q, [cv2.IMWRITE_PNG_COMPRESSION, 3])[1].tobytes()

    def dec(data: bytes) -> np.ndarray:
        q = cv2.imdecode(np.frombuffer(data, np.uint8, offset=12), cv2.IMREAD_UNCHANGED)
        with np.errstate(divide="ignore"):
            out = a / (q.astype(np.float32) - b)
        out[q == 0] = np.nan
        return out

    return Entry("ROS 32FC1 inverse depth + PNG L3", "anchor", frozenset({"m"}), enc, dec, False,
                 note=f"depth_quantization {ROS_Z0:g}, depth_max {ROS_DEPTH_MAX:g}")


def entries() -> list[Entry]:
    out = [_ours("kdz"), _ours("rvl"), _ours("png16"), _ours("raw"),
           _ours("png8"), _ours("png8", "png8 robust", range="robust"), _ours("jpeg8"),
           _ours("jpeg8", "jpeg8 q95", quality=95),
           _png(1), _png(3), _zstd(1), _zstd(3), _ros_32fc1()]
    try:
        import rvl as rvl_c  # test-only dependency: the C RVL of PyPI's `rvl`

        out.append(Entry("RVL in C (PyPI rvl)", "anchor", frozenset({"mm", "disparity"}),
                         lambda a, u: rvl_c.compress(a.tobytes()),
                         lambda b: np.frombuffer(rvl_c.decompress(b), np.uint16), True))
    except ImportError:
        pass
    try:
        import imagecodecs
    except ImportError:
        imagecodecs = None
    if imagecodecs is not None and imagecodecs.JPEGLS.available:
        out.append(Entry("JPEG-LS lossless (CharLS)", "anchor", frozenset({"mm", "disparity"}),
                         lambda a, u: imagecodecs.jpegls_encode(a), imagecodecs.jpegls_decode, True))
    if imagecodecs is not None and imagecodecs.JPEGXL.available:
        for effort in (1, 3):
            out.append(Entry(f"JPEG-XL lossless e{effort}", "anchor", frozenset({"mm", "disparity"}),
                             lambda a, u, e=effort: imagecodecs.jpegxl_encode(a, lossless=True, effort=e, numthreads=1),
                             lambda b: imagecodecs.jpegxl_decode(b, numthreads=1), True))
    return out


# --- measuring --------------------------------------------------------------------------------------
@dataclass
class Row:
    set: FrameSet
    entry: Entry
    sizes: list[int] = field(default_factory=list)
    enc_ms: list[float] = field(default_factory=list)
    dec_ms: list[float] = field(default_factory=list)
    abs_err: list[np.ndarray] = field(default_factory=list)
    rel_err: list[np.ndarray] = field(default_factory=list)
    nan_flips: int = 0
    exact: bool = True


def _median_ms(fn: Callable[[], object], repeat: int) -> tuple[object, float]:
    out = fn()  # warm-up, and the result
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times) * 1e3


def _errors(row: Row, original: np.ndarray, decoded: np.ndarray) -> None:
    units = row.set.units
    if units == "m":
        truth_ok, got_ok = np.isfinite(original), np.isfinite(decoded)
        truth, got = original.astype(np.float64) * 1e3, decoded.astype(np.float64) * 1e3
    else:
        hole = 2047 if units == "disparity" else 0
        truth_ok, got_ok = original != hole, decoded != hole
        truth, got = original.astype(np.float64), decoded.astype(np.float64)
    row.nan_flips += int(np.count_nonzero(truth_ok != got_ok))
    both = truth_ok & got_ok
    err = np.abs(got[both] - truth[both])
    row.abs_err.append(err)
    row.rel_err.append(err / truth[both])
    if row.entry.lossless and not np.array_equal(decoded.reshape(original.shape), original, equal_nan=True):
        row.exact = False


class Progress:
    """A one-line progress bar on stderr, redrawn with a carriage return."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self.start = self.drawn = time.monotonic()

    def step(self, label: str) -> None:
        self.done += 1
        now = time.monotonic()
        if not self.enabled or (now - self.drawn < 0.25 and self.done < self.total):
            return
        self.drawn = now
        filled = int(30 * self.done / self.total)
        print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} {time.monotonic() - self.start:5.0f} s "
              f"{label[:40]:<40}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr, flush=True)


def measure(sets: list[FrameSet], table: list[Entry], repeat: int, progress: bool) -> list[Row]:
    rows = [Row(s, e) for s in sets for e in table if s.units in e.units]
    bar = Progress(sum(len(r.set.frames) for r in rows), progress)
    for s in sets:
        mine = [r for r in rows if r.set is s]
        for frame in s.frames:
            for row in mine:  # interleaved, so machine noise hits every codec of a frame alike
                e = row.entry
                blob, t_enc = _median_ms(lambda e=e, f=frame, u=s.units: e.encode(f, u), repeat)
                decoded, t_dec = _median_ms(lambda e=e, b=blob: e.decode(b), repeat)
                row.sizes.append(len(blob))
                row.enc_ms.append(t_enc)
                row.dec_ms.append(t_dec)
                _errors(row, frame, np.asarray(decoded).reshape(frame.shape))
                bar.step(f"{s.name}: {e.name}")
    bar.close()
    return rows


def summary(row: Row) -> dict[str, object]:
    frame = row.set.frames[0]
    raw_bytes = frame.size * frame.itemsize
    mean_bytes = statistics.fmean(row.sizes)
    abs_err = np.concatenate(row.abs_err) if row.abs_err else np.zeros(0)
    rel_err = np.concatenate(row.rel_err) if row.rel_err else np.zeros(0)
    err_unit = "raw disparity steps" if row.set.units == "disparity" else "mm"
    return {
        "set": row.set.name, "codec": row.entry.name, "kind": row.entry.kind, "frames": len(row.sizes),
        "ratio": round(raw_bytes / mean_bytes, 2), "bpp": round(8 * mean_bytes / frame.size, 3),
        "encode_ms": round(statistics.median(row.enc_ms), 2), "decode_ms": round(statistics.median(row.dec_ms), 2),
        "mean_abs_err": round(float(abs_err.mean()) if abs_err.size else 0.0, 3),
        "max_abs_err": round(float(abs_err.max()) if abs_err.size else 0.0, 3), "err_unit": err_unit,
        "mean_rel_err_pct": round(100 * float(rel_err.mean()) if rel_err.size else 0.0, 4),
        "max_rel_err_pct": round(100 * float(rel_err.max()) if rel_err.size else 0.0, 3),
        "nan_flips": row.nan_flips, "lossless": row.entry.lossless,
        "exact": row.exact if row.entry.lossless else None, "note": row.entry.note,
        "mean_bytes": mean_bytes,
    }


def acceptance(rows: list[Row]) -> list[dict[str, object]]:
    """kdz against PNG16 L3 (and the other lossless anchors) over the real mm + disparity frames."""
    real = [r for r in rows if r.set.real and r.set.units in ("mm", "disparity")]
    by = {}
    for r in real:
        by.setdefault(r.entry.name, []).append(r)
    if "kdz" not in by or "OpenCV PNG16 L3" not in by:
        return []

    def totals(name: str) -> tuple[float, float]:
        return (sum(sum(r.sizes) for r in by[name]),
                sum(sum(r.enc_ms) + sum(r.dec_ms) for r in by[name]))

    kb, kt = totals("kdz")
    out = []
    for name in by:
        if name == "kdz" or not by[name][0].entry.lossless:
            continue
        b, t = totals(name)
        out.append({"against": name, "kdz_bytes_ratio": round(kb / b, 3), "kdz_speedup": round(t / kt, 2),
                    "frames": sum(len(r.sizes) for r in by[name])})
    return out


# --- output -----------------------------------------------------------------------------------------
def markdown(summaries: list[dict[str, object]], accept: list[dict[str, object]]) -> str:
    lines = []
    for name in dict.fromkeys(s["set"] for s in summaries):
        rows = [s for s in summaries if s["set"] == name]
        lines += [f"\n**{name}** ({rows[0]['frames']} frames)\n",
                  "| codec | bytes/frame | ratio | bpp | enc ms | dec ms | mean / max abs err | mean / max rel err | NaN flips |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for s in sorted(rows, key=lambda s: (s["kind"] != "codec", s["mean_bytes"])):
            label = f"`{s['codec']}`" if s["kind"] == "codec" else s["codec"]
            if s["lossless"]:
                err = "0 (bit-exact)" if s["exact"] else "**NOT EXACT**"
                rel = "0"
            else:
                unit = "mm" if s["err_unit"] == "mm" else ""
                err = f"{s['mean_abs_err']:.2f} / {s['max_abs_err']:.1f} {unit}".strip()
                rel = f"{s['mean_rel_err_pct']:.2f} % / {s['max_rel_err_pct']:.1f} %"
            lines.append(f"| {label} | {s['mean_bytes']:,.0f} | {s['ratio']} | {s['bpp']} | {s['encode_ms']} | "
                         f"{s['decode_ms']} | {err} | {rel} | {s['nan_flips']} |")
    if accept:
        lines += ["\n**kdz against the lossless anchors, real mm + disparity frames together**\n",
                  "| against | kdz bytes / theirs | their (enc + dec) time / kdz's |", "|---|---|---|"]
        lines += [f"| {a['against']} | {a['kdz_bytes_ratio']} | {a['kdz_speedup']}× |" for a in accept]
    return "\n".join(lines).lstrip("\n")


def plot(rows: list[Row], path: str) -> None:
    """Ramey-style figures over the real frames (ratio, error, time per frame) and size vs speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(13, 9))
    real_m = [r for r in rows if r.set.name == "real m" and r.entry.name != "raw"]
    real_mm = [r for r in rows if r.set.name == "real mm" and r.entry.name != "raw"]
    for r in real_m:
        ax[0, 0].plot([r.set.frames[0].nbytes / s for s in r.sizes], label=r.entry.name)
        ax[0, 1].plot([100 * float(e.mean()) if e.size else 0 for e in r.rel_err], label=r.entry.name)
        ax[1, 0].plot([a + b for a, b in zip(r.enc_ms, r.dec_ms)], label=r.entry.name)
    ax[0, 0].set(title="compression ratio against float32 (real frames as metres)", xlabel="frame", ylabel="ratio")
    ax[0, 1].set(title="mean relative error per frame", xlabel="frame", ylabel="%")
    ax[1, 0].set(title="encode + decode time per frame", xlabel="frame", ylabel="ms")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.legend(fontsize=8)
    for r in real_mm:
        bpp = 8 * statistics.fmean(r.sizes) / r.set.frames[0].size
        ms = statistics.median(r.enc_ms) + statistics.median(r.dec_ms)
        ax[1, 1].scatter(ms, bpp, color="C3" if r.entry.kind == "codec" else "C0")
        ax[1, 1].annotate(r.entry.name, (ms, bpp), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax[1, 1].set(title="lossless, real mm frames: size against speed (ours red)", xlabel="encode + decode ms (median)",
                 ylabel="bits per pixel", xscale="log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"folder of real frames (default {DEFAULT_DATA})")
    parser.add_argument("--plot", metavar="FILE", help="draw the figures into FILE (needs matplotlib: kinectd[bench])")
    parser.add_argument("--quick", action="store_true", help="a sixth of the real frames, 2 emulator frames, 1 repeat")
    parser.add_argument("--repeat", type=int, default=None, help="timed runs per frame and codec (default 5; quick 1)")
    parser.add_argument("--emulator-frames", type=int, default=None, help="emulator frames (default 8; quick 2)")
    parser.add_argument("--format", choices=("json", "markdown"), default="json",
                        help="JSON lines (default) or markdown tables for the README")


def run(args: argparse.Namespace) -> int:
    quick = args.quick
    repeat = args.repeat if args.repeat is not None else (1 if quick else 5)
    n_emu = args.emulator_frames if args.emulator_frames is not None else (2 if quick else 8)
    cv2.setNumThreads(1)
    sets = load_sets(args.data, quick, n_emu)
    if not any(s.real for s in sets):
        print(f"kinectd bench codecs: no real frames under {args.data}; emulator frames only", file=sys.stderr)
    rows = measure(sets, entries(), repeat, progress=True)
    summaries = [summary(r) for r in rows]
    accept = acceptance(rows)
    if args.format == "markdown":
        print(markdown(summaries, accept))
    else:
        for s in summaries:
            emit("codecs", "bytes_per_frame", s.pop("mean_bytes"), repeat=repeat, **s)
        for a in accept:
            limits = {"bytes_limit": BYTES_LIMIT, "speed_limit": SPEED_LIMIT} if a["against"] == "OpenCV PNG16 L3" else {}
            emit("acceptance", "kdz_bytes_ratio", a["kdz_bytes_ratio"], against=a["against"],
                 kdz_speedup=a["kdz_speedup"], frames=a["frames"], **limits)
    if args.plot:
        plot(rows, args.plot)
        print(f"kinectd bench codecs: figures in {args.plot}", file=sys.stderr)
    failed = [s for s in summaries if s["lossless"] and not s["exact"]]
    for s in failed:
        print(f"kinectd bench codecs: {s['codec']} was not bit-exact on {s['set']}", file=sys.stderr)
    return 1 if failed else 0
