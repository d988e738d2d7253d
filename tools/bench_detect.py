#!/usr/bin/env python3
"""Time the ONNX detector per 640x480 frame: letterbox (C++ core) + onnxruntime + decode/NMS.

    python tools/bench_detect.py [--model FILE] [--threads 1] [--frames 300] [--json]

Frames are simulator renders when the simulator is available (else noise), decoded once beforehand;
prints the median and 90th percentile of each stage and of the whole call, and the median CPU
time of the call (process time: on a shared machine it leaves out the time spent waiting for a core).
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
    ap.add_argument("--model", default=None, help="ONNX model (default: the bundled one)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=300, help="timed calls")
    ap.add_argument("--imgsz", default=None, help="network input WxH (default: the model's)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import onnxruntime

    import padpose
    from padpose.detect import Detector

    kw = {"threads": args.threads}
    if args.imgsz:
        kw["input_size"] = tuple(int(v) for v in args.imgsz.lower().split("x"))
    det = Detector(args.model, **kw)
    frames = []
    try:
        from padpose.train.renders import RenderSpec, render_frames

        frames = [f[0] for f in render_frames(8, seed=4242, split="test", spec=RenderSpec(empty=0.25), full_size=True)]
    except Exception as exc:  # the simulator is optional here
        print(f"bench_detect: no renders ({exc}); timing on noise frames", file=sys.stderr)
    if not frames:
        rng = np.random.default_rng(0)
        frames = [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(8)]
    for f in frames * 3:  # warm up
        det.detect(f)
    total, cpu, stages = [], [], {"letterbox": [], "infer": [], "decode": []}
    for i in range(args.frames):
        f = frames[i % len(frames)]
        t0, c0 = time.perf_counter(), time.process_time()
        det.detect(f)
        total.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
        for k in stages:
            stages[k].append(det.last_ms[k])
    res = {
        "model": str(det.path), "input": f"{det.input_size[0]}x{det.input_size[1]}", "frame": "640x480",
        "threads": args.threads, "frames": args.frames,
        "ms_median": round(float(np.median(total)), 3), "ms_p90": round(float(np.percentile(total, 90)), 3),
        "cpu_ms_median": round(float(np.median(cpu)), 3),
        "stages_ms_median": {k: round(float(np.median(v)), 3) for k, v in stages.items()},
        "cpu": platform.processor() or platform.machine(), "onnxruntime": onnxruntime.__version__,
        "padpose": padpose.__version__,
    }
    if args.json:
        print(json.dumps(res))
    else:
        s = res["stages_ms_median"]
        print(f"{res['model']}: {res['input']} input, {args.threads} thread(s), {args.frames} 640x480 frames: "
              f"median {res['ms_median']} ms, p90 {res['ms_p90']} ms, CPU median {res['cpu_ms_median']} ms "
              f"(letterbox {s['letterbox']}, infer {s['infer']}, decode {s['decode']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
