"""Frame -> pose: the one pipeline every command runs.

:class:`Pipeline` composes the stages: a box (a given one, or the detector's candidates through the
tracker), the corner stage and the pose (the C++ core's), the second look, the detector again on the same
frame when a held box lost the pad, and the tracker's update. ``padpose run`` (the flight loop), ``demo``,
``estimate``, ``bench``, ``replay``, ``eval`` and the closed-loop simulation all call
``Pipeline.process``; nothing else wires the stages. :func:`estimate_frame` is its corner-and-pose step
for one box (what the evaluation suites score).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .gates import GateOptions
from .tracker import MAX_TRACKED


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
    step: "BoxStep | None" = None  # where the box came from (``Pipeline.process``)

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


def pad_options(pad, options=None):
    """The options of the stage that finds ``pad``'s points: ``options`` when it is that stage's type, else the
    stage's defaults (``_core.CornerOptions`` for a quadrant pad, ``MarkerOptions`` for an ArUco or AprilTag,
    ``TemplateOptions`` for a template)."""
    kind = pad.kind
    if kind in (_core.PadKind.aruco, _core.PadKind.apriltag):
        want = _core.MarkerOptions
    elif kind == _core.PadKind.template:
        want = _core.TemplateOptions
    else:
        want = _core.CornerOptions
    return options if isinstance(options, want) else want()


def observe_pad(image, box, camera, pad, options=None, prior_corners=None, attitude=None, pose_options=None):
    """``pad``'s image points inside ``box``: the stage its kind needs (``_core.detect_corners`` for the quadrant
    pad, ``detect_marker`` for ArUco and AprilTag markers, ``detect_template`` for any other picture), each
    giving a ``PadObservation`` (corners TL TR BR BL, points with their ids and 1-sigmas). ``attitude`` (None or
    ``_core.Attitude``, with ``pose_options``' mount and attitude sigma): the corner stage of the quadrant pad keeps
    only outlines the pose stage takes under that tilt (and, with ``CornerOptions.attitude_yaw_steps`` > 0, tries
    the outlines the tilt predicts in the box when no candidate gives the pad)."""
    opt = pad_options(pad, options)
    kind = pad.kind
    if kind in (_core.PadKind.aruco, _core.PadKind.apriltag):
        return _core.detect_marker(image, box, camera, pad, opt, prior_corners)
    if kind == _core.PadKind.template:
        return _core.detect_template(image, box, camera, pad, opt, prior_corners)
    return _core.detect_corners(image, box, camera, pad, opt, prior_corners, attitude, pose_options)


SECOND_LOOK = 1.15  # a box the corner stage refuses is tried once more, grown this much about its centre,
SECOND_LOOK_MIN_PX = 16.0  # when its longer side is at least this (the flight loop sends nothing smaller)


def estimate_frame(image, box, camera, pad, attitude=None, corner_options=None, pose_options=None,
                   detect_ms=0.0, prior_corners=None, second_look: float | None = SECOND_LOOK) -> FrameResult:
    """Corners inside ``box`` (x, y, w, h pixels) and the camera pose, for any pad kind (``observe_pad``;
    ``corner_options``: that stage's options, see ``pad_options``). ``attitude``: None or
    ``_core.Attitude`` (radians). ``prior_corners``: a tracked frame's last outline (``TrackStep.prior``),
    refined first. Bad input raises ValueError; "no pad here" is ``found=False``.

    ``second_look``: when a box without a prior, ``SECOND_LOOK_MIN_PX`` or more on its longer side, gives
    no pad, the same frame is tried once more with the box grown by this factor about its centre and
    clipped to the image (``_core.roi_from_box``; None or <= 1: not). At 20-30 px the corner stage
    depends on its exact ROI: on the detector's test renders it refused 10 right boxes of pads >= 16 px,
    and took 5 of them at 1.15x. The second result passes the same checks; its ``bbox`` is the grown
    box, and the same box in gives the same result out (replay). Smaller boxes get
    no second look: on 1000 pad-free test renders the one false pose it gave came from a 13 x 12 px box."""
    copt = pad_options(pad, corner_options)
    popt = pose_options or _core.PoseOptions()

    def stages(b, ms):
        return run_stages(
            b,
            lambda bb: observe_pad(image, bb, camera, pad, copt, prior_corners, attitude, popt),
            lambda obs: _core.estimate_pose(obs, camera, pad, attitude, popt),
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


# ----------------------------------------------------------------------------- boxes and where they came from
METHODS = tuple(_core.CornerMethod.__members__)  # the corner methods, as the core names them (CornerMethod)
DEFAULT_METHOD = METHODS[0]
METHOD_HELP = ("lines (sub-pixel, colour-labelled), paper (the seed paper's Canny+Hough+Harris) or sharp "
               "(Sharp et al.: threshold, components, convex corners)")

GIVEN, TRACKED, DETECTOR, NONE, EDGES = "given", "tracked", "detector", "none", "edges"
EDGE_TRACK_FRAMES = 3  # the edge tracker takes over for at most this many frames after the last find
OUTLINE_FRAMES = 3  # a template pad lost: its last found outline starts the alignment for this many frames after


@dataclass
class BoxStep:
    """Where a frame's box came from, as the flight log records it (``to_json``)."""

    source: str                       # given | tracked | detector | none | edges (the edge tracker, no box)
    box: object | None = None         # the padpose.Box the result came from (the box replay must use)
    score: float | None = None        # the detector's score of that box
    ms: float = 0.0                   # the detector's time on this frame, ms
    prior: list | None = None         # tracked: the held outline, refined first
    candidates_tried: int = 0         # of the detector's boxes, how many the corner stage tried
    fallback_from: str | None = None  # "tracked": the held box lost the pad and the detector ran on this frame
    detector_runs: int = 0            # the detector's runs so far in this pipeline
    reason: str = ""                  # why there is no box
    edges_refused: str | None = None  # the edge tracker was tried on this frame and refused it: why

    def to_json(self) -> dict:
        out: dict = {"source": self.source, "score": self.score, "ms": round(self.ms, 3)}
        if self.box is not None:
            b = self.box
            out["box"] = [float(b.x), float(b.y), float(b.w), float(b.h)]
        if self.prior is not None:
            out["prior"] = [[float(u), float(v)] for u, v in self.prior]
        if self.candidates_tried > 1:
            out["candidates_tried"] = self.candidates_tried
        if self.fallback_from:
            out["fallback_from"] = self.fallback_from
        if self.source != GIVEN:
            out["detector_runs"] = self.detector_runs
        if self.reason:
            out["reason"] = self.reason
        if self.edges_refused:
            out["edges_refused"] = self.edges_refused
        return out


class TruthBoxes:
    """Boxes from a simulator truth file (JSON lines ``{"index": i, "name": "...", "bbox": [x, y, w, h]}``
    or one JSON list of such records). Matched to frames by file name, else by index (``set_frame``). A
    stand-in for the detector in tests and simulated flights; it does not test detection."""

    def __init__(self, path):
        import json
        from pathlib import Path

        text = Path(path).read_text(encoding="utf-8").strip()
        recs = json.loads(text) if text.startswith("[") else [json.loads(x) for x in text.splitlines() if x.strip()]
        self.by_name = {r["name"]: r for r in recs if r.get("name")}
        self.by_index = {int(r["index"]): r for r in recs if "index" in r}
        self._frame = None

    def set_frame(self, frame) -> None:
        self._frame = frame

    def detect(self, image):
        from .detect import Detection

        f = self._frame
        r = None
        if f is not None:
            r = self.by_name.get(f.name) if f.name else None
            if r is None:
                r = self.by_index.get(int(f.index))
        if r is None or not r.get("bbox"):
            return []
        x, y, w, h = (float(v) for v in r["bbox"])
        return [Detection(x, y, w, h, 1.0)]


class NoDetector:
    """Stands in when no detector can be loaded: every frame is "no detector" (nothing is sent)."""

    def __init__(self, reason: str):
        self.reason = reason

    def detect(self, image):
        return []


class WholeFrame:
    """A "detector" whose one box is the whole frame: for a pad no detector was trained on (a template or a
    marker), the pad stage searches the frame, and the tracker then holds the pad's own box."""

    def detect(self, image):
        from .detect import Detection

        h, w = np.asarray(image).shape[:2]
        return [Detection(0.0, 0.0, float(w), float(h), 1.0)]


def make_box_source(model: str | None, min_score: float | None = None):
    """(box provider, description). ``truth:FILE`` -> TruthBoxes; ``whole-frame`` -> WholeFrame; otherwise the ONNX detector with its
    threshold lowered to ``min_score`` (default ``padpose.detect.CANDIDATE_SCORE``: its boxes are candidates
    the corner stage verifies), or NoDetector with the reason when it cannot be loaded."""
    if model and model.startswith("truth:"):
        return TruthBoxes(model[len("truth:"):]), "truth boxes " + model[len("truth:"):]
    if model == "whole-frame":
        return WholeFrame(), "the whole frame (no detector)"
    try:
        from padpose import detect  # noqa: PLC0415 - optional: needs onnxruntime and a model
    except ImportError as exc:
        return NoDetector(f"no detector: padpose.detect cannot be imported ({exc})"), "none"
    try:
        det = detect.candidate_detector(model, detect.CANDIDATE_SCORE if min_score is None else min_score)
    except (ValueError, ImportError, OSError) as exc:
        return NoDetector(f"no detector: {exc}"), "none"
    return det, f"ONNX {getattr(det, 'path', model)}"


# ----------------------------------------------------------------------------- the pipeline
class Pipeline:
    """Frame -> :class:`FrameResult`, the same for every command.

    ``detector``: anything with ``detect(image) -> [Detection]`` (best first; ``TruthBoxes``,
    ``NoDetector``, the ONNX detector) or None (boxes are then always given). ``track``: hold the pad's
    box between frames (``padpose.tracker.Tracker``: the detector runs only when the pad is lost, or every
    ``max_tracked`` frames) -- off for a truth or no detector. ``candidates``: the detector's boxes the
    corner stage tries, best first, until one is a pad. ``method``: one of ``METHODS`` (the core's
    ``CornerMethod``); ``corner_options``, when given, are used as they are (their method included).

    ``edge_track``: when the held pad is not found by its corners (below about 1.5 m it overfills the view),
    its pose is refined from the edges that are still in view, from the last found pose, for up to
    ``EDGE_TRACK_FRAMES`` frames (:func:`track_frame`; with a rangefinder's distance when an outer side is
    not in view)."""

    def __init__(self, camera, pad, *, method: str = DEFAULT_METHOD, detector=None, track: bool = True,
                 candidates: int | None = None, corner_options=None, pose_options=None,
                 second_look: float | None = SECOND_LOOK, max_tracked: int = MAX_TRACKED, margin: float = 1.0,
                 max_reprojection_px: float = GateOptions.max_reprojection_px, edge_track: bool = True,
                 edge_options=None):
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        from .detect import CANDIDATES

        self.camera = camera
        self.pad = pad
        self.method = method
        self.detector = detector
        self.candidates = CANDIDATES if candidates is None else max(1, int(candidates))
        self.pose_options = pose_options or _core.PoseOptions()
        if pad.kind != _core.PadKind.quadrant:
            if method == "sharp":
                raise ValueError(f"method sharp finds quadrant pads only, not a {_core.pad_kind_name(pad.kind)} pad")
            corner_options = pad_options(pad, corner_options)
        elif corner_options is None:
            corner_options = _core.CornerOptions()
            corner_options.method = getattr(_core.CornerMethod, method)
        self.corner_options = corner_options
        # Sharp et al.'s method takes one look at a box, as it is scored against the others.
        self.second_look = None if method == "sharp" else second_look
        self.tracker = None
        if track and detector is not None and not isinstance(detector, (TruthBoxes, NoDetector)):
            from .tracker import Tracker

            self.tracker = Tracker(detector, max_reprojection_px=max_reprojection_px, max_tracked=max_tracked,
                                   margin=margin)
        self.detector_runs = 0
        self.edge_track = bool(edge_track) and method != "sharp" and pad.has_quadrants()
        self.edge_options = edge_options
        self._last_pose = None        # the last found pose, the edge tracker's prior
        self._last_outline = None     # its four corners (a template pad's re-acquisition start)
        self._since_found = 1 << 30   # frames since it
        self._edges_first = False     # the last find was the edge tracker's, or its outline left the image
        self._edges_refused = None    # why the edge tracker refused this frame

    def reset(self) -> None:
        """Forget the held pad (the next frame goes to the detector)."""
        if self.tracker is not None:
            self.tracker.reset()
        self._last_pose = None
        self._last_outline = None
        self._since_found = 1 << 30

    def _remember(self, res: FrameResult, shape=None) -> FrameResult:
        if res.found and res.pose is not None:
            self._last_pose, self._since_found = res.pose, 0
            c = np.asarray(getattr(res.observation, "corners", []), float).reshape(-1, 2)
            self._last_outline = c[:4].tolist() if len(c) >= 4 and np.isfinite(c[:4]).all() else None
            outside = shape is not None and len(c) and (c.min() < 0 or (c[:, 0] > shape[1] - 1).any()
                                                         or (c[:, 1] > shape[0] - 1).any())
            self._edges_first = res.step is not None and res.step.source == EDGES or bool(outside)
        else:
            self._since_found += 1
            self._edges_first = False
        return res

    def _track_edges(self, image, attitude, range_m) -> FrameResult | None:
        """The edge tracker from the last found pose, or None when it is not to be tried."""
        if not self.edge_track or self._last_pose is None or self._since_found >= EDGE_TRACK_FRAMES:
            return None
        try:
            res = track_frame(image, self.camera, self.pad, self._last_pose, attitude, range_m, self.pose_options,
                              self.edge_options)
        except ValueError:
            return None
        res.step = BoxStep(EDGES, reason="" if res.found else res.reason)
        self._edges_refused = None if res.found else res.reason
        return res

    def estimate(self, image, box, attitude=None, prior=None) -> FrameResult:
        """Corners and pose in one box by the pipeline's method (no detector, no tracker)."""
        return estimate_frame(image, box, self.camera, self.pad, attitude=attitude, corner_options=self.corner_options,
                              pose_options=self.pose_options, prior_corners=prior, second_look=self.second_look)

    def process(self, image, attitude=None, box=None, prior=None, range_m=None) -> FrameResult:
        """One frame. ``attitude``: None or ``_core.Attitude`` (radians: roll and pitch are the pose's
        prior). ``box`` (x, y, w, h or a Box): use it, with ``prior`` (a held outline) refined first; else
        the tracker's held box or the detector's candidates, and the edge tracker for a held pad the corners
        do not give (``range_m``: the rangefinder's distance, see :func:`track_frame`). The result's ``step``
        says where its box came from; a frame without a box is ``found=False`` with the reason."""
        if box is not None:
            b = _box(box)
            res = self.estimate(image, b, attitude, prior)
            res.step = BoxStep(GIVEN, b, prior=prior)
            return res
        self._edges_refused = None
        if self._edges_first:
            # The pad overfills the view: its edges first (the corner stage would refuse it after a search).
            edges = self._track_edges(image, attitude, range_m)
            if edges is not None and edges.found:
                return self._after_edges(edges, np.asarray(image).shape)
        if self.detector is None:
            return FrameResult(False, "no box: no detector and no box given", step=BoxStep(NONE, reason="no detector"))
        if isinstance(self.detector, NoDetector):
            return FrameResult(False, self.detector.reason, step=BoxStep(NONE, reason=self.detector.reason))
        if self.tracker is not None:
            ts = self.tracker.box_for(image)
            step = BoxStep(ts.source, ts.box, ts.score, ts.ms, ts.prior)
            boxes = ts.candidates(self.candidates)
            dets = ts.detections
        else:
            t0 = time.perf_counter()
            dets = self.detector.detect(image)
            step = BoxStep(DETECTOR if dets else NONE, dets[0].box if dets else None,
                           dets[0].score if dets else None, 1e3 * (time.perf_counter() - t0))
            boxes = [d.box for d in dets[:self.candidates]]
        self.detector_runs += int(step.source != TRACKED)
        if not boxes:
            edges = None if self._edges_first else self._track_edges(image, attitude, range_m)
            if edges is not None and edges.found:
                return self._after_edges(edges, np.asarray(image).shape)
            step.reason = "the detector found nothing"
            step.detector_runs = self.detector_runs
            step.edges_refused = self._edges_refused
            return self._remember(FrameResult(False, "no box: the detector found nothing", step=step))

        def estimate(b, outline=None):
            return self.estimate(image, b, attitude, outline)

        def redetect():
            # The pad left the held box (fast motion): the detector on this same frame, not the next.
            nonlocal dets
            ts2 = self.tracker.detect_now(image)
            self.detector_runs += 1
            step.source, step.score, step.ms = ts2.source, ts2.score, step.ms + ts2.ms
            step.fallback_from, step.prior = TRACKED, None
            dets = ts2.detections
            return ts2.candidates(self.candidates)

        tracked = step.source == TRACKED
        res, k, tried, _ = first_found_or_redetect(boxes, estimate, step.prior if tracked else None,
                                                   redetect if tracked else None)
        if res is None:  # the detector ran again and found nothing
            res = FrameResult(False, "no box: the detector found nothing")
        if not res.found and tried and self.pad.kind == _core.PadKind.template and self._last_outline is not None \
                and self._since_found < OUTLINE_FRAMES and self._last_outline != step.prior:
            # A template pad lost (a smeared frame, or its last pose reprojected too far to be held): the alignment
            # starts once more from the last found outline, in the box just tried; the correlation and the pose's
            # bound verify it as they do any other start.
            again = estimate(tried[k if k >= 0 else 0], self._last_outline)
            if again.found:
                res = again
        step.detector_runs = self.detector_runs
        if tried:
            step.box = tried[k]
            if len(tried) > 1:
                step.candidates_tried = len(tried) if not res.found else k + 1
            if k > 0 and dets and k < len(dets):
                step.score = float(dets[k].score)
        res.step = step
        res.ms["detect"] = step.ms
        step.edges_refused = self._edges_refused
        if not res.found and not self._edges_first:
            edges = self._track_edges(image, attitude, range_m)
            if edges is not None and edges.found:
                edges.ms["detect"] = step.ms
                return self._after_edges(edges, np.asarray(image).shape)
            step.edges_refused = self._edges_refused
        if self.tracker is not None:
            self.tracker.update(res)
        return self._remember(res, np.asarray(image).shape)

    def _after_edges(self, res: FrameResult, shape) -> FrameResult:
        res.step.detector_runs = self.detector_runs
        if self.tracker is not None:
            self.tracker.update(res)  # the held box follows the pad's projected outline, partly outside the image
        return self._remember(res, shape)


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
