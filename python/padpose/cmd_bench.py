"""``padpose bench``: padpose against AprilTag 3 (36h11) on the same simulated frames, one thread.

For each sampled pose (the full pad's size, 2-30 m, any yaw, tilt within 10 deg) two frames are
rendered with the same ground, pose and camera effects: one with the paper's pad, one with a 36h11
tag whose black square is as wide as the pad is tall (1.12 m). Timed per frame:

- padpose tracked: corners + pose in the tracker's box with the held outline (``prior_corners``): here
  the truth box jittered by up to 5 % per edge and the true corners moved by up to 2 px, a frame's motion;
- padpose in a box: the same box without the outline (a detector's box: the outline search runs);
- padpose full: detector + corners + pose on every frame (only with a detector model);
- AprilTag 3 at quad_decimate 2 and 1 (grey conversion included), one thread.

A frame counts as detected when the method returns the target with its four corners within 2 px of
the truth (AprilTag's corners are shifted by -0.5 px into the project's pixel-centre convention).
Times are the process's CPU time (``time.process_time``: every thread of this process counts, so
work that leaks onto another thread is not hidden, and other processes on a shared machine do not
inflate it), median of ``--repeat`` runs per frame; the wall-clock median is printed beside it.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time

import numpy as np

from .cli import UsageError

HEIGHT_BINS = ((2, 5), (5, 10), (10, 15), (15, 20), (20, 25), (25, 30))
TAG_SIZE_M = 1.12  # the pad's height: AprilTag's tag size (black square) in metres


def register(subparsers):
    from .cli import bounded

    p = subparsers.add_parser(
        "bench", help="speed and detection rate against AprilTag 3 on the same simulated frames, one thread",
        description="Renders the same poses with the pad and with an AprilTag 36h11 tag of the pad's size "
                    "(640x480, rpi_v2 camera), times padpose (tracked: corners+pose in a box; full: detector "
                    "every frame when a model exists) and AprilTag 3 (decimate 2 and 1) on one thread, and "
                    "prints median/p95 ms per frame, detection rate against height and the ratio.",
        epilog="Example: padpose bench --per-bin 10 --repeat 3 --json")
    p.add_argument("--per-bin", type=bounded(int, 1, 1000), default=8, help="poses per 5 m height bin, 1 to 1000 (default 8)")
    p.add_argument("--repeat", type=bounded(int, 1, 100), default=3, help="timed runs per frame, 1 to 100 (default 3)")
    p.add_argument("--seed", type=int, default=5, help="seed of the poses and renders (default 5)")
    p.add_argument("--no-apriltag", action="store_true", help="time padpose only")
    p.add_argument("--out", default=None, help="also write bench.json and bench.md into this folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def single_thread():
    """Limits OpenCV (and BLAS) to the calling thread while the block runs, and gives a line saying what
    was set; afterwards the environment and OpenCV's thread count are as they were, so a process that
    benchmarks and then trains (a test session) trains with its own threads."""
    from . import _core

    saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
    for k in THREAD_VARIABLES:
        os.environ.setdefault(k, "1")
    has = hasattr(_core, "set_num_threads")
    before = _core.get_num_threads() if has else None
    try:
        if has:
            _core.set_num_threads(1)
            yield f"OpenCV threads {_core.get_num_threads()}"
        else:
            yield "OpenCV threads: default (this core has no set_num_threads)"
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if has:
            _core.set_num_threads(before)


def _timed(fn, repeat):
    cpu, wall, out = [], [], None
    for _ in range(repeat):
        t0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(1e3 * (time.process_time() - t0))
        wall.append(1e3 * (time.perf_counter() - w0))
    return out, float(np.median(cpu)), float(np.median(wall))


def sample_poses(per_bin, seed, camera, half_m):
    from .sim.render import pose_from_attitude, project_points

    rng = np.random.default_rng(seed)
    poses = []
    corners = np.array([[-half_m[0], half_m[1], 0], [half_m[0], half_m[1], 0], [half_m[0], -half_m[1], 0],
                        [-half_m[0], -half_m[1], 0]])
    for lo, hi in HEIGHT_BINS:
        k = 0
        while k < per_bin:
            h = rng.uniform(lo, hi)
            half = 0.5 * h * min(camera.cx / camera.fx, camera.cy / camera.fy)
            x, y = rng.uniform(-half, half, 2)
            yaw = rng.uniform(-math.pi, math.pi)
            pitch, roll = np.deg2rad(rng.uniform(-10, 10, 2))
            R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
            px = project_points(camera, R, C, corners)
            if not np.isfinite(px).all() or px.min() < 2 or px[:, 0].max() > camera.width - 3 \
                    or px[:, 1].max() > camera.height - 3:
                continue
            poses.append((h, R, C, int(rng.integers(1 << 30))))
            k += 1
    return poses


def run_bench(per_bin=8, repeat=3, seed=5, apriltag=True, progress=True):
    """Times the pipeline's stages and AprilTag 3 on the same rendered frames, one thread each."""
    with single_thread() as threads:
        return _run_bench(per_bin, repeat, seed, apriltag, progress, threads)


def _run_bench(per_bin, repeat, seed, apriltag, progress, threads):
    from . import _core
    from .pipeline import Pipeline
    from .sim.composite import pad_target, render_composite, tag_target
    from .sim.render import Ground, pad_truth, project_points
    from .sim.sensor import SensorModel
    from .train.progress import Progress

    camera = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    detector, det_note = None, "no detector model: the full pipeline (detector every frame) is not timed"
    try:
        from .detect import CANDIDATE_SCORE, CANDIDATES, DEFAULT_MODEL, candidate_detector

        if DEFAULT_MODEL.is_file():
            detector = candidate_detector(threads=1)
            det_note = (f"detector {DEFAULT_MODEL.name}, onnxruntime 1 thread; its boxes scored >= {CANDIDATE_SCORE} "
                        f"are candidates (best {CANDIDATES}) the corner stage verifies, as the flight loop does")
    except (ImportError, ValueError) as exc:
        det_note = f"detector unavailable ({exc})"
    tags = None
    at_note = ""
    if apriltag:
        try:
            from .eval.apriltag import AprilTagDetector, tag36h11_bits

            grid, wb, total = tag36h11_bits(0)
            cell = TAG_SIZE_M / wb
            tag = tag_target(grid, cell)
            tags = {2: AprilTagDetector(quad_decimate=2.0, nthreads=1), 1: AprilTagDetector(quad_decimate=1.0, nthreads=1)}
            at_note = f"AprilTag 3 (libapriltag) 36h11 id 0, tag size {TAG_SIZE_M} m ({total}x{total} cells of {cell:.3f} m)"
        except ImportError as exc:
            at_note = f"AprilTag skipped: {exc}"
    poses = sample_poses(per_bin, seed, camera, (pad.width_m / 2, max(pad.height_m, TAG_SIZE_M * 10 / 8) / 2))
    # The flight's pipeline: a box given (tracked: with the held outline), or the detector's candidates on
    # every frame (the frames are independent poses, so no tracker).
    boxed = Pipeline(camera, pad)
    full = Pipeline(camera, pad, detector=detector, track=False) if detector is not None else None
    bar = Progress(len(poses), "bench") if progress else None
    rows = []
    for h, R, C, s in poses:
        ground = Ground("procedural", seed=s % 1000)
        fx = dict(ground=ground, supersample=3, seed=s, sensor=SensorModel(jpeg_quality=90))
        img = render_composite(camera, R, C, pad_target(pad, seed=s), **fx)
        truth = pad_truth(camera, pad, R, C)
        tc = np.asarray(truth["corners_px"])
        rng = np.random.default_rng(s + 7)
        x, y, w, hh = truth["bbox"]
        j = rng.uniform(-0.05, 0.05, 4)
        box = [x + j[0] * w, y + j[1] * hh, w * (1 + j[2] - j[0]), hh * (1 + j[3] - j[1])]
        row = {"height": h, "pad_px": truth["pad_px"]}
        held = (tc + rng.uniform(-2.0, 2.0, 2)).tolist()  # the last frame's outline, moved by this frame's motion
        for name, prior in (("tracked", held), ("boxed", None)):
            res, cpu, wall = _timed(lambda: boxed.process(img, box=box, prior=prior), repeat)
            err = float(np.mean(np.linalg.norm(np.asarray(res.observation.corners) - tc, axis=1))) if res.found else None
            row[name] = {"ms": cpu, "wall_ms": wall, "found": bool(res.found and err < 2.0), "corner_err_px": err}
        if full is not None:
            r2, cpu, wall = _timed(lambda: full.process(img), repeat)
            err2 = float(np.mean(np.linalg.norm(np.asarray(r2.observation.corners) - tc, axis=1))) \
                if r2 is not None and r2.found else None
            row["full"] = {"ms": cpu, "wall_ms": wall, "found": bool(err2 is not None and err2 < 2.0),
                           "corner_err_px": err2}
        if tags is not None:
            timg = render_composite(camera, R, C, tag, **fx)
            W = TAG_SIZE_M / 2
            # AprilTag's corner order: (-1,1), (1,1), (1,-1), (-1,-1) in tag coordinates with y down the tag image,
            # i.e. bottom-left, bottom-right, top-right, top-left of the printed tag.
            ttc = project_points(camera, R, C, np.array([[-W, -W, 0], [W, -W, 0], [W, W, 0], [-W, W, 0.0]]))
            for dec, td in tags.items():
                dets, cpu, wall = _timed(lambda: td.detect(_core.to_gray(timg)), repeat)
                ok, e = False, None
                for d in dets:
                    if d.id == 0:
                        c = d.corners - 0.5
                        e = float(np.mean([np.min(np.linalg.norm(ttc - p, axis=1)) for p in c]))
                        ok = e < 2.0
                row[f"apriltag_d{dec}"] = {"ms": cpu, "wall_ms": wall, "found": ok, "corner_err_px": e}
        rows.append(row)
        if bar:
            bar.update(1, f"h {h:4.1f} m")
    if bar:
        bar.close()
    return summarise_bench(rows, threads, det_note, at_note, repeat)


def summarise_bench(rows, threads, det_note, at_note, repeat):
    methods = [m for m in ("full", "tracked", "boxed", "apriltag_d2", "apriltag_d1") if m in rows[0]]
    out = {"threads": threads, "detector": det_note, "apriltag": at_note, "frames": len(rows), "repeat": repeat,
           "methods": {}, "by_height": []}
    for m in methods:
        ms = np.array([r[m]["ms"] for r in rows])
        wall = np.array([r[m]["wall_ms"] for r in rows])
        found = np.array([r[m]["found"] for r in rows])
        errs = [r[m]["corner_err_px"] for r in rows if r[m]["found"]]
        far = np.array([r[m]["found"] for r in rows if r["height"] >= 20])
        out["methods"][m] = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                             "wall_median_ms": float(np.median(wall)), "found_rate": float(found.mean()),
                             "found_rate_20_30m": float(far.mean()) if far.size else float("nan"),
                             "corner_err_mean_px": float(np.mean(errs)) if errs else float("nan")}
    for lo, hi in HEIGHT_BINS:
        sel = [r for r in rows if lo <= r["height"] < hi or (hi == 30 and r["height"] == 30)]
        if not sel:
            continue
        b = {"bin": [lo, hi], "n": len(sel), "pad_px": float(np.median([r["pad_px"] for r in sel]))}
        for m in methods:
            b[m] = float(np.mean([r[m]["found"] for r in sel]))
        out["by_height"].append(b)
    if "apriltag_d2" in out["methods"]:
        ref = out["methods"]["apriltag_d2"]["median_ms"]
        out["ratio_apriltag_d2_over"] = {m: ref / out["methods"][m]["median_ms"] for m in methods
                                         if out["methods"][m]["median_ms"] > 0}
    return out


NAMES = {"full": "padpose full (detector every frame)",
         "tracked": "padpose tracked (corners+pose from the held outline and box)",
         "boxed": "padpose in a box (corners+pose, outline searched)",
         "apriltag_d2": "AprilTag 3, quad_decimate 2", "apriltag_d1": "AprilTag 3, quad_decimate 1"}


def format_bench(s) -> str:
    lines = [f"{s['frames']} poses x 2 renders (pad, tag), 640x480, {s['threads']}, CPU ms of the process "
             f"(median of {s['repeat']} runs per frame)", f"  {s['detector']}"]
    if s["apriltag"]:
        lines.append(f"  {s['apriltag']}")
    lines.append("")
    lines.append("| method | median ms | p95 ms | wall median ms | found | found 20-30 m | corner err px |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|")
    for m, v in s["methods"].items():
        lines.append(f"| {NAMES[m]} | {v['median_ms']:.2f} | {v['p95_ms']:.2f} | {v['wall_median_ms']:.2f} | "
                     f"{100 * v['found_rate']:.0f} % | {100 * v['found_rate_20_30m']:.0f} % | {v['corner_err_mean_px']:.3f} |")
    lines.append("")
    ms = list(s["methods"])
    lines.append("| height m | pad px | " + " | ".join(NAMES[m].split(" (")[0].replace("AprilTag 3, quad_decimate", "AprilTag d")
                                                 for m in ms) + " |")
    lines.append("|---|---:|" + "---:|" * len(ms))
    for b in s["by_height"]:
        lines.append(f"| {b['bin'][0]}-{b['bin'][1]} | {b['pad_px']:.0f} | " +
                     " | ".join(f"{100 * b[m]:.0f} %" for m in ms) + " |")
    if "ratio_apriltag_d2_over" in s:
        lines.append("")
        lines.append("AprilTag (decimate 2) median time / padpose median time: " + ", ".join(
            f"{NAMES[m].split(' (')[0]} {v:.1f}x" for m, v in s["ratio_apriltag_d2_over"].items() if m.startswith("full")
            or m in ("tracked", "boxed")))
    return "\n".join(lines)


def run(args):
    if args.per_bin < 1 or args.repeat < 1:
        raise UsageError("--per-bin and --repeat must be at least 1")
    s = run_bench(args.per_bin, args.repeat, args.seed, not args.no_apriltag)
    text = format_bench(s)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "bench.json"), "w") as f:
            json.dump(s, f, indent=1)
        with open(os.path.join(args.out, "bench.md"), "w") as f:
            f.write("# padpose bench\n\n" + text + "\n")
    if args.json:
        print(json.dumps(s))
    else:
        print(text)
    sys.stdout.flush()
    return 0
