"""``padpose pad-from-photo``: a template pad file from a photo of the printed pad with its four corners given."""
from __future__ import annotations

import json
import math
import os
import sys

MAX_PX = 1024  # the straight-on image's longer side at most, px (finer than any frame's view of the pad)


def register(subparsers) -> None:
    from padpose.cli import bounded

    p = subparsers.add_parser(
        "pad-from-photo", help="make a template pad file from a photo of your pad and its four corners",
        description="Makes the pad file of any flat pad (a printed H, a logo, a poster) from a photo of it: the pad's "
                    "four corners in the photo (x,y pixels, in the order top-left, top-right, bottom-right, "
                    "bottom-left of the pad as it should be read: its top is the pad's +y, what the pose's heading "
                    "refers to) are mapped onto a straight-on image of the printed size's aspect, saved beside the "
                    "pad file (PNG), and the pad file (kind: template, image, width_m, height_m) is written. "
                    "Photograph the pad as squarely and as evenly lit as you can, filling the frame; the corners can "
                    "be read off in any image viewer. padpose run --pad PAD.yaml then flies with it.",
        epilog="Example: padpose pad-from-photo photo.jpg --corners 412,310,1630,298,1651,1508,398,1522 "
               "--width-m 0.60 --height-m 0.60 --out mypad.yaml\n\n"
               "Bad input (an unreadable photo, corners that are not 8 numbers inside it, a folded quadrilateral, a "
               "size that is not positive): exit code 2 with one line on stderr.")
    p.add_argument("photo", metavar="PHOTO", help="photo of the pad (any format the core reads: JPEG, PNG, ...)")
    p.add_argument("--corners", required=True, metavar="X1,Y1,...,X4,Y4",
                   help="the pad's corners in the photo, pixels: top-left, top-right, bottom-right, bottom-left")
    p.add_argument("--width-m", type=bounded(float, 0, 1000, lo_open=True), required=True,
                   help="the printed pad's width (left to right), m")
    p.add_argument("--height-m", type=bounded(float, 0, 1000, lo_open=True), required=True,
                   help="the printed pad's height (bottom to top), m")
    p.add_argument("--out", required=True, metavar="PAD.yaml", help="the pad file to write (its image goes beside it)")
    p.add_argument("--px", type=bounded(int, 16, 8192), default=None,
                   help=f"the image's longer side, px (default: the photo's own resolution of the pad, at most {MAX_PX})")
    p.add_argument("--camera", default=None,
                   help="the photo's camera (a calibration YAML or a preset): its lens distortion is undone, which a "
                        "wide lens needs (default: none, the photo taken as distortion-free)")
    p.add_argument("--name", default=None, help="the pad's name in the file (default: the file's stem)")
    p.add_argument("--json", action="store_true", help="print what was written as one JSON object")
    p.set_defaults(func=run)


def parse_corners(text: str) -> list[list[float]]:
    from padpose.cli import UsageError

    parts = [t for t in str(text).replace(";", ",").split(",") if t.strip()]
    try:
        vals = [float(t) for t in parts]
    except ValueError:
        raise UsageError(f"--corners: expected 8 numbers x1,y1,...,x4,y4, got {text!r}") from None
    if len(vals) != 8 or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"--corners: expected 8 finite numbers x1,y1,...,x4,y4 (TL TR BR BL), got {len(vals)}")
    return [vals[i:i + 2] for i in range(0, 8, 2)]


def run(args) -> int:
    import numpy as np

    from padpose import _core
    from padpose.cli import UsageError

    corners = parse_corners(args.corners)
    out = os.path.abspath(args.out)
    if os.path.isdir(out):
        raise UsageError(f"--out {args.out}: is a folder; give the pad file's name (e.g. mypad.yaml)")
    try:
        photo = _core.imread(args.photo)
    except ValueError as exc:
        raise UsageError(f"photo {args.photo}: {exc}") from None
    h_img, w_img = np.asarray(photo).shape[:2]
    c = np.asarray(corners, float)
    if (c[:, 0] < -0.5).any() or (c[:, 1] < -0.5).any() or (c[:, 0] > w_img - 0.5).any() or (c[:, 1] > h_img - 0.5).any():
        raise UsageError(f"--corners: every corner must lie inside the {w_img}x{h_img} photo")
    aspect = args.width_m / args.height_m
    if not (1 / 50 <= aspect <= 50):
        raise UsageError("--width-m / --height-m: the pad's sides must be within 50 times each other")
    if args.px is not None:
        longer = args.px
    else:  # the photo's own resolution of the pad: its longer sides' length in the photo
        sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
        longer = int(round(min(MAX_PX, max(64.0, max(sides.max(), 16.0)))))
    wpx = longer if aspect >= 1 else max(16, int(round(longer * aspect)))
    hpx = max(16, int(round(longer / aspect))) if aspect >= 1 else longer
    cam = None
    if args.camera:
        from padpose.resources import load_camera_arg

        cam = load_camera_arg(args.camera)
    img = _core.rectify_quad(photo, corners, wpx, hpx, cam)  # ValueError (exit 2) for a folded or degenerate outline
    stem = os.path.splitext(os.path.basename(out))[0]
    png = stem + ".png"
    folder = os.path.dirname(out)
    os.makedirs(folder, exist_ok=True)
    _core.imwrite(os.path.join(folder, png), img, 95)
    name = args.name or stem
    text = (f"# padpose pad file: {name}, made by padpose pad-from-photo from {os.path.basename(args.photo)}\n"
            f"kind: template\nname: {name}\nimage: {png}\nwidth_m: {args.width_m:g}\nheight_m: {args.height_m:g}\n")
    with open(out, "w", encoding="utf-8") as f:
        f.write(text)
    pad = _core.load_pad(out)  # what padpose run will read: checked now
    info = {"pad": out, "image": os.path.join(folder, png), "image_px": [wpx, hpx], "width_m": pad.width_m,
            "height_m": pad.height_m}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"wrote {out} (kind template, {pad.width_m:g} x {pad.height_m:g} m) and its image "
              f"{info['image']} ({wpx} x {hpx} px)", file=sys.stdout)
    return 0
