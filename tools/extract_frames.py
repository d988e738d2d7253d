#!/usr/bin/env python3
"""Extract frames from a video for labelling (the paper's learning phase, step 1).

    python tools/extract_frames.py flight.mp4 --out data/train --every 15 [--max 500] [--size 640x480]

Writes ``OUT/images/<video stem>_<frame index 8 digits>.jpg`` (the YOLO layout: labels go in
``OUT/labels/`` beside it, and the frame index in the name keeps a split by video possible) and,
with --empty-labels, an empty ``labels/*.txt`` per frame to fill in. Reads through the C++ core's
VideoReader (OpenCV videoio), so any file or camera OpenCV can open works.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", help="video file, camera device or GStreamer pipeline")
    ap.add_argument("--out", required=True, help="data set folder (images/ is created in it)")
    ap.add_argument("--every", type=int, default=10, help="keep one frame in this many (default 10)")
    ap.add_argument("--max", type=int, default=0, help="stop after this many frames (0: no limit)")
    ap.add_argument("--size", default=None, help="resize to WxH (default: as recorded)")
    ap.add_argument("--quality", type=int, default=95, help="JPEG quality")
    ap.add_argument("--empty-labels", action="store_true", help="also write an empty labels/NAME.txt per frame")
    args = ap.parse_args(argv)
    if args.every < 1:
        ap.error("--every must be >= 1")

    import padpose

    size = None
    if args.size:
        try:
            size = tuple(int(v) for v in args.size.lower().split("x"))
        except ValueError:
            ap.error(f"--size {args.size!r}: expected WxH")
    try:
        reader = padpose._core.VideoReader(args.video)
    except ValueError as exc:
        print(f"extract_frames: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    stem = Path(args.video).stem if Path(args.video).exists() else "camera"
    n = 0
    while True:
        f = reader.read()
        if f is None:
            break
        img, _t, index = f
        if img is None or index % args.every:
            continue
        if size:
            img = padpose.resize(img, size[0], size[1])
        name = f"{stem}_{index:08d}"
        padpose.imwrite(str(out / "images" / f"{name}.jpg"), img, args.quality)
        if args.empty_labels:
            lab = out / "labels" / f"{name}.txt"
            lab.parent.mkdir(parents=True, exist_ok=True)
            if not lab.exists():
                lab.write_text("")
        n += 1
        if args.max and n >= args.max:
            break
    reader.release()
    print(f"extract_frames: wrote {n} frames to {out / 'images'}")
    return 0 if n else 1


if __name__ == "__main__":
    sys.exit(main())
