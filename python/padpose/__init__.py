"""padpose: vision for precision landing of small drones.

The image processing and geometry live in the C++ core, ``padpose._core``; this package composes
the detector, frame sources, MAVLink, the frame loop and the command line around it.
Images are numpy uint8 arrays, H x W x 3 in OpenCV's BGR order (or H x W grey).
"""
import os as _os

# OpenCV reads its decoders' limits once, when its library loads: without these, a file whose header claims a
# 100000 x 100000 image is given gigabytes before its data is found wanting. 16384 px a side (the core's
# kMaxImageSide) and 2^26 pixels (an 8000 x 8000 frame); set the variables in the environment to change them.
_os.environ.setdefault("OPENCV_IO_MAX_IMAGE_WIDTH", "16384")
_os.environ.setdefault("OPENCV_IO_MAX_IMAGE_HEIGHT", "16384")
_os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(1 << 26))

try:
    from . import _core
except ImportError as exc:  # pragma: no cover - exercised only on a broken install
    raise ImportError(
        "padpose: the C++ core (padpose._core) is not built or cannot be loaded "
        f"({exc}). Build it with `make build` (or `pip install .`) from the source tree."
    ) from exc

from ._core import (  # noqa: F401  (re-exported API)
    Attitude,
    Box,
    Camera,
    CornerMethod,
    CornerOptions,
    PadModel,
    PadObservation,
    PoseEstimate,
    PoseMethod,
    PoseOptions,
    camera_preset,
    camera_preset_names,
    detect_corners,
    estimate_pose,
    euler_zyx,
    gaussian_blur,
    imdecode,
    imencode,
    imread,
    imwrite,
    iou,
    letterbox,
    load_camera,
    load_pad,
    motion_blur,
    pad_cam_from_attitude,
    pad_preset,
    pad_preset_names,
    resize,
    roi_from_box,
    rotation_angle_deg,
    rotation_zyx,
    save_camera,
    solve_pose_linear,
    to_gray,
    version,
)

# The second seed's method (Sharp, Shakernia & Sastry) and the calibration / video parts of the core.
from ._core import SharpOptions, detect_corners_sharp, estimate_pose_sharp, find_quads_sharp, label_components_4  # noqa: F401,E402

# Pads of any kind: markers (ArUco, AprilTag) and templates (any picture of known printed size).
from ._core import (  # noqa: F401,E402
    MarkerOptions, PadKind, TemplateOptions, detect_marker, detect_template, make_marker_pad, make_template_pad,
    match_template, pad_artwork, rectify_quad,
)

__version__ = version()
