#!/usr/bin/env python3
"""Mark the pad's four corners in real images, in the pad's order TL, TR, BR, BL (as the paper did).

    python tools/label_corners.py data/val/images            # click tool (needs a display + tkinter)
    python tools/label_corners.py img.jpg --set 10,20 110,22 108,90 12,88   # no GUI: type them

Writes ``corners/NAME.txt`` beside ``images/`` (ultralytics' oriented-box format,
``class x1 y1 x2 y2 x3 y3 x4 y4`` as fractions, read by ``padpose.train.dataset.read_corner_labels``
and the evaluations); with --boxes also the YOLO box ``labels/NAME.txt`` of the four corners.

Clicks: left button = next corner (TL, TR, BR, BL; the fourth saves and moves on), right button or
u = undo, s = skip the image, q = quit. Clicked pixel positions use the project's convention
(origin at the centre of the top-left pixel).
"""
from __future__ import annotations

import argparse
import base64
import os
import sys
from pathlib import Path

NAMES = ("TL", "TR", "BR", "BL")


def save(image_path: Path, corners, width: int, height: int, boxes: bool, class_id: int = 0) -> Path:
    from padpose.train.dataset import box_to_yolo, label_path_for, write_corner_labels, write_yolo_labels

    out = label_path_for(image_path, "corners")
    write_corner_labels(out, [corners], width, height, class_id)
    if boxes:
        xs = [c[0] for c in corners]
        ys = [c[1] for c in corners]
        x, y = min(xs), min(ys)
        write_yolo_labels(label_path_for(image_path), [[class_id, *box_to_yolo(x, y, max(xs) - x, max(ys) - y, width, height)]])
    return out


def _gui(images: list[Path], boxes: bool, scale: float, redo: bool) -> int:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") and sys.platform.startswith("linux"):
        print("label_corners: no display (DISPLAY is not set). Run it on a desktop, over `ssh -X`, or type the "
              "corners with --set TLx,TLy TRx,TRy BRx,BRy BLx,BLy for one image.", file=sys.stderr)
        return 2
    try:
        import tkinter as tk
    except ImportError:
        print("label_corners: the click tool needs tkinter (Debian: apt install python3-tk; a venv needs a "
              "Python built with Tk). Or type the corners with --set.", file=sys.stderr)
        return 2
    import padpose
    from padpose.train.dataset import label_path_for

    todo = [p for p in images if redo or not label_path_for(p, "corners").is_file()]
    if not todo:
        print("label_corners: every image already has corners (use --redo)")
        return 0
    root = tk.Tk()
    canvas = tk.Canvas(root, highlightthickness=0)
    canvas.pack()
    state = {"i": 0, "pts": [], "img": None, "photo": None, "done": 0}

    def show():
        if state["i"] >= len(todo):
            root.destroy()
            return
        p = todo[state["i"]]
        img = padpose.imread(str(p))
        state["img"] = img
        h, w = img.shape[:2]
        disp = padpose.resize(img, int(round(w * scale)), int(round(h * scale))) if scale != 1 else img
        state["photo"] = tk.PhotoImage(data=base64.b64encode(padpose.imencode(disp, ".png")).decode("ascii"))
        canvas.config(width=disp.shape[1], height=disp.shape[0])
        redraw()
        root.title(f"{p.name} ({state['i'] + 1}/{len(todo)}): click {NAMES[len(state['pts'])]}")

    def redraw():
        canvas.delete("all")
        canvas.create_image(0, 0, image=state["photo"], anchor="nw")
        pts = state["pts"]
        for k, (x, y) in enumerate(pts):
            sx, sy = (x + 0.5) * scale, (y + 0.5) * scale
            canvas.create_oval(sx - 4, sy - 4, sx + 4, sy + 4, outline="yellow", width=2)
            canvas.create_text(sx + 8, sy - 8, text=NAMES[k], fill="yellow", anchor="w")
            if k:
                px, py = (pts[k - 1][0] + 0.5) * scale, (pts[k - 1][1] + 0.5) * scale
                canvas.create_line(px, py, sx, sy, fill="yellow")
        if pts:
            root.title(f"{todo[state['i']].name}: click {NAMES[len(pts)] if len(pts) < 4 else 'done'}")

    def click(ev):
        state["pts"].append((ev.x / scale - 0.5, ev.y / scale - 0.5))
        redraw()
        if len(state["pts"]) == 4:
            h, w = state["img"].shape[:2]
            out = save(todo[state["i"]], state["pts"], w, h, boxes)
            print(f"{todo[state['i']]}: {out}")
            state["done"] += 1
            next_image()

    def undo(_ev=None):
        if state["pts"]:
            state["pts"].pop()
            redraw()

    def next_image(_ev=None):
        state["i"] += 1
        state["pts"] = []
        show()

    canvas.bind("<Button-1>", click)
    canvas.bind("<Button-3>", undo)
    root.bind("u", undo)
    root.bind("s", next_image)
    root.bind("q", lambda _e: root.destroy())
    show()
    root.mainloop()
    print(f"label_corners: {state['done']} image(s) labelled")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="+", help="images, or data set folders (their images/)")
    ap.add_argument("--set", nargs=4, metavar="X,Y", help="the four corners TL TR BR BL of the one image, no GUI")
    ap.add_argument("--boxes", action="store_true", help="also write the YOLO box of the corners to labels/")
    ap.add_argument("--scale", type=float, default=1.0, help="display zoom for the click tool")
    ap.add_argument("--redo", action="store_true", help="show images that already have corners too")
    ap.add_argument("--class-id", type=int, default=0)
    args = ap.parse_args(argv)

    import padpose
    from padpose.train.dataset import list_images

    images = [p for src in args.images for p in list_images(src)]
    if not images:
        print("label_corners: no images found", file=sys.stderr)
        return 2
    if args.set:
        if len(images) != 1:
            print("label_corners: --set takes exactly one image", file=sys.stderr)
            return 2
        try:
            corners = [tuple(float(v) for v in s.split(",")) for s in args.set]
            if any(len(c) != 2 for c in corners):
                raise ValueError
        except ValueError:
            print("label_corners: --set wants four X,Y pairs", file=sys.stderr)
            return 2
        img = padpose.imread(str(images[0]))
        out = save(images[0], corners, img.shape[1], img.shape[0], args.boxes, args.class_id)
        print(out)
        return 0
    return _gui(images, args.boxes, args.scale, args.redo)


if __name__ == "__main__":
    sys.exit(main())
