"""Frame + box -> pose by the second seed's method (Sharp, Shakernia & Sastry): grey threshold,
4-connected components, convexity corners, angle-sign labels, then the linear SVD pose refined by
Levenberg-Marquardt. The image work runs in the C++ core (``detect_corners_sharp``,
``estimate_pose_sharp``); this module composes it like :func:`padpose.pipeline.estimate_frame` and
returns the same :class:`padpose.pipeline.FrameResult`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import _core
from .pipeline import FrameResult, _box


def estimate_frame_sharp(image, box, camera, pad, attitude=None, sharp_options=None, pose_options=None,
                         detect_ms=0.0) -> FrameResult:
    """Corners inside ``box`` (x, y, w, h pixels) by the Sharp et al. detector and the camera pose.

    ``attitude``: None or ``_core.Attitude`` (radians). ``sharp_options``: ``_core.SharpOptions``.
    ``pose_options``: ``_core.PoseOptions``; its method is taken as the linear method refined by LM
    (``PoseMethod.linear`` keeps the linear solution alone). Bad input raises ValueError; "no pad
    here" is ``found=False`` with a reason.
    """
    box = _box(box)
    bbox = [box.x, box.y, box.w, box.h]
    sopt = sharp_options or _core.SharpOptions()
    popt = pose_options or _core.PoseOptions()
    t0 = time.perf_counter()
    obs = _core.detect_corners_sharp(image, box, camera, pad, sopt)
    t1 = time.perf_counter()
    ms = {"detect": float(detect_ms), "corners": (t1 - t0) * 1e3}
    if not obs.found:
        return FrameResult(False, obs.reason, bbox, obs, None, ms)
    pose = _core.estimate_pose_sharp(obs, camera, pad, attitude, popt)
    ms["pose"] = (time.perf_counter() - t1) * 1e3
    if not pose.ok:
        return FrameResult(False, pose.reason, bbox, obs, pose, ms)
    if not all(math.isfinite(v) for v in np.asarray(pose.position_m)):
        return FrameResult(False, "pose is not finite", bbox, obs, pose, ms)
    return FrameResult(True, "", bbox, obs, pose, ms)
