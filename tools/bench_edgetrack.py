#!/usr/bin/env python3
"""Speed of the edge tracker (``padpose.pipeline.track_frame``) against the corner stage + pose on a tracked
frame (``estimate_frame`` with the held outline, what a tracked frame costs today), in the same run, on one
thread, 640x480 frames of ``padpose.sim.plane`` through the sensor chain.

Overlap frames (2-4 m, the whole pad in view) time both on the same frame; low frames (0.5-1.6 m, the pad
overfills the view) time the tracker alone. The prior of each frame is the truth moved as one frame of a
landing at 20 fps moves it (2 cm, 2 degrees, 1-sigma per axis); the held outline is that prior's corners.

    PYTHONPATH=build/python .venv/bin/python tools/bench_edgetrack.py [--frames 12] [--repeat 5] [--seed 0]

Instruction counts instead of time (the machine is noisy): run once under callgrind, counting only inside the
core's calls, e.g.
    valgrind --tool=callgrind --toggle-collect='*track_edges*' python tools/bench_edgetrack.py --only track --band low --repeat 1
    valgrind --tool=callgrind --toggle-collect='*detect_corners*' --toggle-collect='*estimate_pose*' \\
        python tools/bench_edgetrack.py --only estimate --band overlap --repeat 1
(the collected count over --frames frames).
"""
import argparse
import math
import os
import sys
import time

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import numpy as np  # noqa: E402

from padpose import _core  # noqa: E402
from padpose.pipeline import estimate_frame, track_frame  # noqa: E402
from padpose.sim.plane import PlaneCamera, PlaneScene  # noqa: E402
from padpose.sim.render import DEFAULT_MOUNT, Ground, pose_from_attitude, project_points  # noqa: E402
from padpose.sim.sensor import sample_model  # noqa: E402


def frames(n, heights, seed, cam, pad):
    """n frames per height band: (image, prior R_cam_pad, t_cam_pad, attitude, range, prior corners)."""
    rng = np.random.default_rng(seed)
    scenes = [PlaneCamera(cam, PlaneScene(pad, Ground("procedural", seed=s), seed=s)) for s in range(2)]
    out = []
    for k in range(n):
        h = rng.uniform(*heights)
        yaw = rng.uniform(-math.pi, math.pi)
        roll, pitch = np.radians(rng.uniform(-10, 10, 2))
        x, y = rng.uniform(-0.05, 0.05, 2) * h
        R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
        img, _ = scenes[k % 2].capture(R, C, seed=int(rng.integers(1 << 30)), sensor=sample_model(rng, motion_blur_px=(0, 2)))
        dC = rng.normal(0, 0.02, 3)
        da = np.radians(rng.normal(0, 2.0, 3))
        Rp, Cp = pose_from_attitude(h + dC[2], x + dC[0], y + dC[1], yaw + da[2], pitch + da[1], roll + da[0])
        att = _core.Attitude(roll + math.radians(rng.normal(0, 0.5)), pitch + math.radians(rng.normal(0, 0.5)), 0.0)
        down = R @ (DEFAULT_MOUNT.T @ np.array([0.0, 0.0, 1.0]))
        rng_m = -C[2] / down[2] * (1 + 0.02 * rng.normal())
        corners = project_points(cam, Rp, Cp, np.asarray(pad.corners()))
        out.append((img, Rp.T, -Rp.T @ Cp, att, (rng_m, 0.02 * rng_m), corners))
    return out


def cpu_ms(fn, repeat):
    best = []
    for _ in range(repeat):
        t0 = time.process_time()
        res = fn()
        best.append((time.process_time() - t0) * 1e3)
    return float(np.median(best)), res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=12, help="frames per height band")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per frame and method (median kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=("track", "estimate"), help="run one method only (for callgrind)")
    ap.add_argument("--band", choices=("overlap", "low"), help="one height band only (for callgrind)")
    a = ap.parse_args(argv)
    if a.frames < 1 or a.repeat < 1:
        print("bench_edgetrack: --frames and --repeat must be >= 1", file=sys.stderr)
        return 2
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    rows = {"overlap": [], "low": []}
    for band, hs in (("overlap", (2.0, 4.0)), ("low", (0.5, 1.6))):
        if a.band and band != a.band:
            continue
        for img, R, t, att, rr, corners in frames(a.frames, hs, a.seed, cam, pad):
            row = {}
            if a.only != "estimate":
                row["track"] = cpu_ms(lambda: track_frame(img, cam, pad, (R, t), att, rr), a.repeat)
            if band == "overlap" and a.only != "track" and np.isfinite(corners).all():
                x0, y0 = corners.min(axis=0)
                x1, y1 = corners.max(axis=0)
                box = [x0, y0, x1 - x0, y1 - y0]
                row["estimate"] = cpu_ms(lambda: estimate_frame(img, box, cam, pad, att, prior_corners=corners.tolist()),
                                         a.repeat)
            rows[band].append(row)
    print("640x480, one thread, CPU ms per frame (median of the frames' medians); found / frames")
    for band, label in (("overlap", "2-4 m, whole pad in view"), ("low", "0.5-1.6 m, pad overfills the view")):
        for m in ("track", "estimate"):
            v = [r[m] for r in rows[band] if m in r]
            if not v:
                continue
            ms = np.median([x[0] for x in v])
            found = sum(bool(x[1].found) for x in v)
            print(f"  {label:34s} {m:9s} {ms:6.3f} ms   found {found}/{len(v)}")
    both = [r for r in rows["overlap"] if "track" in r and "estimate" in r]
    if both:
        ratio = np.median([r["track"][0] / r["estimate"][0] for r in both])
        print(f"  track / estimate on the same overlap frames: {ratio:.2f}x (median of per-frame ratios)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
