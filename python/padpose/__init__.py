"""padpose: vision for precision landing of small drones.

The image processing and geometry live in the C++ core, ``padpose._core``; this package composes
the detector, frame sources, MAVLink, the frame loop and the command line around it.
Images are numpy uint8 arrays, H x W x 3 in OpenCV's BGR order (or H x W grey).
"""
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

__version__ = version()
