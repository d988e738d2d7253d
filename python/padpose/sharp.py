"""Frame + box -> pose by the second seed's method (Sharp, Shakernia & Sastry): grey threshold,
4-connected components, convexity corners, angle-sign labels, then the linear SVD pose refined by
Levenberg-Marquardt. The image work runs in the C++ core (``detect_corners_sharp``,
``estimate_pose_sharp``); this module composes it like :func:`padpose.pipeline.estimate_frame` and
returns the same :class:`padpose.pipeline.FrameResult`.
"""
from __future__ import annotations

from . import _core
from .pipeline import FrameResult, run_stages


def estimate_frame_sharp(image, box, camera, pad, attitude=None, sharp_options=None, pose_options=None,
                         detect_ms=0.0) -> FrameResult:
    """Corners inside ``box`` (x, y, w, h pixels) by the Sharp et al. detector and the camera pose.

    ``attitude``: None or ``_core.Attitude`` (radians). ``sharp_options``: ``_core.SharpOptions``.
    ``pose_options``: ``_core.PoseOptions``; its method is taken as the linear method refined by LM
    (``PoseMethod.linear`` keeps the linear solution alone). Bad input raises ValueError; "no pad
    here" is ``found=False`` with a reason.
    """
    sopt = sharp_options or _core.SharpOptions()
    popt = pose_options or _core.PoseOptions()
    return run_stages(box, lambda b: _core.detect_corners_sharp(image, b, camera, pad, sopt),
                      lambda obs: _core.estimate_pose_sharp(obs, camera, pad, attitude, popt), detect_ms)
