"""Frame + box -> pose: the one call the CLI, the loop and the evaluation share.

ROI, corners and pose run in the C++ core; this module only composes them and times each stage.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import _core


@dataclass
class FrameResult:
    """What one frame gave. ``pose`` is set only when ``found``."""

    found: bool
    reason: str = ""
    bbox: list | None = None
    observation: object | None = None  # _core.PadObservation
    pose: object | None = None  # _core.PoseEstimate
    ms: dict = field(default_factory=dict)
    second_look: bool = False  # found only with the box grown (``estimate_frame(second_look=)``)

    def to_json(self, image=None) -> dict:
        """The CLI contract: one JSON object per image."""
        out: dict = {"image": image} if image is not None else {}
        out["found"] = bool(self.found)
        if not self.found:
            out["reason"] = self.reason
            if self.bbox is not None:
                out["bbox"] = [round(float(v), 3) for v in self.bbox]
            return out
        p = self.pose
        out.update({
            "bbox": [round(float(v), 3) for v in self.bbox],
            "corners_px": np.round(self.observation.corners, 4).tolist(),
            "labelled": bool(self.observation.labelled),
            "n_points": int(p.n_points),
            "position_m": np.round(p.position_m, 5).tolist(),
            "t_cam_pad_m": np.round(p.t_cam_pad, 5).tolist(),
            "R_pad_cam": np.round(p.R_pad_cam, 6).tolist(),
            "rpy_deg": np.round(p.rpy_deg, 4).tolist(),
            "reprojection_rms_px": round(float(p.reprojection_rms_px), 4),
            "position_cov_m2": np.asarray(p.position_cov).round(8).tolist(),
            "attitude_used": bool(p.attitude_used),
            "ms": {k: round(v, 3) for k, v in self.ms.items()},
        })
        return out


def _box(b):
    if isinstance(b, _core.Box):
        return b
    vals = [float(v) for v in b]
    if len(vals) != 4:
        raise ValueError("bbox needs 4 numbers: x, y, w, h")
    return _core.Box(*vals)


def run_stages(box, find_corners, solve_pose, detect_ms=0.0) -> FrameResult:
    """Runs a corner stage ``find_corners(box) -> PadObservation`` and a pose stage
    ``solve_pose(observation) -> PoseEstimate``, times both, and applies the rules every method shares:
    no corners or no pose is ``found=False`` with the stage's reason, and a non-finite pose is never
    reported as found."""
    box = _box(box)
    bbox = [box.x, box.y, box.w, box.h]
    t0 = time.perf_counter()
    obs = find_corners(box)
    t1 = time.perf_counter()
    ms = {"detect": float(detect_ms), "corners": (t1 - t0) * 1e3}
    if not obs.found:
        return FrameResult(False, obs.reason, bbox, obs, None, ms)
    pose = solve_pose(obs)
    ms["pose"] = (time.perf_counter() - t1) * 1e3
    if not pose.ok:
        return FrameResult(False, pose.reason, bbox, obs, pose, ms)
    if not all(math.isfinite(v) for v in np.asarray(pose.position_m)):
        return FrameResult(False, "pose is not finite", bbox, obs, pose, ms)
    return FrameResult(True, "", bbox, obs, pose, ms)


def first_found(boxes, estimate) -> tuple[FrameResult | None, int]:
    """The corner stage as the detector's verifier: ``estimate(box) -> FrameResult`` on each candidate box
    in order (best score first) until one is found. Returns that result and its index; when none is found,
    the first box's result and 0; ``(None, -1)`` for no boxes. A box the core rejects as bad input
    (ValueError) is a not-found result with the message, and the next box is tried."""
    first = None
    for k, b in enumerate(boxes):
        try:
            res = estimate(b)
        except ValueError as exc:
            res = FrameResult(False, f"estimate failed: {exc}", None if b is None else [float(v) for v in _bbox(b)])
        if res.found:
            return res, k
        if first is None:
            first = res
    return first, (0 if first is not None else -1)


def first_found_or_redetect(boxes, estimate, held=None, redetect=None):
    """``first_found`` for one frame of a tracked flight: the boxes are tried with ``estimate(box,
    held)`` (a tracked box comes with its held outline, refined first); when none gives the pad and
    ``redetect`` is given (the boxes were the tracker's held box), ``redetect() -> boxes`` runs the
    detector on this same frame and its boxes are tried without the outline, so a frame is not lost
    to a pad that moved out of the held box. Returns (result, index, the boxes that index is into,
    whether the detector was run again)."""
    res, k = first_found(boxes, lambda b: estimate(b, held))
    if redetect is None or (res is not None and res.found):
        return res, k, boxes, False
    again = redetect()
    if again:
        boxes = again
        res, k = first_found(boxes, estimate)
    return res, k, boxes, True


def _bbox(b):
    if isinstance(b, _core.Box):
        return [b.x, b.y, b.w, b.h]
    return list(b)


SECOND_LOOK = 1.15  # a box the corner stage refuses is tried once more, grown this much about its centre,
SECOND_LOOK_MIN_PX = 16.0  # when its longer side is at least this (the flight loop sends nothing smaller)


def estimate_frame(image, box, camera, pad, attitude=None, corner_options=None, pose_options=None,
                   detect_ms=0.0, prior_corners=None, second_look: float | None = SECOND_LOOK) -> FrameResult:
    """Corners inside ``box`` (x, y, w, h pixels) and the camera pose. ``attitude``: None or
    ``_core.Attitude`` (radians). ``prior_corners``: a tracked frame's last outline (``TrackStep.prior``),
    refined first. Bad input raises ValueError; "no pad here" is ``found=False``.

    ``second_look``: when a box without a prior, ``SECOND_LOOK_MIN_PX`` or more on its longer side, gives
    no pad, the same frame is tried once more with the box grown by this factor about its centre and
    clipped to the image (``_core.roi_from_box``; None or <= 1: not). At 20-30 px the corner stage
    depends on its exact ROI: on the detector's test renders it refused 10 right boxes of pads >= 16 px,
    and took 5 of them at 1.15x. The second result passes the same checks; its ``bbox`` is the grown
    box, and the same box in gives the same result out (replay). Smaller boxes get
    no second look: on 1000 pad-free test renders the one false pose it gave came from a 13 x 12 px box."""
    copt = corner_options or _core.CornerOptions()
    popt = pose_options or _core.PoseOptions()
    model = np.asarray(pad.points())

    def stages(b, ms):
        return run_stages(
            b,
            lambda bb: _core.detect_corners(image, bb, camera, pad, copt, prior_corners),
            lambda obs: _core.estimate_pose(obs.points, model[list(obs.point_ids)], camera, attitude, popt,
                                            list(obs.point_sigma_px) or None),
            ms)

    res = stages(box, detect_ms)
    if res.found or prior_corners is not None or not second_look or second_look <= 1.0 \
            or max(res.bbox[2], res.bbox[3]) < SECOND_LOOK_MIN_PX:
        return res
    h, w = np.asarray(image).shape[:2]
    try:  # the box grown about its centre and clipped to the image, as the core grows its corner ROI
        again = stages(_core.roi_from_box(_box(box), float(second_look), w, h), detect_ms)
    except ValueError:  # the grown box is not one the core takes: the first answer stands
        return res
    again.ms["corners"] = again.ms.get("corners", 0.0) + res.ms.get("corners", 0.0)
    again.ms["pose"] = again.ms.get("pose", 0.0) + res.ms.get("pose", 0.0)
    if not again.found:
        res.ms = again.ms  # the first attempt's reason, both attempts' time
        return res
    again.second_look = True
    return again


RANGE_SIGMA_FRAC = 0.02  # a bare range_m number gets this 1-sigma, as a fraction of the distance (small lidars:
RANGE_SIGMA_MIN_M = 0.02  # about 2 %), and never less than this, m (their centimetre floor near the ground)


def _range_reading(range_m):
    if range_m is None or isinstance(range_m, _core.RangeReading):
        return range_m
    if isinstance(range_m, (tuple, list)):
        if len(range_m) != 2:
            raise ValueError("range_m needs (distance_m, sigma_m), a number or a RangeReading")
        d, s = (float(v) for v in range_m)
    else:
        try:
            d = float(range_m)
        except (TypeError, ValueError):
            raise ValueError(f"range_m must be a number, (distance_m, sigma_m) or a RangeReading, "
                             f"got {type(range_m).__name__}") from None
        s = max(RANGE_SIGMA_FRAC * d, RANGE_SIGMA_MIN_M) if math.isfinite(d) else d
    return _core.RangeReading(d, s)  # the core refuses a distance or sigma that is not positive and finite


def _prior_pose(prior):
    if isinstance(prior, FrameResult) and not prior.found:
        raise ValueError(f"prior is a frame where the pad was not found ({prior.reason or 'no pose'})")
    pose = prior.pose if isinstance(prior, FrameResult) else prior
    if pose is not None and hasattr(pose, "R_cam_pad") and hasattr(pose, "t_cam_pad"):
        return np.asarray(pose.R_cam_pad, float), np.asarray(pose.t_cam_pad, float)
    if isinstance(prior, (tuple, list)) and len(prior) == 2:
        try:
            return np.asarray(prior[0], float), np.asarray(prior[1], float)
        except (TypeError, ValueError):
            pass
    raise ValueError("prior must be a pose (R_cam_pad, t_cam_pad: a PoseEstimate, a FrameResult with a pose, "
                     f"or a pair), got {type(prior).__name__}")


def track_frame(image, camera, pad, prior, attitude=None, range_m=None, pose_options=None,
                options=None) -> FrameResult:
    """The pad's pose from its edges near a predicted pose (``_core.track_edges``): for a tracked frame, also
    when the pad overfills the view (below about 1.5 m on the Pi camera) and the corner stage has no outline.

    ``prior``: the prediction, a ``_core.PoseEstimate`` (the last frame's pose or a filter's), a found
    ``FrameResult``, or a pair ``(R_cam_pad, t_cam_pad)``. ``attitude``: None or ``_core.Attitude`` (radians):
    roll and pitch become a prior of ``pose_options.attitude_sigma_deg``. ``range_m``: the rangefinder's
    distance along the body's down axis: None, a ``_core.RangeReading``, ``(distance_m, sigma_m)``, or a number
    (1-sigma ``RANGE_SIGMA_FRAC`` of it, at least ``RANGE_SIGMA_MIN_M``). Without an outer side of the pad in
    view the inner lines do not fix the distance, and without a range the frame is refused. ``options``:
    ``_core.EdgeTrackOptions``.

    Returns a ``FrameResult`` as ``estimate_frame`` does: ``observation`` is the ``_core.EdgeTrack`` (its
    ``corners`` are the pad's four corners through the pose, also outside the image, for
    ``padpose.gates.pad_size_px`` and the tracker; ``edge_points`` per edge), ``bbox`` the part of the image the
    pad covers, ``ms`` ``{"track": ...}``. Bad input raises ValueError; a pad that is not where predicted, or
    edges that do not fix the pose, is ``found=False`` with the reason."""
    R, t = _prior_pose(prior)
    rr = _range_reading(range_m)
    popt = pose_options or _core.PoseOptions()
    eopt = options or _core.EdgeTrackOptions()
    t0 = time.perf_counter()
    tr = _core.track_edges(image, camera, pad, R, t, attitude, rr, eopt, popt)
    ms = {"track": (time.perf_counter() - t0) * 1e3}
    bbox = None
    c = np.asarray(tr.corners, float)
    c = c[np.isfinite(c).all(axis=1)]
    if len(c):
        h, w = np.asarray(image).shape[:2]
        x0, y0 = np.clip(c.min(axis=0), [0, 0], [w - 1, h - 1])
        x1, y1 = np.clip(c.max(axis=0), [0, 0], [w - 1, h - 1])
        bbox = [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]
    pose = tr.pose
    if not tr.found:
        return FrameResult(False, tr.reason, bbox, tr, pose, ms)
    if not all(math.isfinite(v) for v in np.asarray(pose.position_m)) or bbox is None:
        return FrameResult(False, "pose is not finite", bbox, tr, pose, ms)
    return FrameResult(True, "", bbox, tr, pose, ms)
