#!/usr/bin/env python3
"""Time the Sharp et al. path beside the default method on the same frames, on one thread.

    python tools/bench_sharp.py [--frames 6] [--repeats 30] [--pad paper] [--threads 1] [--json]

Frames are simulator renders (640x480, the rpi_v2 camera, heights 2-8 m for the paper pad, noise
and blur) made once beforehand; each method gets the truth box, so this times corners + pose only
(no detector). Prints the median and 90th percentile per call in ms, how many frames each found, and the
ratio of the medians (default / sharp). The two methods alternate frame by frame, so a load change on a
shared machine falls on both.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=6, help="distinct rendered frames")
    ap.add_argument("--repeats", type=int, default=30, help="timed calls per frame and method")
    ap.add_argument("--pad", default="paper", help="pad preset")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads inside the core")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from padpose import _core
    from padpose.pipeline import estimate_frame
    from padpose.sharp import estimate_frame_sharp
    from padpose.sim import render

    if hasattr(_core, "set_num_threads"):
        _core.set_num_threads(args.threads)
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset(args.pad)
    size = max(pad.width_m, pad.height_m)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(args.frames):
        h = size * rng.uniform(1.5, 6.0)
        R, pos = render.pose_from_attitude(h, rng.uniform(-0.2, 0.2) * h, rng.uniform(-0.15, 0.15) * h,
                                           rng.uniform(-np.pi, np.pi), rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15))
        img, truth = render.render_frame(cam, pad, R, pos, supersample=2, seed=k, noise_sigma=2.0, blur_sigma=0.7)
        frames.append((img, truth))
        print(f"\rrendering {k + 1}/{args.frames}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)

    methods = {
        "default": lambda img, box: estimate_frame(img, box, cam, pad),
        "sharp": lambda img, box: estimate_frame_sharp(img, box, cam, pad),
    }
    out = {"machine": platform.processor() or platform.machine(), "threads": args.threads, "pad": args.pad,
           "frames": args.frames, "repeats": args.repeats}
    times = {name: [] for name in methods}
    found = {name: 0 for name in methods}
    rot = {name: [] for name in methods}
    for img, truth in frames:
        for name, fn in methods.items():
            r = fn(img, truth["bbox"])  # warm-up, and the accuracy of this frame
            if r.found:
                found[name] += 1
                rot[name].append(_core.rotation_angle_deg(np.asarray(r.pose.R_pad_cam), np.asarray(truth["R_pad_cam"])))
        for _ in range(args.repeats):
            for name, fn in methods.items():
                t0 = time.perf_counter()
                fn(img, truth["bbox"])
                times[name].append((time.perf_counter() - t0) * 1e3)
    for name in methods:
        out[name] = {"median_ms": float(np.median(times[name])), "p90_ms": float(np.percentile(times[name], 90)),
                     "found": found[name], "max_rotation_error_deg": float(max(rot[name])) if rot[name] else None}
    out["ratio_default_over_sharp"] = out["default"]["median_ms"] / out["sharp"]["median_ms"]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.frames} frames x {args.repeats} calls, pad {args.pad}, {args.threads} thread(s), {out['machine']}")
        for name in methods:
            o = out[name]
            rs = "-" if o["max_rotation_error_deg"] is None else f"{o['max_rotation_error_deg']:.3f}"
            print(f"{name:8s} median {o['median_ms']:7.3f} ms  p90 {o['p90_ms']:7.3f} ms  found {o['found']}/{args.frames}"
                  f"  max rotation error {rs} deg")
        print(f"ratio of medians, default / sharp: {out['ratio_default_over_sharp']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
