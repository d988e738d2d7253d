"""``padpose estimate``: pad corners and camera pose for images."""
from __future__ import annotations

import json
import math
import sys

from . import _core
from .cli import UsageError
from .pipeline import DEFAULT_METHOD, METHOD_HELP, METHODS, FrameResult, Pipeline
from .resources import load_camera_arg, load_pad_arg

EXAMPLE = """example:
  padpose estimate frame.jpg --camera rpi_v2_640x480 --pad paper --bbox 250,180,140,110 --attitude=2.5,-1.0 --json
  (one JSON object a line, per image; --bbox skips the detector)

bad input: exit code 2 with one line on stderr. An image that cannot be read, is not of the camera's
size or does not take the --bbox gets its own line ({"image": ..., "found": false, "error": ...} with
--json) and a line on stderr; the other images are still estimated, and the exit code is 2."""


def register(sub):
    from .cli import bounded

    p = sub.add_parser("estimate", help="pad corners and camera pose for images",
                       description="Find the pad's corners in each image and solve the camera's pose.",
                       epilog=EXAMPLE, formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+", metavar="IMG")
    p.add_argument("--camera", default="rpi_v2_640x480",
                   help=f"OpenCV calibration YAML or a preset: {', '.join(_core.camera_preset_names())} "
                        "(default: %(default)s)")
    p.add_argument("--pad", default="paper",
                   help=f"pad YAML or a preset: {', '.join(_core.pad_preset_names())} (default: %(default)s)")
    p.add_argument("--bbox", help="X,Y,W,H pad box in pixels (skips the detector)")
    p.add_argument("--attitude", help="ROLL,PITCH[,YAW] vehicle attitude in degrees (ZYX against NED; roll within "
                                      "+-180, pitch +-90, yaw +-360); write --attitude=-2,1 for negative values")
    p.add_argument("--attitude-sigma", type=bounded(float, 0, 180, lo_open=True),
                   default=_core.PoseOptions().attitude_sigma_deg,
                   help="1-sigma of the attitude, degrees, above 0 and at most 180 (default: %(default)s)")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="corner method: " + METHOD_HELP)
    p.add_argument("--pose", choices=["ippe", "homography", "linear"], default="ippe", help="pose method (default: %(default)s)")
    p.add_argument("--model", help="ONNX detector model (default: the bundled one)")
    p.add_argument("--json", action="store_true", help="one JSON object a line")
    p.set_defaults(func=run)


def _floats(text, n_min, n_max, what):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{what} must be numbers separated by commas, got '{text}'") from None
    if not n_min <= len(vals) <= n_max or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{what} needs {n_min}{'-' + str(n_max) if n_max != n_min else ''} finite numbers, got '{text}'")
    return vals


ATTITUDE_LIMITS_DEG = (180.0, 90.0, 360.0)  # |roll|, |pitch|, |yaw|: what a vehicle's attitude can be


def attitude_arg(text):
    """--attitude ROLL,PITCH[,YAW] (degrees) as a core Attitude (radians); UsageError outside the limits."""
    a = _floats(text, 2, 3, "--attitude")
    for v, lim, name in zip(a, ATTITUDE_LIMITS_DEG, ("roll", "pitch", "yaw")):
        if abs(v) > lim:
            raise UsageError(f"--attitude: {name} must be within +-{lim:g} degrees, got {v:g}")
    return _core.Attitude(math.radians(a[0]), math.radians(a[1]), math.radians(a[2]) if len(a) > 2 else 0.0)


def _detector(model):
    try:
        from . import detect  # the ONNX detector (optional: needs onnxruntime)
    except ImportError as exc:
        return None, f"no detector ({exc})"
    try:
        return detect.candidate_detector(model), ""  # its boxes are verified by the corner stage
    except (ValueError, OSError, ImportError, RuntimeError) as exc:
        return None, f"no detector ({exc})"


def run(args) -> int:
    try:
        camera = load_camera_arg(args.camera)
        pad = load_pad_arg(args.pad)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    box = _floats(args.bbox, 4, 4, "--bbox") if args.bbox else None
    if box is not None and not (box[2] > 0 and box[3] > 0):
        raise UsageError("--bbox width and height must be positive")
    attitude = attitude_arg(args.attitude) if args.attitude else None
    copt = _core.CornerOptions()
    copt.method = getattr(_core.CornerMethod, args.method)
    popt = _core.PoseOptions()
    popt.method = getattr(_core.PoseMethod, args.pose)
    popt.attitude_sigma_deg = args.attitude_sigma
    detector, why = (None, "") if box is not None else _detector(args.model)
    if box is None and detector is None:  # every image would say the same: one line, exit 2
        raise UsageError(f"{why}; --bbox X,Y,W,H estimates without the detector")
    pipe = Pipeline(camera, pad, method=args.method, detector=detector, track=False,
                    corner_options=copt, pose_options=popt)
    n_found = n_bad = 0
    for path in args.images:
        try:
            res = _one(path, box, pipe, attitude)
        except ImageError as exc:
            n_bad += 1
            print(f"padpose estimate: {path}: {exc}", file=sys.stderr, flush=True)
            if args.json:
                print(json.dumps({"image": path, "found": False, "error": str(exc)}), flush=True)
            else:
                print(f"{path}: error ({exc})", flush=True)
            continue
        n_found += res.found
        if args.json:
            print(json.dumps(res.to_json(path)), flush=True)
        elif res.found:
            x, y, z = res.pose.position_m
            print(f"{path}: position {x:+.3f} {y:+.3f} {z:+.3f} m, reprojection {res.pose.reprojection_rms_px:.2f} px", flush=True)
        else:
            print(f"{path}: not found ({res.reason})", flush=True)
    if not args.json:
        print(f"padpose estimate: {n_found}/{len(args.images)} images with a pose", file=sys.stderr)
    return 2 if n_bad else 0


class ImageError(ValueError):
    """This image cannot be used as asked (unreadable, another size than the camera's, a --bbox it does not take)."""


def check_image_for(img, camera, box=None) -> None:
    """ImageError unless img is of the camera's size and (given) the box is one the core takes in it."""
    h, w = img.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise ImageError(f"the image is {w}x{h} but the camera is calibrated for {camera.width}x{camera.height}")
    if box is not None:
        try:
            _core.roi_from_box(_core.Box(*box), 1.0, w, h)
        except ValueError as exc:
            raise ImageError(f"--bbox: {exc}") from None


def _one(path, box, pipe, attitude) -> FrameResult:
    """One image through the pipeline: the given box, or the detector's candidates (no tracker: each image
    on its own). An unreadable image, or one the camera does not fit, raises ImageError."""
    try:
        img = _core.imread(path)
    except ValueError as exc:
        raise ImageError(str(exc)) from None
    check_image_for(img, pipe.camera, box)
    res = pipe.process(img, attitude, box=box)
    if not res.found and res.step is not None and res.step.box is None:
        res.reason = "detector found no pad"
    return res
