"""``padpose train``: the learning phase (train on YOLO-labelled images and/or simulator renders,
export ONNX) and ``--evaluate`` (the paper's Table 2 on the val folder)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from padpose.train import DISTRACTOR_KINDS


DESCRIPTION = ("Train the project's small detector from scratch on your pad's labelled images (DATA.yaml names "
               "train and val folders in the YOLO layout, images/ beside labels/; val: another video or scene, "
               "never frames of a training video) and/or simulator renders of the default quadrant pad, then "
               "export ONNX with a loss curve and the recommended score threshold in its metadata. The defaults "
               "mine hard negatives from pad-free windows of the training images (and DATA.yaml's negatives:), "
               "paste the pads onto other grounds, and choose the threshold on the val split. With --evaluate, "
               "print the paper's Table 2 for the test folder (else val), per video/folder, with the false "
               "positives on pad-free frames. Needs PyTorch: pip install 'padpose[train]'.")


#: The default schedule: this many optimiser steps (warm-up, then cosine to zero), so that the result
#: does not depend on the machine's load and `padpose train` with its defaults, data loading, mining
#: and the threshold included, fits 20 minutes on 2 idle cores (the batches are built on the second).
DEFAULT_STEPS = 3000

#: The threshold is set clear of at least this many pad-free val frames: none of 3000 passing it bounds
#: the rate at <= 1 per 1000 with 95 % confidence (the rule of three), which fewer frames cannot show.
THRESHOLD_PAD_FREE_FRAMES = 3000


#: The share of training images and negatives that get a distractor: on the helipad check's held-out video,
#: three seeds each, 0.25 met both detector targets on two (0.5 on one); see the README's learning phase.
DEFAULT_DISTRACT = 0.25

#: The distractor kinds `padpose train` draws by default (all of them).
DEFAULT_DISTRACT_KINDS = DISTRACTOR_KINDS


def register(subparsers) -> None:
    import argparse
    import textwrap

    from .cli import bounded

    p = subparsers.add_parser(
        "train", help="train a pad detector (PyTorch) and export ONNX, or evaluate one (Table 2)",
        description=textwrap.fill(DESCRIPTION, 78),
        epilog="Example: padpose train --data pads.yaml --out my_pad.onnx\n"
               "         padpose train --renders 2000 --out sim_pad.onnx\n"
               "         padpose train --evaluate my_pad.onnx --data pads.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None,
                   help="DATA.yaml with train: and val: folders (YOLO layout; val: another video or scene, never "
                        "frames of a training video), optional test: (what --evaluate reports) and negatives: "
                        "(pad-free images)")
    p.add_argument("--out", default=None, help="the ONNX model to write (a loss curve PNG is written beside it)")
    p.add_argument("--evaluate", default=None, metavar="MODEL.onnx",
                   help="evaluate this model on the test folder (else the val folder)")
    p.add_argument("--steps", type=bounded(int, 1, 10000000), default=DEFAULT_STEPS,
                   help=f"optimiser steps, the learning-rate schedule's length (default {DEFAULT_STEPS})")
    p.add_argument("--epochs", type=bounded(int, 1, 10000), default=None,
                   help="passes over the training images instead of --steps, 1 to 10000 (default: --steps)")
    p.add_argument("--time-limit", type=bounded(float, 0, 1e6), default=0.0, metavar="S",
                   help="also stop after S seconds of training, the learning-rate schedule following whichever of "
                        "the steps and the clock ends first (the result then depends on the machine's load); "
                        "0: no limit (default 0)")
    p.add_argument("--imgsz", default="320x256", help="network input WxH or width (default 320x256)")
    p.add_argument("--renders", type=bounded(int, 0, 1000000), default=0,
                   help="simulator renders of the default pad to mix in (default 0; a tenth as many more for val)")
    p.add_argument("--batch", type=bounded(int, 2, 4096), default=16, help="images per optimiser step, 2 to 4096 (default 16)")
    p.add_argument("--lr", type=bounded(float, 0, 10, lo_open=True), default=4e-3, help="peak learning rate (default 0.004)")
    p.add_argument("--seed", type=int, default=0, help="seed of the weights, the augmentation and the renders (default 0)")
    p.add_argument("--threads", type=bounded(int, 1, 256), default=1,
                   help="torch CPU threads, 1 to 256 (default 1: on a busy machine more threads are slower)")
    p.add_argument("--crop", default="none", help="train on crops WxH of the canvas, or 'none': whole canvases (default none)")
    p.add_argument("--zoom", default="0.5,3", metavar="LO,HI",
                   help="zoom range of the augmentation, log-uniform (default 0.5,3: the training pads from half to "
                        "three times their size, as a descent brings the pad closer)")
    p.add_argument("--context", type=bounded(int, 0, 4), default=1,
                   help="extra 3x3 convolutions at stride 32, 0 to 4 (default 1; each one widens what an output "
                        "cell sees by 64 px: 207 px of the input with none, 271 with one)")
    p.add_argument("--no-flip", action="store_true", help="no mirror images (for a chiral pad)")
    p.add_argument("--negatives", action="append", default=[], metavar="FOLDER",
                   help="pad-free images to mine negatives from (repeatable; adds to DATA.yaml's negatives:)")
    p.add_argument("--neg-fraction", type=bounded(float, 0, 0.9), default=0.25,
                   help="share of each batch drawn from the pad-free windows, hardest first (default 0.25; 0: off)")
    p.add_argument("--bg-crops", type=bounded(int, 0, 100), default=8,
                   help="pad-free windows cut from each training image for the negatives (default 8)")
    p.add_argument("--paste", type=bounded(float, 0, 1), default=0.5,
                   help="probability that a training image gets a pad pasted onto it at another place and scale "
                        "(default 0.5; 0: off)")
    p.add_argument("--distract", type=bounded(float, 0, 1), default=DEFAULT_DISTRACT,
                   help="probability that a training image or negative gets a distractor pasted onto it as background: "
                        "a pad-like thing that is not the pad (a sheet of paper, a circle, a holed disk, a letter or "
                        "sign other than an H, alone, in a circle or on a dark polygon, a checkerboard, slats, text); "
                        f"half as many pad-free windows again carry one in the mined pool (default {DEFAULT_DISTRACT:g}; 0: off)")
    p.add_argument("--distract-kinds", default=",".join(DEFAULT_DISTRACT_KINDS), metavar="KIND,...",
                   help="the distractor kinds to draw, comma-separated, of " + ", ".join(DISTRACTOR_KINDS) +
                        f" (default {','.join(DEFAULT_DISTRACT_KINDS)})")
    p.add_argument("--pad-free-crops", type=bounded(int, 0, 100), default=12,
                   help="pad-free windows per test image for --evaluate's false-positive rate (default 12); the "
                        "threshold takes at least this many per val image, and more (up to 100) for about "
                        f"{THRESHOLD_PAD_FREE_FRAMES} pad-free val frames")
    p.add_argument("--score", type=bounded(float, 0, 1), default=None,
                   help="score threshold for --evaluate (default: the model's own recommendation)")
    p.add_argument("--verbose", action="store_true", help="log each epoch's losses and each mining round")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _evaluate(args) -> int:
    from padpose.cli import UsageError
    from padpose.detect import Detector, DetectorOptions, ModelError
    from padpose.train.dataset import group_key, load_data_yaml, load_samples
    from padpose.train.evaluate import (false_positives, format_groups, format_table2, pad_free_frames, per_group,
                                        predict_boxes, table2)

    if not args.data:
        raise UsageError("--evaluate needs --data DATA.yaml (its test folder, else its val folder, is evaluated)")
    try:
        data = load_data_yaml(args.data)
        split = "test" if data["test"] else "val"
        samples = [s for src in data[split] for s in load_samples(src)]
    except (FileNotFoundError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if not samples:
        raise UsageError(f"{args.data}: the {split} folder has no images")
    opt = DetectorOptions()
    if args.score is not None:
        opt.score_threshold = args.score
    try:
        det = Detector(args.evaluate, opt)
    except ModelError as exc:
        raise UsageError(str(exc)) from None
    preds = predict_boxes(det, [s.image_path for s in samples])
    truths = [s.boxes for s in samples]
    rows = table2(preds, truths)
    groups = per_group(preds, truths, [group_key(s.image_path) for s in samples])
    # pad-free frames: the split's images without labels and windows of every image clear of its pads
    free = pad_free_frames(samples, args.pad_free_crops, seed=12345)
    nfp, nfree = false_positives(det, free)
    pad_free = {"frames": nfree, "fp": nfp, "fp_per_1000": round(1000.0 * nfp / nfree, 2) if nfree else None,
                "windows_per_image": args.pad_free_crops}
    thr = det.options.score_threshold
    if args.json:
        print(json.dumps({"model": args.evaluate, "split": split, "images": len(samples), "score_threshold": thr,
                          "table2": [r.as_dict() for r in rows], "groups": groups, "pad_free": pad_free}))
    else:
        print(format_table2(rows, f"Table 2: {args.evaluate} on {len(samples)} {split} images (score >= {thr:.2f})"))
        print(format_groups(groups))
        if nfree:
            print(f"pad-free frames: {nfp} false positives in {nfree} ({pad_free['fp_per_1000']:.2f} per 1000; the "
                  f"{split} images without labels and {args.pad_free_crops} windows of each image clear of its pads)")
    return 0


def _xywh(xyxy_edges):
    """Canvas boxes (x1 y1 x2 y2 pixel edges) -> x y w h in the project's pixel convention."""
    import numpy as np

    b = np.asarray(xyxy_edges, float).reshape(-1, 4)
    return np.stack([b[:, 0] - 0.5, b[:, 1] - 0.5, b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], axis=1)


def _negatives(samples, size, per_image: int, seed: int):
    """Pad-free canvases for hard-negative mining: windows of the training images clear of their pads,
    and the pad-free images whole and windowed, letterboxed to the network size."""
    import numpy as np
    import padpose

    from padpose.train.mining import background_crops

    rng = np.random.default_rng(seed)
    out = []
    for s in samples:
        img = padpose.imread(str(s.image_path))
        crops = background_crops(img, s.boxes, rng, per_image)
        if not len(s.boxes):
            crops.append(img)
        for c in crops:
            out.append(np.asarray(padpose.letterbox(c, size[0], size[1])[0]))
    return out


def threshold_windows(n_images: int, pad_free_crops: int, frames: int = THRESHOLD_PAD_FREE_FRAMES) -> int:
    """Pad-free windows per val image for the threshold: ``pad_free_crops``, or more (up to 100) so
    that the val images give about ``frames`` pad-free frames."""
    need = -(-frames // max(1, n_images))
    return int(min(100, max(pad_free_crops, need)))


def _choose_threshold(det, val, pad_free_crops: int, seed: int) -> dict:
    """The score threshold, on held-out frames: the best F1 at IoU 0.5 on the val pads, raised when
    needed to just above the best score on the val split's pad-free frames (about
    THRESHOLD_PAD_FREE_FRAMES of them: ``threshold_windows`` per image)."""
    from padpose.train.evaluate import pad_free_frames, pick_threshold, threshold_above_pad_free

    labelled = [s for s in val if len(s.boxes)]
    t_f1, f1 = pick_threshold(det, [s.image_path for s in labelled], [s.boxes for s in labelled]) if labelled else (0.3, float("nan"))
    free = pad_free_frames(val, threshold_windows(len(val), pad_free_crops), seed=seed)
    t_free, worst = threshold_above_pad_free(det, free) if free else (0.3, 0.0)
    return {"score_threshold": max(t_f1, t_free), "best_f1_threshold": t_f1, "val_f1": f1,
            "pad_free_threshold": t_free, "pad_free_best_score": worst, "pad_free_frames": len(free)}


def run(args) -> int:
    from padpose.cli import UsageError

    if args.evaluate:
        return _evaluate(args)
    if not args.out:
        raise UsageError("--out MODEL.onnx is required (or --evaluate MODEL.onnx)")
    if not args.data and args.renders <= 0:
        raise UsageError("give --data DATA.yaml and/or --renders N")
    try:
        from padpose.train import require_torch

        require_torch()
    except ImportError as exc:
        raise UsageError(str(exc)) from None
    from padpose.train.augment import AugmentOptions
    from padpose.train.dataset import load_data_yaml, load_samples
    from padpose.train.loop import TrainConfig, items_from_samples, parse_imgsz, save_outputs, train

    try:
        size = parse_imgsz(args.imgsz)
    except ValueError:
        raise UsageError(f"--imgsz {args.imgsz!r}: expected WxH or a width") from None
    try:
        crop = None if str(args.crop).lower() == "none" else parse_imgsz(args.crop)
    except ValueError:
        raise UsageError(f"--crop {args.crop!r}: expected WxH or none") from None
    try:
        zoom = tuple(float(v) for v in str(args.zoom).split(","))
        if len(zoom) != 2 or not 0.05 <= zoom[0] <= zoom[1] <= 20:
            raise ValueError
    except ValueError:
        raise UsageError(f"--zoom {args.zoom!r}: expected LO,HI with 0.05 <= LO <= HI <= 20") from None
    if max(size) > 2048:
        raise UsageError(f"--imgsz {args.imgsz!r}: at most 2048 px a side")
    if crop and (crop[0] > size[0] or crop[1] > size[1]):
        crop = None
    kinds = tuple(k.strip() for k in str(args.distract_kinds).split(",") if k.strip())
    bad = [k for k in kinds if k not in DISTRACTOR_KINDS]
    if bad or not kinds:
        raise UsageError(f"--distract-kinds {args.distract_kinds!r}: expected some of {','.join(DISTRACTOR_KINDS)}")
    cfg = TrainConfig(input_size=size, epochs=args.epochs or 1, steps=None if args.epochs else args.steps,
                      batch=args.batch, lr=args.lr, seed=args.seed, crop=crop,
                      threads=args.threads, time_limit_s=args.time_limit or None, neg_fraction=args.neg_fraction,
                      paste_p=args.paste, distract_p=args.distract, distract_kinds=kinds, context=args.context,
                      augment=AugmentOptions(hflip=0.0 if args.no_flip else 0.5, scale=zoom))
    train_items, val_items, val_samples, negatives = [], [], [], []
    if args.data:
        try:
            data = load_data_yaml(args.data)
            train_samples = [s for src in data["train"] for s in load_samples(src)]
            val_samples = [s for src in data["val"] for s in load_samples(src)]
            neg_samples = [s for src in data["negatives"] + [Path(p) for p in args.negatives] for s in load_samples(src)]
        except (FileNotFoundError, ValueError) as exc:
            raise UsageError(str(exc)) from None
        if any(len(s.boxes) for s in neg_samples):
            raise UsageError(f"{args.data}: negatives must be pad-free, but some have labels")
        train_items = items_from_samples(train_samples, size)
        val_items = items_from_samples(val_samples, size)
        if cfg.neg_fraction > 0:
            negatives = _negatives(train_samples + neg_samples, size, args.bg_crops, args.seed)
    if args.renders > 0:
        from padpose.train.renders import render_items

        n_val = max(1, args.renders // 10)
        train_items += render_items(args.renders, size, seed=args.seed * 1000 + 1)
        val_items += render_items(n_val, size, seed=args.seed * 1000 + 2)
    if not train_items:
        raise UsageError(f"{args.data}: the train folder has no images")
    print(f"padpose train: {len(train_items)} training images, {len(negatives)} pad-free windows, {len(val_items)} val "
          f"images at {size[0]}x{size[1]}", file=sys.stderr)
    net, hist = train(train_items, val_items, cfg, negatives=negatives,
                      log=(lambda m: print("\n" + m, file=sys.stderr)) if args.verbose else None)
    files = save_outputs(net, hist, args.out, cfg)
    from padpose.detect import Detector

    if any(len(s.boxes) for s in val_samples):
        pick = _choose_threshold(Detector(files["model"]), val_samples, args.pad_free_crops, args.seed + 7)
        where = f"{len(val_samples)} val images, {pick['pad_free_frames']} pad-free val frames"
    else:
        # no held-out frames: the training images (an optimistic threshold), as the renders-only run does
        from padpose.train.evaluate import pick_threshold

        thr, f1 = pick_threshold(Detector(files["model"]), [it.image for it in train_items],
                                 [_xywh(it.boxes) for it in train_items])
        pick = {"score_threshold": thr, "best_f1_threshold": thr, "val_f1": f1, "on": "training images"}
        where = "the training images: no val images with pads (give DATA.yaml a val: folder of another video)"
    thr = pick["score_threshold"]
    meta = {"score_threshold": f"{thr:.2f}", "threshold_rule": json.dumps(pick)}
    files = save_outputs(net, hist, args.out, cfg, meta)
    print(f"padpose train: score threshold {thr:.2f} on {where} (best F1 {pick['val_f1']:.3f} at "
          f"{pick['best_f1_threshold']:.2f}" + (f"; pad-free best score {pick['pad_free_best_score']:.3f}"
                                                  if "pad_free_best_score" in pick else "") + ")", file=sys.stderr)
    summary = {"model": files["model"], "loss_png": files["loss_png"], "train_seconds": hist["train_seconds"],
               "train_cpu_seconds": hist["train_cpu_seconds"], "steps": hist["steps"], "final_train_loss": hist["train_loss"][-1],
               "final_val_loss": hist["val_loss"][-1], **pick}
    print(json.dumps(summary) if args.json else
          f"wrote {files['model']} ({hist['train_seconds']} s of training, {hist['steps']} steps; loss curve "
          f"{files['loss_png']})")
    return 0
