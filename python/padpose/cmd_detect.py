"""``padpose detect``: run the ONNX pad detector on images, one JSON line per image."""
from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    from padpose.cli import bounded

    p = subparsers.add_parser(
        "detect", help="find the pad in images with the ONNX detector",
        description="Run the pad detector (the bundled model, or your own ONNX: padpose grid, YOLOv8 "
                    "[1,4+nc,N], YOLOv5 [1,N,5+nc], darknet YOLOv3/-tiny heads) on images. Prints "
                    '{"image": PATH, "boxes": [[x, y, w, h, score], ...]} per image, boxes in the '
                    "image's pixels, best first.",
        epilog="Example: padpose detect frame1.jpg frame2.jpg --json\n\n"
               "Bad input: exit code 2 with one line on stderr. An image that cannot be read gets its own line "
               '({"image": PATH, "boxes": [], "error": REASON} with --json) and a line on stderr; the other images '
               "are still run, and the exit code is 2.")
    p.add_argument("images", nargs="+", metavar="IMAGE")
    p.add_argument("--model", default=None, help="ONNX model file (default: the bundled quadrant-pad model)")
    p.add_argument("--json", action="store_true", help="one JSON object a line (the default output is a table)")
    p.add_argument("--threads", type=bounded(int, 1, 256), default=1, help="onnxruntime threads, 1 to 256 (default 1)")
    p.add_argument("--imgsz", default=None, help="network input WxH, e.g. 320x256: multiples of 32, at most 4096 (default: the model's)")
    p.add_argument("--score", type=bounded(float, 0, 1), default=None,
                   help="score threshold 0..1 (default: the model's recommendation, else 0.3)")
    p.add_argument("--max", type=bounded(int, 1, 1000), default=20, help="boxes per image at most, 1 to 1000 (default 20)")
    p.set_defaults(func=run)


def run(args) -> int:
    import padpose
    from padpose.cli import UsageError
    from padpose.detect import Detector, DetectorOptions, ModelError

    opt = DetectorOptions(threads=args.threads, max_detections=args.max)
    if args.imgsz:
        try:
            w, h = (int(v) for v in args.imgsz.lower().split("x"))
        except ValueError:
            raise UsageError(f"--imgsz {args.imgsz!r}: expected WxH, e.g. 320x256") from None
        if not (32 <= w <= 4096 and 32 <= h <= 4096 and w % 32 == 0 and h % 32 == 0):
            raise UsageError(f"--imgsz {args.imgsz!r}: each side must be a multiple of 32, 32 to 4096 px")
        opt.input_size = (w, h)
    if args.score is not None:
        opt.score_threshold = args.score
    try:
        det = Detector(args.model, opt)
    except (ModelError, ImportError) as exc:  # ImportError: onnxruntime is absent (the Debian package)
        raise UsageError(str(exc)) from None
    status = 0
    for path in args.images:
        try:
            img = padpose.imread(path)
        except ValueError as exc:
            print(f"padpose detect: {path}: {exc}", file=sys.stderr, flush=True)
            status = 2
            if args.json:
                print(json.dumps({"image": path, "boxes": [], "error": str(exc)}), flush=True)
            else:
                print(f"{path}: error ({exc})", flush=True)
            continue
        boxes = [d.as_list() for d in det.detect(img)]
        if args.json:
            print(json.dumps({"image": path, "boxes": boxes}), flush=True)
        else:
            best = boxes[0] if boxes else None
            print(f"{path}: {len(boxes)} box(es)" + (f", best {best}" if best else ""), flush=True)
    return status
