#!/usr/bin/env python3
"""Marker pads against AprilTag 3 on the same rendered frames: how far each finds a 0.10 m tag36h11 and how
long a frame takes, on one thread. padpose: the apriltag pad through the pipeline in the detector's box (the
truth box here, as a held box gives it), libapriltag decoding the box's ROI, sides refined; AprilTag 3:
libapriltag on the whole frame (quad_decimate 2, its default, and 1). Frames: the plane renderer through the
Pi camera's sensor chain, 640x480, heights 0.5-6 m, yaw all round, tilt to 6 deg.

    PYTHONPATH=build/python nice -n 10 .venv/bin/python tools/bench_markers.py [--per-bin 6] [--repeat 3] [--template]

Prints, per height bin, each method's found rate, mean corner error (px; AprilTag's moved to padpose's pixel
convention) and CPU ms a frame, and the ratio of AprilTag's time to padpose's measured in the same run.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-bin", type=int, default=6, help="frames a height bin (default 6)")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats a frame, the fastest kept (default 3)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--template", action="store_true", help="also time the H template pad against the quadrant pad")
    args = ap.parse_args(argv)

    from padpose import _core
    from padpose.eval.apriltag import AprilTagDetector
    from padpose.pipeline import Pipeline
    from padpose.sim.plane import PlaneCamera, PlaneScene
    from padpose.sim.render import pose_from_attitude
    from padpose.sim.sensor import SensorModel

    _core.set_num_threads(1)
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.make_marker_pad(_core.PadKind.apriltag, "tag36h11", 0, 0.10)
    pc = PlaneCamera(cam, PlaneScene(pad, seed=args.seed))
    pipe = Pipeline(cam, pad)
    ats = {"apriltag_d2": AprilTagDetector(quad_decimate=2.0), "apriltag_d1": AprilTagDetector(quad_decimate=1.0)}
    bins = [(0.5, 1.5), (1.5, 2.5), (2.5, 3.5), (3.5, 4.5), (4.5, 6.0)]
    rng = np.random.default_rng(args.seed)
    methods = ["padpose"] + list(ats)
    total = {m: 0.0 for m in methods}
    print(f"{'height m':>10} {'px':>5} " + " ".join(f"{m:>28}" for m in methods))
    for lo, hi in bins:
        stats = {m: {"found": 0, "err": [], "ms": []} for m in methods}
        pxs = []
        for _ in range(args.per_bin):
            h = rng.uniform(lo, hi)
            R, C = pose_from_attitude(h, rng.uniform(-0.2, 0.2) * h, rng.uniform(-0.15, 0.15) * h, rng.uniform(-3.1, 3.1),
                                      rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
            img, truth = pc.capture(R, C, seed=int(rng.integers(1 << 30)), sensor=SensorModel())
            if not truth["visible"]:
                continue
            pxs.append(truth["pad_px"])
            t = np.asarray(truth["corners_px"])
            grey = np.asarray(_core.to_gray(img))
            for m in methods:
                best = float("inf")
                for _r in range(args.repeat):
                    c0 = time.process_time()
                    if m == "padpose":
                        res = pipe.process(img, box=truth["bbox"])
                        corners = np.asarray(res.observation.corners) if res.found else None
                    else:
                        dets = [d for d in ats[m].detect(grey) if d.id == 0]
                        corners = dets[0].corners[::-1] - 0.5 if dets else None
                    best = min(best, (time.process_time() - c0) * 1e3)
                st = stats[m]
                st["ms"].append(best)
                if corners is not None:
                    st["found"] += 1
                    st["err"].append(float(np.linalg.norm(corners - t, axis=1).mean()))
        n = len(pxs)
        cells = []
        for m in methods:
            st = stats[m]
            total[m] += sum(st["ms"])
            err = f"{np.mean(st['err']):.3f}" if st["err"] else "  -  "
            cells.append(f"{st['found']:>2}/{n} {err:>6} px {np.mean(st['ms']) if st['ms'] else 0:6.2f} ms")
        print(f"{lo:4.1f}-{hi:<4.1f} {np.mean(pxs) if pxs else 0:5.0f} " + " ".join(f"{c:>28}" for c in cells))
    for m in ats:
        print(f"CPU time {m} / padpose: {total[m] / max(total['padpose'], 1e-9):.2f}")
    if args.template:
        template_bench(args, cam, rng)
    return 0


def template_bench(args, cam, rng):
    """The H template pad through the pipeline, tracked (the last outline, 1 px off) and from the box, against the
    quadrant pad (paper_quarter) in a box on the same poses: CPU ms a frame and the ratios."""
    from padpose import _core
    from padpose.pipeline import Pipeline
    from padpose.sim.helipad import h_pad
    from padpose.sim.plane import PlaneCamera, PlaneScene
    from padpose.sim.render import pose_from_attitude
    from padpose.sim.sensor import SensorModel

    from padpose.eval.apriltag import AprilTagDetector

    pads = {"template": h_pad(), "quadrant": _core.pad_preset("paper_quarter")}
    at = AprilTagDetector(quad_decimate=2.0)
    cams = {k: PlaneCamera(cam, PlaneScene(p, seed=args.seed)) for k, p in pads.items()}
    pipes = {k: Pipeline(cam, p) for k, p in pads.items()}
    ms = {"template tracked": [], "template from box": [], "quadrant in box": [], "apriltag_d2 whole frame": []}
    found = {k: 0 for k in list(ms)[:3]}
    n = 0
    for _ in range(5 * args.per_bin):
        h = rng.uniform(1.2, 5.0)
        R, C = pose_from_attitude(h, rng.uniform(-0.2, 0.2) * h, rng.uniform(-0.15, 0.15) * h, rng.uniform(-3.1, 3.1),
                                  rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
        frames = {k: cams[k].capture(R, C, seed=int(rng.integers(1 << 30)), sensor=SensorModel()) for k in pads}
        if not all(t["visible"] for _, t in frames.values()):
            continue
        n += 1
        for name, (k, prior) in {"template tracked": ("template", True), "template from box": ("template", False),
                                 "quadrant in box": ("quadrant", False)}.items():
            img, t = frames[k]
            pr = (np.asarray(t["corners_px"]) + [1.0, -0.7]).tolist() if prior else None
            best = float("inf")
            for _r in range(args.repeat):
                c0 = time.process_time()
                res = pipes[k].process(img, box=t["bbox"], prior=pr)
                best = min(best, (time.process_time() - c0) * 1e3)
            ms[name].append(best)
            found[name] += bool(res.found)
        # A second peer whose code nobody here changes: AprilTag 3 (decimate 2) on the template's frame (no tag in
        # it: its whole quad search runs).
        grey = np.asarray(_core.to_gray(frames["template"][0]))
        best = float("inf")
        for _r in range(args.repeat):
            c0 = time.process_time()
            at.detect(grey)
            best = min(best, (time.process_time() - c0) * 1e3)
        ms["apriltag_d2 whole frame"].append(best)
    peer = np.mean(ms["quadrant in box"])
    peer2 = np.mean(ms["apriltag_d2 whole frame"])
    for name, v in ms.items():
        fnd = f"found {found[name]}/{n}, " if name in found else " " * (len(f"found {n}/{n}, "))
        print(f"{name:>23}: {fnd}{np.mean(v):6.2f} ms a frame (CPU, mean), "
              f"{np.mean(v) / peer:.2f}x the quadrant pad's corners + pose in a box, {np.mean(v) / peer2:.2f}x AprilTag 3")


if __name__ == "__main__":
    sys.exit(main())
