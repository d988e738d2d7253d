"""``padpose train``: the learning phase (train on YOLO-labelled images and/or simulator renders,
export ONNX) and ``--evaluate`` (the paper's Table 2 on the val folder)."""
from __future__ import annotations

import json
import sys


DESCRIPTION = ("Train the project's small detector from scratch on your pad's labelled images (DATA.yaml names "
               "train and val folders in the YOLO layout, images/ beside labels/) and/or simulator renders of the "
               "default quadrant pad, then export ONNX with a loss curve and the recommended score threshold in "
               "its metadata. With --evaluate, print the paper's Table 2 for the val folder. Needs PyTorch: "
               "pip install 'padpose[train]'.")


def register(subparsers) -> None:
    import argparse
    import textwrap

    from .cli import bounded

    p = subparsers.add_parser(
        "train", help="train a pad detector (PyTorch) and export ONNX, or evaluate one (Table 2)",
        description=textwrap.fill(DESCRIPTION, 78),
        epilog="Example: padpose train --data pads.yaml --out my_pad.onnx --epochs 40\n"
               "         padpose train --renders 2000 --out sim_pad.onnx\n"
               "         padpose train --evaluate my_pad.onnx --data pads.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None, help="DATA.yaml with train: and val: folders (YOLO layout)")
    p.add_argument("--out", default=None, help="the ONNX model to write (a loss curve PNG is written beside it)")
    p.add_argument("--evaluate", default=None, metavar="MODEL.onnx", help="evaluate this model on the val folder")
    p.add_argument("--epochs", type=bounded(int, 1, 10000), default=30, help="passes over the training images, 1 to 10000 (default 30)")
    p.add_argument("--imgsz", default="320x256", help="network input WxH or width (default 320x256)")
    p.add_argument("--renders", type=bounded(int, 0, 1000000), default=0,
                   help="simulator renders of the default pad to mix in (default 0; a tenth as many more for val)")
    p.add_argument("--batch", type=bounded(int, 1, 4096), default=32, help="images per optimiser step, 1 to 4096 (default 32)")
    p.add_argument("--lr", type=bounded(float, 0, 10, lo_open=True), default=4e-3, help="peak learning rate (default 0.004)")
    p.add_argument("--seed", type=int, default=0, help="seed of the weights, the augmentation and the renders (default 0)")
    p.add_argument("--threads", type=bounded(int, 1, 256), default=1, help="torch CPU threads, 1 to 256 (default 1)")
    p.add_argument("--crop", default="192x160", help="train on crops WxH of the canvas, or 'none' (default 192x160)")
    p.add_argument("--no-flip", action="store_true", help="no mirror images (for a chiral pad)")
    p.add_argument("--score", type=bounded(float, 0, 1), default=None,
                   help="score threshold for --evaluate (default: the model's own recommendation)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _evaluate(args) -> int:
    from padpose.cli import UsageError
    from padpose.detect import Detector, DetectorOptions, ModelError
    from padpose.train.dataset import load_data_yaml, load_samples
    from padpose.train.evaluate import format_table2, predict_boxes, table2

    if not args.data:
        raise UsageError("--evaluate needs --data DATA.yaml (its val folder is evaluated)")
    try:
        data = load_data_yaml(args.data)
        samples = [s for src in data["val"] for s in load_samples(src)]
    except (FileNotFoundError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if not samples:
        raise UsageError(f"{args.data}: the val folder has no images")
    opt = DetectorOptions()
    if args.score is not None:
        opt.score_threshold = args.score
    try:
        det = Detector(args.evaluate, opt)
    except ModelError as exc:
        raise UsageError(str(exc)) from None
    preds = predict_boxes(det, [s.image_path for s in samples])
    rows = table2(preds, [s.boxes for s in samples])
    if args.json:
        print(json.dumps({"model": args.evaluate, "images": len(samples), "table2": [r.as_dict() for r in rows]}))
    else:
        print(format_table2(rows, f"Table 2: {args.evaluate} on {len(samples)} val images"))
    return 0


def _xywh(xyxy_edges):
    """Canvas boxes (x1 y1 x2 y2 pixel edges) -> x y w h in the project's pixel convention."""
    import numpy as np

    b = np.asarray(xyxy_edges, float).reshape(-1, 4)
    return np.stack([b[:, 0] - 0.5, b[:, 1] - 0.5, b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], axis=1)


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
    if max(size) > 2048:
        raise UsageError(f"--imgsz {args.imgsz!r}: at most 2048 px a side")
    if crop and (crop[0] > size[0] or crop[1] > size[1]):
        crop = None
    cfg = TrainConfig(input_size=size, epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed, crop=crop,
                      threads=args.threads, augment=AugmentOptions(hflip=0.0 if args.no_flip else 0.5))
    train_items, val_items = [], []
    if args.data:
        try:
            data = load_data_yaml(args.data)
            train_items = items_from_samples([s for src in data["train"] for s in load_samples(src)], size)
            val_items = items_from_samples([s for src in data["val"] for s in load_samples(src)], size)
        except (FileNotFoundError, ValueError) as exc:
            raise UsageError(str(exc)) from None
    if args.renders > 0:
        from padpose.train.renders import render_items

        n_val = max(1, args.renders // 10)
        train_items += render_items(args.renders, size, seed=args.seed * 1000 + 1)
        val_items += render_items(n_val, size, seed=args.seed * 1000 + 2)
    print(f"padpose train: {len(train_items)} training and {len(val_items)} val images at {size[0]}x{size[1]}",
          file=sys.stderr)
    net, hist = train(train_items, val_items, cfg)
    files = save_outputs(net, hist, args.out, cfg)
    from padpose.detect import Detector
    from padpose.train.evaluate import pick_threshold

    # The recommended score threshold: best F1 at IoU 0.5 on the training images (not on val).
    thr, f1 = pick_threshold(Detector(files["model"]), [it.image for it in train_items],
                             [_xywh(it.boxes) for it in train_items])
    files = save_outputs(net, hist, args.out, cfg, {"score_threshold": f"{thr:.2f}"})
    print(f"padpose train: score threshold {thr:.2f} (F1 {f1:.3f} at IoU 0.5 on the training images)", file=sys.stderr)
    summary = {"model": files["model"], "loss_png": files["loss_png"], "train_seconds": hist["train_seconds"],
               "final_train_loss": hist["train_loss"][-1], "final_val_loss": hist["val_loss"][-1]}
    print(json.dumps(summary) if args.json else
          f"wrote {files['model']} ({hist['train_seconds']} s of training; loss curve {files['loss_png']})")
    return 0
