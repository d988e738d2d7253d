"""Frame + box -> pose by the second seed's method (Sharp, Shakernia & Sastry): grey threshold,
4-connected components, convexity corners, angle-sign labels, then the linear SVD pose refined by
Levenberg-Marquardt. It is the core's corner method ``CornerMethod.sharp`` (``detect_corners`` with that
method, ``estimate_pose`` on its observation); ``Pipeline(method="sharp")`` flies it.
"""
from __future__ import annotations

from . import _core
from .pipeline import FrameResult, estimate_frame


def estimate_frame_sharp(image, box, camera, pad, attitude=None, sharp_options=None, pose_options=None,
                         detect_ms=0.0) -> FrameResult:
    """Corners inside ``box`` (x, y, w, h pixels) by the Sharp et al. method and the camera pose: one look
    at the box (``estimate_frame`` with ``CornerMethod.sharp``, no second look).

    ``attitude``: None or ``_core.Attitude`` (radians). ``sharp_options``: ``_core.SharpOptions`` (its
    ``roi_scale`` is the searched region's). ``pose_options``: ``_core.PoseOptions``; its method is taken as
    the linear method refined by LM (``PoseMethod.linear`` keeps the linear solution alone). Bad input raises
    ValueError; "no pad here" is ``found=False`` with a reason.
    """
    copt = _core.CornerOptions()
    copt.method = _core.CornerMethod.sharp
    if sharp_options is not None:
        copt.sharp = sharp_options
        copt.roi_scale = sharp_options.roi_scale
    return estimate_frame(image, box, camera, pad, attitude, corner_options=copt, pose_options=pose_options,
                          detect_ms=detect_ms, second_look=None)
