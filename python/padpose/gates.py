"""Gates: what the flight loop refuses to tell the autopilot.

Each gate returns a short reason string (the flight log's ``gates`` list); an empty list means the
frame passes. A gated frame sends nothing. The filter's own gate (an innovation larger than the
constant-velocity model allows) lives in :mod:`padpose.filter` and is reported as ``"jump"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .options import option


@dataclass
class GateOptions:
    max_reprojection_px: float = option(2.0, "RMS reprojection error above this: frame not believed, px", min=0.01)
    min_distance_m: float = option(0.2, "pad nearer than this along the optical axis, or behind the camera: not believed, m",
                                   min=0)
    max_distance_m: float = option(100.0, "pad farther than this: not believed, m", min=0.1)
    min_pad_px: float = option(16.0, "shortest pad side in the image below this: too small to trust, px", min=0)
    max_tilt_deg: float = option(45.0, "autopilot roll or pitch beyond this: attitude not believed, deg", min=1, max=90)
    max_gravity_error_deg: float = option(10.0, "vision and autopilot disagree on down by more than this: not believed, deg",
                                          min=0.1, max=180)
    max_age_s: float = option(0.5, "a frame not yet sent this long after its capture (the loop fell behind the camera) "
                                   "sends nothing: the filter would predict too far, s", min=0.01, max=10)


def _pts(seq) -> np.ndarray:
    out = []
    if seq is None:
        return np.zeros((0, 2))
    if isinstance(seq, np.ndarray):
        return seq.astype(float).reshape(-1, 2)
    for p in seq:
        if hasattr(p, "x") and hasattr(p, "y"):
            out.append((float(p.x), float(p.y)))
        else:
            out.append((float(p[0]), float(p[1])))
    return np.asarray(out, dtype=float).reshape(-1, 2)


def pad_size_px(frame_result) -> float:
    """Shortest side of the pad's outer quadrilateral in the image, px (from the bbox when no corners)."""
    obs = getattr(frame_result, "observation", None)
    corners = _pts(getattr(obs, "corners", None)) if obs is not None else np.zeros((0, 2))
    if len(corners) >= 4:
        c = corners[:4]
        sides = [np.linalg.norm(c[i] - c[(i + 1) % 4]) for i in range(4)]
        return float(min(sides))
    box = getattr(frame_result, "bbox", None)
    if box is not None:
        w = getattr(box, "w", None)
        h = getattr(box, "h", None)
        if w is None:
            w, h = box[2], box[3]
        return float(min(w, h))
    return 0.0


def pose_gates(frame_result, opt: GateOptions) -> list[str]:
    """Reasons not to believe one frame's pose (an empty list: believe it)."""
    if not getattr(frame_result, "found", False):
        return ["not found: " + str(getattr(frame_result, "reason", "") or "no pad")]
    pose = getattr(frame_result, "pose", None)
    if pose is None or not pose.ok:
        return ["pose failed: " + str(getattr(pose, "reason", "") if pose is not None else "no pose")]
    reasons = []
    t = np.asarray(pose.t_cam_pad, dtype=float).reshape(3)
    if not np.all(np.isfinite(t)):
        return ["pose not finite"]
    if t[2] < opt.min_distance_m:
        reasons.append(f"behind camera (z = {t[2]:.2f} m < {opt.min_distance_m:g} m)")
    elif float(np.linalg.norm(t)) > opt.max_distance_m:
        reasons.append(f"too far ({float(np.linalg.norm(t)):.1f} m > {opt.max_distance_m:g} m)")
    rms = float(pose.reprojection_rms_px)
    if not math.isfinite(rms) or rms > opt.max_reprojection_px:
        reasons.append(f"reprojection {rms:.2f} px > {opt.max_reprojection_px:g} px")
    size = pad_size_px(frame_result)
    if size < opt.min_pad_px:
        reasons.append(f"pad too small ({size:.0f} px < {opt.min_pad_px:g} px)")
    if getattr(pose, "attitude_used", False):
        g = float(getattr(pose, "gravity_error_deg", 0.0))
        if not math.isfinite(g) or g > opt.max_gravity_error_deg:
            reasons.append(f"gravity disagrees ({g:.1f} deg > {opt.max_gravity_error_deg:g} deg)")
    return reasons


def attitude_gates(att, opt: GateOptions) -> list[str]:
    """Reasons not to believe an attitude sample (roll, pitch, yaw radians) or its absence."""
    if att is None:
        return ["no attitude at capture time"]
    vals = (att.roll, att.pitch, att.yaw)
    if not all(math.isfinite(v) for v in vals):
        return ["attitude not finite"]
    lim = math.radians(opt.max_tilt_deg)
    if abs(att.roll) > lim or abs(att.pitch) > lim:
        return [f"attitude out of range (roll {math.degrees(att.roll):.0f}, pitch {math.degrees(att.pitch):.0f} deg)"]
    return []
