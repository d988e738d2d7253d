"""``padpose calibrate``: camera calibration from checkerboard photos (paper 3.3), in the C++ core."""
from __future__ import annotations

import glob
import json
import os
import sys


def register(subparsers):
    from padpose.cli import bounded

    p = subparsers.add_parser(
        "calibrate", help="calibrate a camera from checkerboard photos -> OpenCV YAML",
        description="Finds the checkerboard's inner corners (sub-pixel) in each photo, calibrates the camera "
                    "(cv::calibrateCamera), writes OpenCV FileStorage YAML, prints the RMS and the per-view "
                    "errors and flags the views to retake.",
        epilog="Example: padpose calibrate --images 'calib/*.jpg' --board 9x6 --square 0.025 -o camera.yaml")
    p.add_argument("--images", required=True, help="glob of the photos (quote it)")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS, 3 to 100 each (default 9x6)")
    p.add_argument("--square", type=bounded(float, 0, 10, lo_open=True), default=0.025,
                   help="square side, m, above 0 and at most 10 (default 0.025)")
    p.add_argument("-o", "--output", help="camera YAML to write")
    p.add_argument("--fix-aspect", action="store_true", help="keep fx = fy (OpenCV sample's -a 1)")
    p.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0")
    p.add_argument("--fix-k3", action="store_true", help="k3 = 0")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def _board(text: str):
    from padpose.cli import UsageError

    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise UsageError(f"--board {text!r}: expected COLSxROWS of inner corners, e.g. 9x6") from exc
    if not (3 <= cols <= 100 and 3 <= rows <= 100):
        raise UsageError(f"--board {text!r}: 3 to 100 inner corners a row and a column")
    return cols, rows


def check_output(path: str) -> None:
    """UsageError unless a file can be written at path (checked before the calibration's long work)."""
    from padpose.cli import UsageError

    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise UsageError(f"-o {path}: is a folder; give the camera YAML file to write")
    if not os.path.isdir(folder):
        raise UsageError(f"-o {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise UsageError(f"-o {path}: not writable")


def calibrate_files(files, cols, rows, square, fix_aspect=False, zero_tangent=False, fix_k3=False, progress=True):
    """(result, board, options, views, files) for a list of image files."""
    import padpose
    from padpose import _core

    board = _core.BoardOptions(cols, rows, square)
    views = []
    for i, f in enumerate(files):
        try:
            views.append(_core.find_board_corners(padpose.imread(f), board))
        except ValueError as exc:
            print(f"padpose calibrate: {f}: {exc} (skipped)", file=sys.stderr)
            views.append(_core.BoardView())
        if progress and sys.stderr.isatty():
            done = int(30 * (i + 1) / len(files))
            print(f"\r[{'#' * done}{'.' * (30 - done)}] {i + 1}/{len(files)}", end="", file=sys.stderr)
    if progress and sys.stderr.isatty():
        print(file=sys.stderr)
    opt = _core.CalibrationOptions()
    opt.fix_aspect_ratio = fix_aspect
    opt.zero_tangent = zero_tangent
    opt.fix_k3 = fix_k3
    result = _core.calibrate_camera(views, board, opt)
    return result, board, opt, views


def run(args) -> int:
    from padpose import _core
    from padpose.cli import UsageError

    cols, rows = _board(args.board)
    if args.output:
        check_output(args.output)
    files = sorted(glob.glob(args.images))
    if not files:
        raise UsageError(f"--images {args.images!r}: no file matches")
    try:
        result, board, opt, views = calibrate_files(files, cols, rows, args.square, args.fix_aspect,
                                                    args.zero_tangent, args.fix_k3)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    found = [f for f, v in zip(files, views) if v.found]
    missed = [(f, v.reason or "unreadable") for f, v in zip(files, views) if not v.found]
    if args.output:
        try:
            _core.save_calibration(result, board, opt, args.output)
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
    c = result.camera
    per_view = [{"file": f, "rms_px": e, "retake": bool(r)} for f, e, r in zip(found, result.per_view_rms_px, result.retake)]
    if args.json:
        print(json.dumps({"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "dist": list(c.dist), "width": c.width,
                          "height": c.height, "rms_px": result.rms_px, "views": per_view,
                          "not_found": [{"file": f, "reason": r} for f, r in missed], "output": args.output}))
        return 0
    print(f"{len(found)} of {len(files)} views with the {cols}x{rows} board; RMS {result.rms_px:.3f} px")
    print(f"fx {c.fx:.2f}  fy {c.fy:.2f}  cx {c.cx:.2f}  cy {c.cy:.2f}  ({c.width}x{c.height})")
    print("dist k1 k2 p1 p2 k3: " + " ".join(f"{d:.5f}" for d in c.dist))
    for v in per_view:
        print(f"  {v['rms_px']:6.3f} px  {v['file']}" + ("   <- retake" if v["retake"] else ""))
    for f, r in missed:
        print(f"  not used: {f}: {r}")
    if args.output:
        print(f"wrote {args.output}")
    return 0
