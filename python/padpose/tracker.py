"""Between frames: keep the last good ROI and skip the detector while the pad is held.

The pad is *held* when the last frame's corners were found and its pose reprojected within
``max_reprojection_px``; the next box is then the box of those corners (the corner stage grows it
into its search ROI itself, paper 2.4), and the corners are the corner stage's first guess (``step.prior``:
refined where the pad is now, they skip the outline search). When the pad is lost (corners not found, a large
reprojection error, or ``max_tracked`` frames in a row without the detector) the next frame goes
to the detector again.

    tracker = Tracker(Detector())
    for frame in frames:
        step = tracker.box_for(frame)            # step.source: "tracked" | "detector" | "none"
        if step.box is not None:
            result = estimate_frame(frame, step.box, camera, pad, prior_corners=step.prior)
            tracker.update(result)               # or update_from(found, corners, reprojection_px)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .gates import GateOptions

MAX_TRACKED = 0  # run the detector at least every this many frames while the pad is held (0: only when lost)

TRACKED = "tracked"
DETECTOR = "detector"
NONE = "none"


@dataclass
class TrackStep:
    """Where this frame's box came from: ``source`` is "tracked" (last good ROI, detector skipped),
    "detector" (fresh detection) or "none" (the detector found nothing)."""

    box: object | None          # padpose.Box in the frame's pixels, or None
    source: str
    score: float | None = None  # detector score (None when tracked)
    detections: list = field(default_factory=list)
    ms: float = 0.0             # time spent here (the detector when it ran)
    prior: list | None = None   # tracked: the held outline's 4 corners (refined first, ``detect_corners``)

    def candidates(self, n: int = 1) -> list:
        """The boxes to try, in order: the held box, or the detector's best ``n`` (the corner stage then
        verifies them one by one, ``padpose.pipeline.first_found``)."""
        if self.source == DETECTOR and self.detections:
            return [d.box for d in self.detections[:max(1, int(n))]]
        return [] if self.box is None else [self.box]

    def to_json(self) -> dict:
        b = self.box
        out = {"source": self.source, "score": self.score,
               "box": None if b is None else [round(b.x, 2), round(b.y, 2), round(b.w, 2), round(b.h, 2)],
               "ms": round(self.ms, 3)}
        if self.prior is not None:
            out["prior"] = [[float(u), float(v)] for u, v in self.prior]
        return out


class Tracker:
    def __init__(self, detector, *, max_reprojection_px: float = GateOptions.max_reprojection_px,
                 max_tracked: int = MAX_TRACKED,
                 margin: float = 1.0, min_size_px: float = 4.0):
        """detector: anything with ``detect(image) -> [Detection]`` (best first).

        max_reprojection_px: a pose reprojecting worse than this is not "held".
        max_tracked: run the detector at least every this many frames (0: only when lost).
        margin: the tracked box is the corners' box scaled by this about its centre.
        min_size_px: a tracked box smaller than this is treated as lost.
        """
        self.detector = detector
        self.max_reprojection_px = float(max_reprojection_px)
        self.max_tracked = int(max_tracked)
        self.margin = float(margin)
        self.min_size_px = float(min_size_px)
        self._held_box = None
        self._held_corners = None
        self._tracked_run = 0
        self.last: TrackStep | None = None
        self.stats = {TRACKED: 0, DETECTOR: 0, NONE: 0}

    @property
    def held(self) -> bool:
        return self._held_box is not None

    def reset(self) -> None:
        self._held_box = None
        self._tracked_run = 0

    def box_for(self, image: np.ndarray) -> TrackStep:
        """The box to search this frame: the held ROI, or the detector's best box."""
        if self._held_box is not None and (self.max_tracked <= 0 or self._tracked_run < self.max_tracked):
            self._tracked_run += 1
            step = TrackStep(self._held_box, TRACKED, prior=self._held_corners)
            self.stats[step.source] += 1
            self.last = step
            return step
        return self.detect_now(image)

    def detect_now(self, image: np.ndarray) -> TrackStep:
        """Runs the detector on this frame whatever is held: ``box_for``'s fallback, and what a caller
        does on the same frame when the held box did not give the pad (so a frame is not lost to a
        pad that moved out of the held box)."""
        t0 = time.perf_counter()
        dets = self.detector.detect(image)
        ms = 1e3 * (time.perf_counter() - t0)
        self._tracked_run = 0
        if dets:
            step = TrackStep(dets[0].box, DETECTOR, dets[0].score, dets, ms)
        else:
            step = TrackStep(None, NONE, None, [], ms)
        self.stats[step.source] += 1
        self.last = step
        return step

    def update_from(self, found: bool, corners_px=None, reprojection_px: float | None = None,
                    image_size: tuple[int, int] | None = None) -> bool:
        """Tells the tracker how the frame went; returns whether the pad is now held."""
        import padpose

        ok = bool(found) and corners_px is not None and reprojection_px is not None \
            and np.isfinite(reprojection_px) and reprojection_px <= self.max_reprojection_px
        if ok:
            c = np.asarray(corners_px, float).reshape(-1, 2)
            ok = c.shape[0] >= 4 and np.isfinite(c).all()
        if not ok:
            self._held_box = None
            return False
        x1, y1 = c.min(axis=0)
        x2, y2 = c.max(axis=0)
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        w, h = (x2 - x1) * self.margin, (y2 - y1) * self.margin
        if image_size is not None:
            W, H = image_size
            if x2 < 0 or y2 < 0 or x1 > W - 1 or y1 > H - 1:
                self._held_box = None
                return False
        if min(w, h) < self.min_size_px:
            self._held_box = None
            return False
        self._held_box = padpose.Box(cx - w / 2, cy - h / 2, w, h)
        self._held_corners = c[:4].tolist()
        return True

    def update(self, result) -> bool:
        """Reads a ``padpose.pipeline.FrameResult`` (found, observation.corners, pose.reprojection_rms_px)."""
        obs = getattr(result, "observation", None)
        pose = getattr(result, "pose", None)
        corners = getattr(obs, "corners", None) if obs is not None else None
        rep = getattr(pose, "reprojection_rms_px", None) if pose is not None and getattr(pose, "ok", True) else None
        return self.update_from(bool(getattr(result, "found", False)), corners, rep)
