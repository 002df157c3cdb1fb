"""Emulator: the calibration table (real Kinect frames vs rendered ones) and the rendering budget.

``kinectd bench emulator [--quick] [--save DIR] [--real DIR]`` prints one JSON line per figure.

calibration: each statistic of ``depthstats`` measured the same way on real frames and on frames the
     emulator renders (the built-in scenes and ``calibration_scene.json``, converted to mm with the
     driver's own table from the calibration the emulator reports), with the % difference. Real
     frames: 7-Scenes redkitchen 000150-000174 (Kinect v1, unregistered: holes, edges, noise,
     quantisation) and the TUM fr3 frame (Kinect v1: noise, quantisation).
budget: milliseconds per frame of each rendering stage (median over frames, in-process) and of the
     packetizer, per built-in scene.
paced: depth 11-bit + IR streamed through the driver at 30 fps in real time: CPU % of one core of the
     emulator's wire thread and of its render worker process, frames per second, packets lost.
``--save DIR`` writes the table as markdown and a PNG of rendered frames with their labels overlaid.
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
from pathlib import Path

import numpy as np

import kinect_driver as kd
from kinect_driver import depth as kdepth
from kinect_driver.emulator import Emulator
from kinect_driver.emulator.depthmodel import Calibration
from kinect_driver.emulator.packetizer import MODES, Packetizer
from kinect_driver.emulator.scene import BUILTIN_WORLDS, load_scene
from kinect_driver.emulator.scene.world import STAGES

from . import depthstats as ds
from . import emit

CALIBRATION_SCENE = Path(__file__).resolve().parent / "calibration_scene.json"
DEFAULT_REAL = Path(__file__).resolve().parents[4] / "shared" / "data" / "real"
SEVEN = "7scenes_redkitchen_tsdf_fusion"
TUM = "tum_rgbd_open3d_sample"
TOLERANCE_PCT = 20.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="fewer frames and a shorter paced run")
    p.add_argument("--save", metavar="DIR", type=Path, help="write calibration.md and scenes_overlay.png here")
    p.add_argument("--real", metavar="DIR", type=Path, default=DEFAULT_REAL,
                   help=f"the real frames (default {DEFAULT_REAL})")
    p.add_argument("--seconds", type=float, default=None, help="length of each paced run (default 8, quick 4)")


# -- frames ------------------------------------------------------------------------------------------


def real_frames(root: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(7-Scenes frames, TUM frames) in mm."""
    import cv2

    seven = []
    for path in sorted((root / SEVEN).glob("frame-*.depth.png")):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        image[image == 65535] = 0
        seven.append(image)
    tum = []
    path = root / TUM / "TUM_depth.png"
    if path.exists():
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        tum.append(np.rint(image / 5.0).astype(np.uint16))  # 5000 units per metre
    if not seven:
        raise SystemExit(f"no 7-Scenes frames under {root / SEVEN}; pass --real DIR")
    return seven, tum


def driver_calibration(seed: int) -> kdepth.Calibration:
    """The driver's depth calibration for what an emulator with this seed reports."""
    c = Calibration.for_seed(seed)
    return kdepth.Calibration(dcmos_emitter_dist=c.dcmos_emitter_dist, dcmos_rcmos_dist=2.4,
                              reference_distance=c.reference_distance, reference_pixel_size=c.reference_pixel_size,
                              const_shift=c.const_shift)


def rendered_frames(scenes: list[str], seeds: tuple[int, ...], step: int) -> list[np.ndarray]:
    """Depth frames in mm (the driver's conversion) of scenes over their first 60 s."""
    out = []
    for name in scenes:
        for seed in seeds:
            scene = load_scene(name, seed)
            cal = Calibration.for_seed(seed)
            table = driver_calibration(seed)
            for k in range(0, 1800, step):
                out.append(kdepth.raw_to_mm(np.asarray(scene.render("depth", k, cal)), table))
    return out


# -- the table ---------------------------------------------------------------------------------------

Row = dict


def _row(statistic: str, where: str, real: float, emulated: float, unit: str, n_real: int, n_emulated: int) -> Row:
    diff = 100.0 * (emulated - real) / real if real else (0.0 if emulated == real else float("inf"))
    return {"statistic": statistic, "bin": where, "real": real, "emulated": emulated, "unit": unit,
            "diff_pct": diff, "n_real": n_real, "n_emulated": n_emulated, "within": abs(diff) <= TOLERANCE_PCT}


def calibration_rows(seven: list[np.ndarray], tum: list[np.ndarray], emulated: list[np.ndarray]) -> list[Row]:
    rows: list[Row] = []
    edges_real = np.concatenate([ds.vertical_edges(m) for m in seven])
    edges_emu = np.concatenate([ds.vertical_edges(m) for m in emulated])
    g_real, g_emu = ds.shadow_holes(edges_real), ds.shadow_holes(edges_emu)
    for (lo, hi, r, nr), (_, _, e, ne) in zip(ds.binned(g_real[0], g_real[1], [12, 15, 18, 21], 30),
                                             ds.binned(g_emu[0], g_emu[1], [12, 15, 18, 21], 30)):
        zr = ds.binned(g_real[0], g_real[2], [lo, hi], 1)[0][2]
        rows.append(_row("shadow hole width", f"shadow {lo:g}-{hi:g} px (near ≈ {zr / 1000:.1f} m)", r, e, "px", nr, ne))
    sr, nsr, _, _ = ds.edge_hole_rates(edges_real, 12)
    se, nse, _, _ = ds.edge_hole_rates(edges_emu, 12)
    rows.append(_row("edges with a hole", "shadow side, shadow ≥ 12 px", 100 * sr, 100 * se, "%", nsr, nse))
    _, _, orr, nor = ds.edge_hole_rates(edges_real, 4)
    _, _, oe, noe = ds.edge_hole_rates(edges_emu, 4)
    rows.append(_row("edges with a hole", "other side, jump ≥ 4 px", 100 * orr, 100 * oe, "%", nor, noe))
    bins = [900, 1200, 1500, 1800, 2200, 2700, 3300]
    real_q = seven + tum
    q_real, q_emu = ds.pooled(real_q, ds.quantisation), ds.pooled(emulated, ds.quantisation)
    for (lo, hi, r, nr), (_, _, e, ne) in zip(ds.binned(q_real[0], q_real[1], bins, 10),
                                             ds.binned(q_emu[0], q_emu[1], bins, 10)):
        mid = (lo + hi) / 2000.0
        rows.append(_row("quantisation step", f"{lo / 1000:g}-{hi / 1000:g} m", r * mid ** 2, e * mid ** 2, "mm", nr, ne))
    n_real, n_emu = ds.pooled(real_q, ds.plane_noise), ds.pooled(emulated, ds.plane_noise)
    for (lo, hi, r, nr), (_, _, e, ne) in zip(ds.binned(n_real[0], n_real[1], bins, 30),
                                             ds.binned(n_emu[0], n_emu[1], bins, 30)):
        rows.append(_row("plane-fit noise σ", f"{lo / 1000:g}-{hi / 1000:g} m", r, e, "mm", nr, ne))
    for lag in (1, 2, 4):
        cr, nr = ds.noise_correlation(real_q, lag)
        ce, ne = ds.noise_correlation(emulated, lag)
        rows.append(_row("noise correlation", f"lag {lag} px", cr, ce, "", nr, ne))
    return [r for r in rows if np.isfinite(r["real"]) and np.isfinite(r["emulated"])]


def markdown(rows: list[Row], frames_real: str, frames_emulated: str) -> str:
    lines = [f"Real frames: {frames_real}. Rendered: {frames_emulated}.", "",
             "| statistic | where | real | emulated | diff |", "|---|---|---|---|---|"]
    for r in rows:
        fmt = "{:.2f}" if r["unit"] in ("", "mm") else "{:.1f}"
        unit = f" {r['unit']}" if r["unit"] else ""
        lines.append(f"| {r['statistic']} | {r['bin']} | {fmt.format(r['real'])}{unit} | "
                     f"{fmt.format(r['emulated'])}{unit} | {r['diff_pct']:+.0f} % |")
    return "\n".join(lines) + "\n"


# -- budget and paced runs ---------------------------------------------------------------------------


def budget(scene_name: str, frames: int) -> dict[str, float]:
    """Median ms per frame of each stage, rendering depth then IR of the same frame in-process."""
    scene = load_scene(scene_name, 1)
    cal = Calibration.for_seed(1)
    scene.render("depth", 0, cal)
    scene.render("ir", 0, cal)
    per: dict[str, list[float]] = {stage: [] for stage in (*STAGES, "total")}
    depth_pack, ir_pack = Packetizer(MODES["11bit"]), Packetizer(MODES["ir"])
    per["packetize_depth"], per["packetize_ir"] = [], []
    for k in range(1, frames * 7, 7):
        before = dict(scene.stage_seconds)
        t0 = time.perf_counter()
        raw = scene.render("depth", k, cal)
        ir = scene.render("ir", k, cal)
        per["total"].append(time.perf_counter() - t0)
        for stage in STAGES:
            per[stage].append(scene.stage_seconds[stage] - before[stage])
        t0 = time.perf_counter()
        depth_pack.build(np.asarray(raw), 0, 0)
        t1 = time.perf_counter()
        ir_pack.build(np.asarray(ir), 0, 0)
        per["packetize_depth"].append(t1 - t0)
        per["packetize_ir"].append(time.perf_counter() - t1)
    return {stage: 1000.0 * statistics.median(v) for stage, v in per.items()}


def paced(scene_name: str, seconds: float) -> dict[str, float]:
    """Depth + IR through the driver at 30 fps, real time."""
    with Emulator(scene=scene_name, seed=1, pace="realtime") as emu, kd.open(backend=emu) as dev:
        counts = {"depth": 0, "ir": 0}

        def read(stream, name: str) -> None:  # type: ignore[no-untyped-def]
            for _ in stream:
                counts[name] += 1

        with dev.start_depth("11bit") as depth, dev.start_ir() as ir:
            readers = [threading.Thread(target=read, args=(s, n), daemon=True) for s, n in ((depth, "depth"), (ir, "ir"))]
            for t in readers:
                t.start()
            time.sleep(2.5)  # let the worker start and both streams settle
            lost0 = sum(emu.stats(s)["packets_lost_no_transfer"] for s in ("depth", "ir"))
            c0, r0, p0, t0, n0 = emu.cpu_seconds(), emu.render_cpu_seconds(), time.process_time(), time.monotonic(), dict(counts)
            time.sleep(seconds)
            c1, r1, p1, t1, n1 = emu.cpu_seconds(), emu.render_cpu_seconds(), time.process_time(), time.monotonic(), dict(counts)
            lost = sum(emu.stats(s)["packets_lost_no_transfer"] for s in ("depth", "ir")) - lost0
        for t in readers:
            t.join(2.0)
    wall = t1 - t0
    return {"wire_cpu_pct": 100 * (c1 - c0) / wall, "render_cpu_pct": 100 * (r1 - r0) / wall,
            "emulator_cpu_pct": 100 * (c1 - c0 + r1 - r0) / wall, "process_cpu_pct": 100 * (p1 - p0) / wall,
            "depth_fps": (n1["depth"] - n0["depth"]) / wall, "ir_fps": (n1["ir"] - n0["ir"]) / wall,
            "packets_lost": float(lost)}


# -- the overlay picture -----------------------------------------------------------------------------


def overlay(scene_name: str, k: int, seed: int = 1) -> np.ndarray:
    """A rendered depth frame (colour = depth, black = no reading) with the truth drawn on it: label
    boundaries, boxes and names of people and boxes (the target in red), people's skeletons."""
    import cv2

    scene = load_scene(scene_name, seed)
    cal = Calibration.for_seed(seed)
    mm = kdepth.raw_to_mm(np.asarray(scene.render("depth", k, cal)), driver_calibration(seed))
    truth = scene.truth(k)
    scaled = np.clip((mm.astype(np.float32) - 500.0) / 5500.0 * 255.0, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(255 - scaled, cv2.COLORMAP_JET)
    image[mm == 0] = 0
    labels = truth.labels
    border = np.zeros(labels.shape, dtype=bool)
    border[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    border[1:] |= labels[1:] != labels[:-1]
    image[border] = (255, 255, 255)
    f = cal.reference_distance / (2 * cal.reference_pixel_size)
    bones = [("head", "neck"), ("neck", "left_shoulder"), ("neck", "right_shoulder"), ("left_shoulder", "left_elbow"),
             ("left_elbow", "left_hand"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
             ("left_hip", "left_knee"), ("left_knee", "left_foot"), ("right_hip", "right_knee"),
             ("right_knee", "right_foot"), ("left_hip", "right_hip"), ("neck", "left_hip"), ("neck", "right_hip")]
    for obj in truth.objects:
        if obj.kind not in ("person", "box") or obj.bbox is None:
            continue
        colour = (0, 0, 255) if obj.target else (255, 255, 255)
        x0, y0, x1, y1 = obj.bbox
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), colour, 2 if obj.target else 1)
        cv2.putText(image, f"{obj.id} {obj.name}", (x0 + 3, max(12, y0 + 14)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1)
        if obj.joints:
            pts = {n: (int(320 + f * x / z), int(240 + f * y / z)) for n, (x, y, z) in obj.joints.items() if z > 0.1}
            for a, b in bones:
                if a in pts and b in pts:
                    cv2.line(image, pts[a], pts[b], (255, 0, 255), 1)
    cv2.putText(image, f"{scene_name} t={scene.time_of(k):.1f}s holes {100 * (mm == 0).mean():.0f}%", (6, 472),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    return image


def save_overlay(path: Path) -> None:
    import cv2

    rows = []
    for name in BUILTIN_WORLDS:
        tiles = [cv2.resize(overlay(name, k), (480, 360), interpolation=cv2.INTER_AREA) for k in (45, 300, 600)]
        rows.append(np.hstack(tiles))
    cv2.imwrite(str(path), np.vstack(rows))


# -- entry point -------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    quick = args.quick
    seven, tum = real_frames(args.real)
    scenes = [str(CALIBRATION_SCENE), *BUILTIN_WORLDS]
    seeds = (1,) if quick else (1, 2)
    step = 150 if quick else 60
    emulated = rendered_frames(scenes, seeds, step)
    rows = calibration_rows(seven, tum, emulated)
    for r in rows:
        emit("calibration", r["statistic"], r["emulated"], bin=r["bin"], real=round(r["real"], 4), unit=r["unit"],
             diff_pct=round(r["diff_pct"], 1), within_20pct=r["within"], n_real=r["n_real"], n_emulated=r["n_emulated"])
    for name in BUILTIN_WORLDS:
        holes = [float((m == 0).mean()) for m in rendered_frames([name], (1,), 150 if quick else 30)]
        emit("calibration", "no_reading_pct", 100 * statistics.median(holes), scene=name, unit="%",
             min=round(100 * min(holes), 2), max=round(100 * max(holes), 2))
    for name in BUILTIN_WORLDS:
        for stage, ms in budget(name, 15 if quick else 40).items():
            emit("budget", f"{stage}_ms", ms, scene=name, unit="ms", note="median per frame, in-process")
    seconds = args.seconds or (4.0 if quick else 8.0)
    for name in (("chase",) if quick else BUILTIN_WORLDS):
        for metric, value in paced(name, seconds).items():
            emit("paced", metric, value, scene=name, seconds=seconds, note="2-core shared machine: noisy")
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        real_desc = f"7-Scenes redkitchen frame-000150…000174 ({len(seven)} frames) and TUM fr3 TUM_depth.png " \
                    "(quantisation, noise)"
        emu_desc = f"{len(emulated)} frames of calibration_scene.json and the built-in scenes, seeds {list(seeds)}"
        (args.save / "calibration.md").write_text(markdown(rows, real_desc, emu_desc))
        (args.save / "calibration.json").write_text(json.dumps(rows, indent=1))
        save_overlay(args.save / "scenes_overlay.png")
    return 0 if all(r["within"] for r in rows) else 1
