#!/usr/bin/env python3
"""The pipeline's detection stage on the detector's test renders: the bundled model alone (at its own
threshold) against the model's boxes scored >= MIN_SCORE verified by the corner stage (the best
`padpose.detect.CANDIDATES` boxes tried in turn, `padpose.pipeline.first_found`), as the flight loop,
`padpose demo`, `padpose bench` and `padpose estimate` use it.

    PYTHONPATH=build/python .venv/bin/python tools/eval_candidates.py [--min-score 0.946,0.6,0.4,0.3]
        [--cache out/renders] [--pad 300] [--free 1000] [--json]

Frames: the 300 pad renders (640x480, pads 10-320 px, test grounds, seed 777000) and 1000 pad-free renders
(seed 777001) of `tools/train_default_model.py`'s evaluation, read from its cache when present (else
rendered, a few minutes). Prints, per threshold: recall / F1 at IoU 0.5 by pad size (the detector's box
of the accepted candidate), pad-free frames with a candidate, false poses on them, and corner-stage
runs per pad-free frame.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Example: tools/eval_candidates.py --min-score 0.946,0.4 --free 200")
    ap.add_argument("--min-score", default="0.946,0.6,0.4,0.3", help="candidate thresholds, comma separated")
    ap.add_argument("--cache", default=str(ROOT / "out" / "renders"), help="render cache of train_default_model.py")
    ap.add_argument("--pad", type=int, default=300, help="pad renders (default 300)")
    ap.add_argument("--free", type=int, default=1000, help="pad-free renders (default 1000)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    try:
        thrs = sorted({float(v) for v in args.min_score.split(",")}, reverse=True)
    except ValueError:
        ap.error(f"--min-score: numbers separated by commas, not {args.min_score!r}")
    if not thrs or not all(0 < t <= 1 for t in thrs):
        ap.error("--min-score values must be in (0, 1]")

    from padpose import _core
    from padpose.detect import CANDIDATES, Detector, DetectorOptions
    from padpose.pipeline import estimate_frame, first_found
    from padpose.train.evaluate import by_size
    from padpose.train.progress import Progress
    from padpose.train.renders import RenderSpec
    from train_default_model import render_chunk

    _core.set_num_threads(1)
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    det = Detector(options=DetectorOptions(threads=1, score_threshold=min(thrs), max_detections=10))
    own = float(det.metadata.get("score_threshold", 0.3))
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    frames, _ = render_chunk(cache, "test", args.pad, 777000, RenderSpec(pad_px=(10, 320), empty=0.0), True)
    free, _ = render_chunk(cache, "test", args.free, 777001, RenderSpec(empty=1.0), True)

    def verified(img, dets, thr):
        cand = [d for d in dets if d.score >= thr][:CANDIDATES]
        res, k = first_found([d.box for d in cand], lambda b: estimate_frame(img, b, cam, pad))
        return (cand[k] if res is not None and res.found else None), len(cand) if res is None or not res.found else k + 1

    out = {"model_threshold": own, "candidates": CANDIDATES, "pad_frames": len(frames), "free_frames": len(free),
           "alone": None, "verified": {}}
    t0 = time.time()
    bar = Progress(len(frames) + len(free), "candidates")
    truths, alone = [], []
    preds = {t: [] for t in thrs}
    for img, box, _ in frames:
        dets = det.detect(img)
        truths.append(np.asarray(box)[None])
        alone.append(np.array([[d.x, d.y, d.w, d.h] for d in dets if d.score >= own]).reshape(-1, 4))
        for t in thrs:
            d, _n = verified(img, dets, t)
            preds[t].append(np.zeros((0, 4)) if d is None else np.array([[d.x, d.y, d.w, d.h]]))
        bar.update(1)
    ranges = ((16, 1e9), (12, 16), (10, 12))
    out["alone"] = by_size(alone, truths, ranges=ranges)
    fp = {t: 0 for t in thrs}
    with_box = {t: 0 for t in thrs}
    runs = {t: 0 for t in thrs}
    for img, _, _ in free:
        dets = det.detect(img)
        for t in thrs:
            with_box[t] += any(d.score >= t for d in dets)
            d, n = verified(img, dets, t)
            fp[t] += d is not None
            runs[t] += n
        bar.update(1)
    bar.close()
    for t in thrs:
        m = by_size(preds[t], truths, ranges=ranges)
        m["pad_free"] = {"frames": len(free), "with_candidate": with_box[t], "false_poses": fp[t],
                         "corner_runs_per_frame": runs[t] / max(1, len(free))}
        out["verified"][f"{t:g}"] = m
    out["seconds"] = round(time.time() - t0, 1)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{len(frames)} pad renders, {len(free)} pad-free renders (640x480, test grounds); IoU 0.5; "
          f"model threshold {own:g}; best {CANDIDATES} candidates verified by the corner stage; {out['seconds']} s")
    print()
    print("| detection | >= 16 px recall | >= 16 px F1 | 12-16 px recall | 10-12 px recall | pad-free frames: "
          "candidate / false pose | corner runs / pad-free frame |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    a = out["alone"]
    print(f"| model alone, score >= {own:g} | {a['>=16px']['recall']:.3f} | {a['>=16px']['f1']:.3f} | "
          f"{a['12-16px']['recall']:.3f} | {a['10-12px']['recall']:.3f} | - | - |")
    for t in thrs:
        m = out["verified"][f"{t:g}"]
        pf = m["pad_free"]
        print(f"| score >= {t:g} + corner stage | {m['>=16px']['recall']:.3f} | {m['>=16px']['f1']:.3f} | "
              f"{m['12-16px']['recall']:.3f} | {m['10-12px']['recall']:.3f} | {pf['with_candidate']} / "
              f"{pf['false_poses']} | {pf['corner_runs_per_frame']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
