#!/usr/bin/env python3
"""Train the bundled detector for the default quadrant pad, from scratch, on simulator renders.

    python tools/train_default_model.py --out python/padpose/models/padpose_quadrant.onnx

Steps: render training frames (640x480, in cached .npz chunks of 800 so a retrain skips it),
train the small PadNet on 192x160 crops of the 320x256 letterboxed canvas (``--stem s4``: 384x320
crops of the full 640x512 canvas), for ``--epochs`` x ``--steps-per-epoch`` steps or until
``--time-limit`` seconds (the cosine schedule follows whichever ends first), pick the score
threshold on validation renders (just above the best score on 1000+ pad-free ones),
export ONNX, then evaluate on fresh 640x480 renders with seeds and ground photos it never saw
(F1 at IoU 0.5 for pads >= 16 px, recall for 12-16 px, false positives per 1000 pad-free frames,
test renders cached too) and write the numbers to MODEL.metrics.json for the model card.

It also proves the training tools on the real helipad photos with --helipad OUT_DIR (train on
one part, split by scene/video, Table 2 on the rest).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _load_chunk(path: Path, n: int, seed: int):
    """The frames of a cached chunk written by ``render_chunk``, or None when it is missing or stale."""
    if not path.is_file():
        return None
    z = np.load(path, allow_pickle=False)
    if int(z["n"]) != n or int(z["seed"]) != seed:
        return None
    images, boxes, corners = z["images"], z["boxes"], z["corners"]  # read each array once
    return [(images[i], None if np.isnan(boxes[i, 0]) else boxes[i], None if np.isnan(boxes[i, 0])
             else corners[i]) for i in range(n)]


# Bumped whenever the renders or their truth change, so a stale cache is never reused. v2: truth
# boxes no longer include pads past the distortion fold (``padpose.sim.render.max_radius2``);
# about 6 % of v1's pad frames had a box where no pad was drawn.
RENDER_VERSION = "v2"


def render_chunk(cache: Path, split: str, n: int, seed: int, spec, full_size: bool):
    """One cached chunk of renders (``cache/{split}_{full|half}_{RENDER_VERSION}_{n}_{seed}.npz``):
    ([(image, box or None, corners or None), ...], seconds spent rendering: 0 from the cache). The
    only writer of the cache; chunks let two processes render in parallel."""
    from padpose.train.renders import render_frames

    path = cache / f"{split}_{'full' if full_size else 'half'}_{RENDER_VERSION}_{n}_{seed}.npz"
    frames = _load_chunk(path, n, seed)
    if frames is not None:
        return frames, 0.0
    t0 = time.monotonic()
    frames = render_frames(n, seed, split, spec, full_size=full_size, progress=True)
    dt = time.monotonic() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, images=np.stack([f[0] for f in frames]),
             boxes=np.array([f[1] if f[1] is not None else np.full(4, np.nan) for f in frames]),
             corners=np.array([f[2] if f[2] is not None else np.full((4, 2), np.nan) for f in frames]), n=n, seed=seed)
    return frames, dt


def _items(frames, size):
    from padpose.train.loop import item_from_image

    out = []
    for k, (img, box, corners) in enumerate(frames):
        if box is None:
            out.append(item_from_image(img, np.zeros((0, 4)), size, None, f"r{k}"))
        else:
            out.append(item_from_image(img, box[None], size, corners[None], f"r{k}"))
    return out


def evaluate_renders(det, n_pad: int, n_free: int, seed: int, cache: Path | None = None) -> dict:
    """Metrics on fresh 640x480 test renders (cached under ``cache`` when given)."""
    from padpose.train.evaluate import by_size, predict_boxes, table2
    from padpose.train.renders import RenderSpec, render_frames

    if cache is not None:
        frames, _ = render_chunk(cache, "test", n_pad, seed, RenderSpec(pad_px=(10, 320), empty=0.0), True)
        free, _ = render_chunk(cache, "test", n_free, seed + 1, RenderSpec(empty=1.0), True)
    else:
        frames = render_frames(n_pad, seed, "test", RenderSpec(pad_px=(10, 320), empty=0.0), full_size=True,
                               progress=True)
        free = render_frames(n_free, seed + 1, "test", RenderSpec(empty=1.0), full_size=True, progress=True)
    preds = predict_boxes(det, [f[0] for f in frames])
    truths = [f[1][None] for f in frames]
    m = by_size(preds, truths, ranges=((16, 1e9), (12, 16), (10, 12)))
    pf = predict_boxes(det, [f[0] for f in free])
    nfp = int(sum(len(p) for p in pf))
    m["pad_free"] = {"frames": n_free, "fp": nfp, "fp_per_1000": 1000.0 * nfp / max(1, n_free),
                     "note": "rendered at 640x480"}
    m["table2_all"] = [r.as_dict() for r in table2(preds, truths)]
    return m


def helipad_split(out_dir: Path) -> Path:
    """Writes the scene/video split of the real helipad photos as image lists + DATA.yaml.

    helipad-photos is one walk around a room (img_001..229 in order): train on img_001-160, test on
    img_161-229 (the last part of the walk, another corner of the room). helipad-frames holds two
    hand-held videos: train on 20190926_125848, test on 20190926_125935.
    """
    from padpose.train.renders import data_dir

    d = data_dir()
    if d is None:
        raise SystemExit("train_default_model: ../shared/data not found (set PADPOSE_DATA)")
    photos = sorted((d / "helipad-photos" / "images").glob("img_*.jpg"))
    frames = sorted((d / "helipad-frames" / "images").glob("*.jpg"))
    train = [p for p in photos if int(p.stem[4:]) <= 160] + [p for p in frames if "_125848_" in p.name]
    val = [p for p in photos if int(p.stem[4:]) > 160] + [p for p in frames if "_125935_" in p.name]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "train.txt").write_text("".join(f"{p}\n" for p in train))
    (out_dir / "val.txt").write_text("".join(f"{p}\n" for p in val))
    y = out_dir / "data.yaml"
    y.write_text("# scene/video split of ../shared/data helipad-photos + helipad-frames\n"
                 "train: train.txt\nval: val.txt\nnames: [helipad]\n")
    return y


def run_helipad(out_dir: Path, epochs: int, steps: int, seed: int, time_limit: float | None = None,
                batch: int = 32, whole: bool = False, iou_ignore: float = 0.6, ignore_cut: bool = True) -> dict:
    """Train on the real helipad photos' training part, Table 2 on the part it never saw."""
    from padpose.detect import Detector
    from padpose.train.dataset import load_data_yaml, load_samples
    from padpose.train.evaluate import format_table2, pick_threshold, predict_boxes, table2
    from padpose.train.loop import TrainConfig, items_from_samples, save_outputs, train

    y = helipad_split(out_dir)
    data = load_data_yaml(y)
    size = (320, 256)
    tr = [s for src in data["train"] for s in load_samples(src)]
    va = [s for src in data["val"] for s in load_samples(src)]
    # whole: train on the whole 320x256 canvas instead of 192x160 crops (the videos' pads fill half
    # the frame and touch its edge; a crop cuts them and teaches them as background)
    cfg = TrainConfig(input_size=size, epochs=epochs, min_steps_per_epoch=steps, seed=seed, time_limit_s=time_limit,
                      batch=batch, crop=None if whole else (192, 160), iou_ignore=iou_ignore, ignore_cut=ignore_cut)
    net, hist = train(items_from_samples(tr, size), items_from_samples(va, size), cfg)
    model = out_dir / "helipad.onnx"
    meta = {"data": "helipad-photos img_001-160 + helipad-frames 125848"}
    save_outputs(net, hist, model, cfg, meta)
    thr, _ = pick_threshold(Detector(model), [s.image_path for s in tr], [s.boxes for s in tr])
    save_outputs(net, hist, model, cfg, {**meta, "score_threshold": f"{thr:.2f}"})
    det = Detector(model)
    rows = table2(predict_boxes(det, [s.image_path for s in va]), [s.boxes for s in va])
    print(format_table2(rows, f"Table 2: {len(va)} held-out real images (helipad-photos img_161-229, "
                              "helipad-frames 125935)"))
    res = {"train_images": len(tr), "val_images": len(va), "train_seconds": hist["train_seconds"],
           "steps": hist["steps"], "score_threshold": det.options.score_threshold,
           "table2": [r.as_dict() for r in rows],
           "command": f"python tools/train_default_model.py --helipad {out_dir} --epochs {epochs} "
                      f"--steps-per-epoch {steps} --batch {batch}" + (f" --time-limit {time_limit:g}" if time_limit else "")
                      + (f" --seed {seed}" if seed else "")
                      + (" --whole" if whole else "") + (f" --iou-ignore {iou_ignore:g}" if iou_ignore != 0.6 else "")
                      + ("" if ignore_cut else " --no-ignore-cut")}
    (out_dir / "table2.json").write_text(json.dumps(res, indent=1) + "\n")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="python/padpose/models/padpose_quadrant.onnx")
    ap.add_argument("--cache", default="out/renders", help="folder for the cached training renders")
    ap.add_argument("--renders", type=int, default=3200)
    ap.add_argument("--val-renders", type=int, default=200)
    ap.add_argument("--val-free", type=int, default=1000,
                    help="pad-free validation renders (training grounds) the score threshold is set on")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--steps-per-epoch", type=int, default=50)
    ap.add_argument("--eval-pad", type=int, default=300, help="fresh 640x480 test renders with a pad")
    ap.add_argument("--eval-free", type=int, default=1000, help="fresh pad-free test renders")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stem", choices=("s2", "s4"), default="s2",
                    help="s2: 320x256 input (default, the bundled model); s4: full-resolution 640x512 input with a "
                         "stride-4 first conv (experimental: not trained to the end here, see the model card)")
    ap.add_argument("--time-limit", type=float, default=None, metavar="S",
                    help="wall-clock training budget in seconds (the learning-rate schedule follows it)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--batch", type=int, default=32, help="crops per step")
    ap.add_argument("--whole", action="store_true", help="--helipad: train on whole canvases, not crops")
    ap.add_argument("--iou-ignore", type=float, default=0.6,
                    help="cells whose box fits a pad at this IoU are not background (1: off)")
    ap.add_argument("--no-ignore-cut", action="store_true",
                    help="teach pads the crop cuts as background (the old loss)")
    ap.add_argument("--skip-train", action="store_true", help="only evaluate the model at --out")
    ap.add_argument("--helipad", default=None, metavar="OUT_DIR",
                    help="instead: train on the real helipad photos (scene split), Table 2 on the rest")
    args = ap.parse_args(argv)
    if args.helipad:
        run_helipad(Path(args.helipad), args.epochs, args.steps_per_epoch, args.seed, args.time_limit, args.batch,
                    args.whole, args.iou_ignore, not args.no_ignore_cut)
        return 0

    import padpose
    from padpose.detect import Detector
    from padpose.train.augment import AugmentOptions
    from padpose.train.evaluate import threshold_above_pad_free
    from padpose.train.loop import TrainConfig, save_outputs, train
    from padpose.train.renders import RenderSpec

    out = Path(args.out)
    full = args.stem == "s4"
    size = (640, 512) if full else (320, 256)
    crop = (384, 320) if full else (192, 160)
    cache = Path(args.cache)
    info: dict = {"padpose": padpose.__version__}
    if not args.skip_train:
        # 640x480 renders (pads 9-480 px, 20 % pad-free), in chunks of 800; the half-resolution
        # model sees them through the same letterbox as at run time.
        spec = RenderSpec(pad_px=(9, 480), empty=0.2)
        tr, dt_tr = [], 0.0
        for k in range((args.renders + 799) // 800):
            n = min(800, args.renders - 800 * k)
            f, dt = render_chunk(cache, "train", n, 1000 + args.seed + 100 * k, spec, True)
            tr += f
            dt_tr += dt
        va, dt_va = render_chunk(cache, "train", args.val_renders, 2000 + args.seed,
                                 RenderSpec(pad_px=(9, 480), empty=0.3), True)
        info["render_seconds"] = round(dt_tr + dt_va, 1)
        # Renders already vary pose, size and sensor effects; augmentation adds rotation, zoom and colour.
        aug = AugmentOptions(rotate_deg=180, scale=(0.7, 1.4), shift=0.2, hflip=0.0, blur_p=0.15, motion_p=0.1,
                             noise=0.02)
        cfg = TrainConfig(input_size=size, epochs=args.epochs, batch=args.batch, lr=4e-3, crop=crop, stem=args.stem,
                          min_steps_per_epoch=args.steps_per_epoch, seed=args.seed, augment=aug,
                          time_limit_s=args.time_limit, threads=args.threads, iou_ignore=args.iou_ignore,
                          ignore_cut=not args.no_ignore_cut)
        val_items = _items(va, size)
        net, hist = train(_items(tr, size), val_items[:100], cfg, log=lambda s: print(s, file=sys.stderr))
        del tr, val_items
        info["train_seconds"] = hist["train_seconds"]
        info["train_steps"] = hist["steps"]
        data = f"{args.renders} padpose.sim 640x480 renders (train grounds)"
        save_outputs(net, hist, out, cfg, {"data": data})
        det = Detector(out, threads=1)
        # pad-free frames on training grounds, new seeds: the threshold is set on these
        vfree, dt_vf = render_chunk(cache, "train", args.val_free, 2500 + args.seed, RenderSpec(empty=1.0), True)
        info["render_seconds"] = round(info["render_seconds"] + dt_vf, 1)
        thr, _ = threshold_above_pad_free(det, [f[0] for f in va + vfree if f[1] is None])
        info["threshold_frames"] = sum(1 for f in va + vfree if f[1] is None)
        save_outputs(net, hist, out, cfg, {"score_threshold": f"{thr:.3f}", "data": data})
        info["score_threshold"] = thr
    det = Detector(out, threads=1)
    info["metrics"] = evaluate_renders(det, args.eval_pad, args.eval_free, 777000 + args.seed, cache)
    info["command"] = "python tools/train_default_model.py " + " ".join(argv if argv is not None else sys.argv[1:])
    mpath = out.with_suffix(".metrics.json")
    if args.skip_train and mpath.is_file():
        old = json.loads(mpath.read_text())
        old.update({k: v for k, v in info.items()})
        info = old
    mpath.write_text(json.dumps(info, indent=1) + "\n")
    print(json.dumps(info["metrics"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
