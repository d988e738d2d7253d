#!/usr/bin/env python3
"""Writes the hand-made seeds of the fuzz target's corpus, cpp/fuzz/corpus/seed-*.

    PYTHONPATH=build/python .venv/bin/python tools/make_fuzz_seeds.py [--out cpp/fuzz/corpus]

Each seed is an input in the byte layout cpp/fuzz/fuzz_core.cpp reads (its class ``In``): an operation byte,
then the values each operation takes in order, each value a mode byte (0: the benign base value; 1: a raw
big-endian IEEE double or int32; 2, 3, 4, 5: the base scaled, nudged, special, ...) and its payload. The seeds
are the benign calls of every operation (the fuzzer mutates from real detections) and the cases of issue 15
(a huge finite box, unreal intrinsics, unbounded options, an image of another size than the camera's).
The rest of the corpus is what libFuzzer kept (``padpose_fuzz -merge=1``; tools/sanitize.sh).
"""
from __future__ import annotations

import argparse
import struct
from pathlib import Path

LINES, PAPER, SHARP, POSE, IMAGE, FILES, ROI = 0, 2, 3, 4, 5, 6, 7


class W:
    """Bytes in the order In reads them."""

    def __init__(self, op: int):
        self.b = bytearray([op])

    def u8(self, v: int):
        self.b.append(v & 0xFF)
        return self

    def base(self, n: int = 1):  # n values at their base
        self.b += bytes(n)
        return self

    def f(self, x: float):  # a raw double
        self.b += bytes([1]) + struct.pack(">d", x)
        return self

    def i(self, v: int):  # a raw int32
        self.b += bytes([1]) + struct.pack(">I", v & 0xFFFFFFFF)
        return self

    def raw(self, data: bytes):
        self.b += data
        return self


def corners(op, scene=0, box=None, cam=None, pad=None, opts=None, image=0, prior=False, sharp_quads=None):
    """One corner-stage input: box/cam/pad/opts map a value's position to a raw value (others stay base)."""
    w = W(op).u8(scene).u8(image)
    for k in range(4):  # box x y w h
        w.f(box[k]) if box and k in box else w.base()
    for k in range(9):  # fx fy cx cy k1 k2 p1 p2 k3
        w.f(cam[k]) if cam and k in cam else w.base()
    for k in (9, 10):  # width height
        w.i(cam[k]) if cam and k in cam else w.base()
    for k in range(2):  # pad width, height
        w.f(pad[k]) if pad and k in pad else w.base()
    w.u8(0)  # quadrants as they are
    opts = opts or {}
    if op == SHARP:
        kinds = "ffffifufiff"  # roi light dark tail min_area side_dev subpixel radius contrast iterations iou
    else:
        kinds = "fiuuufiffffff"[:12]  # roi hough subpixel label inner work iterations margin rms spread weight reach
    for k, kind in enumerate(kinds):
        if k in opts:
            w.f(opts[k]) if kind == "f" else (w.i(opts[k]) if kind == "i" else w.u8(opts[k]))
        else:
            w.base()
    if op == SHARP:
        w.u8(1 if sharp_quads is not None else 0)
        if sharp_quads is not None:
            w.u8(sharp_quads)
    else:
        w.u8(1 if prior else 0)
        if prior:
            w.base(8)
    return bytes(w.b)


def seeds() -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    big = 1e20
    for s in range(3):
        out[f"lines-scene{s}"] = corners(LINES, s)
        out[f"lines-prior-scene{s}"] = corners(LINES, s, prior=True)
        out[f"paper-scene{s}"] = corners(PAPER, s)
        out[f"sharp-scene{s}"] = corners(SHARP, s)
        out[f"lines-grey-scene{s}"] = corners(LINES, s, image=3)
    out["sharp-quads"] = corners(SHARP, 2, sharp_quads=1)
    # Issue 15: a huge but finite box (1e6 tripped OpenCV's resize; 1e20.. overflowed ints in side_support).
    for side in (1e6, big, 1e300, 1e308):
        for op in (LINES, SHARP, PAPER):
            out[f"box-{side:g}-op{op}"] = corners(op, 0, box={0: 0.0, 1: 0.0, 2: side, 3: side})
    out["box-4x-image"] = corners(LINES, 0, box={0: -160.0, 1: -120.0, 2: 640.0, 3: 480.0})
    out["box-thin-border"] = corners(LINES, 0, box={0: -300.0, 1: -2.0, 2: 640.0, 3: 8.0})
    # Unreal intrinsics (the scene camera is 160 x 120: fx 124.75, cx 80.6).
    for name, cam in {"dist-1e300": {4: 1e300}, "fx-1e-300": {0: 1e-300, 1: 1e-300}, "cx-1e300": {2: 1e300},
                      "cx-1e308": {2: 1e308}, "cx-minus": {2: -124.75}, "k2-1e20": {5: 1e20}, "cx-5e6": {2: 5e6},
                      "size-huge": {9: 100000, 10: 100000}, "size-zero": {9: 0}}.items():
        out[f"cam-{name}"] = corners(LINES, 0, cam=cam)
        out[f"cam-{name}-sharp"] = corners(SHARP, 0, cam=cam)
    # Cameras at the edges of what validate() takes.
    for name, cam in {"fx-min": {0: 16.0, 1: 16.0}, "fx-max": {0: 16000.0, 1: 16000.0}, "cx-left": {2: -0.5},
                      "cx-right": {2: 159.5}, "k3-big": {8: 1000.0, 0: 16000.0, 1: 16000.0}, "p1-edge": {6: 0.1}}.items():
        out[f"edge-{name}"] = corners(LINES, 0, cam=cam)
        out[f"edge-{name}-sharp"] = corners(SHARP, 0, cam=cam)
    # Options without an upper bound before (refine rounds, Hough lines, the working size, the profile radius).
    out["opt-refine-1e5"] = corners(LINES, 0, opts={6: 100000})
    out["opt-hough-max"] = corners(LINES, 0, opts={1: 2**31 - 1})
    out["opt-work-0"] = corners(LINES, 0, opts={5: 0.0})
    out["opt-work-nan"] = corners(LINES, 0, opts={5: float("nan")})
    out["opt-roi-inf"] = corners(LINES, 0, opts={0: float("inf")})
    out["sharp-refine-1e5"] = corners(SHARP, 0, opts={9: 100000})
    out["sharp-radius-1e6"] = corners(SHARP, 0, opts={7: 1e6})
    # An image of another size than the camera's (8000 x 8000 took over 60 s): a 200 x 160 image from the input.
    out["image-other-size"] = bytes(W(LINES).u8(0).u8(2).u8(199).u8(159).u8(1).u8(90).b)
    # The pose: nine points of scene 0, with and without attitude; NaN; too many.
    p = W(POSE).u8(0).base(11 + 2).u8(0).u8(9)
    for _ in range(9):
        p.base(4).u8(0).u8(1).base()  # x y X Y at their base, z = 0, a sigma
    out["pose-nine"] = bytes(p.u8(1).base(3).u8(0).base(6).u8(0).u8(0).b)
    p = W(POSE).u8(0).base(13).u8(0).u8(4)
    for _ in range(4):
        p.f(float("nan")).base(3).u8(0).u8(0)
    out["pose-nan"] = bytes(p.b)
    # Image operations, the board.
    out["letterbox-1e5"] = bytes(W(IMAGE).u8(0).u8(1).u8(0).i(100000).i(100000).b)
    out["resize-huge"] = bytes(W(IMAGE).u8(0).u8(2).u8(0).i(1).i(1 << 30).b)
    out["blur-1e6"] = bytes(W(IMAGE).u8(0).u8(3).u8(0).f(1e6).b)
    out["motion-1e6"] = bytes(W(IMAGE).u8(0).u8(4).u8(0).f(1e6).base().b)
    out["board-1e5"] = bytes(W(IMAGE).u8(0).u8(7).u8(0).i(100000).i(100000).base(3).u8(1).b)
    out["board-find"] = bytes(W(IMAGE).u8(0).u8(7).u8(0).i(3).i(3).base().i(1000).u8(0).u8(0).b)
    # Camera and pad files (the loaders): the first byte picks the opening (its value % 5) and, with 0x80, the pad loader.
    cam_yaml = (b"camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 499., 0., 323., 0., 501., 234., 0., 0., 1. ]\n"
                b"distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0.17, -0.27, -0.0043, 0.0006, -0.2 ]\n")
    out["file-camera"] = bytes(W(FILES).u8(2).raw(cam_yaml).b)
    out["file-camera-width-1e300"] = bytes(W(FILES).u8(1).raw(b"image_width: 1e300\nimage_height: 480\n" + cam_yaml).b)
    out["file-camera-cut"] = bytes(W(FILES).u8(2).raw(cam_yaml[:70]).b)
    out["file-pad"] = bytes(W(FILES).u8(0x81).raw(b"quadrants: [red, blue, white, black]\nname: x\n").b)
    out["file-pad-huge"] = bytes(W(FILES).u8(0x82).raw(b"width_m: 1e400\nheight_m: -0\n").b)
    # ROI arithmetic.
    out["roi-huge"] = bytes(W(ROI).base(2).f(1e308).f(1e308).base(2).u8(0).base().b)
    out["rect-nan"] = bytes(W(ROI).f(float("nan")).base(3).base(2).u8(1).b)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "cpp" / "fuzz" / "corpus"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    s = seeds()
    for name, data in s.items():
        (out / f"seed-{name}").write_bytes(data)
    print(f"wrote {len(s)} seeds to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
