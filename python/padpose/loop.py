"""The frame loop that flies: source -> box -> corners and pose -> gates and filter -> MAVLink -> log.

One frame at a time (paper, Fig. 1, with the attitude prior of the core issue):

1. the frame arrives stamped at capture (:mod:`padpose.sources`);
2. activation: always, near the GPS landing point, or while the autopilot is in LAND/RTL;
3. a box for the pad: the ONNX detector through the tracker (``padpose.detect``/``padpose.tracker``,
   imported only here), or any object with ``detect(image)``; ``TruthBoxes`` takes the simulator's
   truth boxes instead (tests and simulated flights: the detector is then *not* exercised);
4. roll and pitch from the autopilot, interpolated at the capture time (:mod:`padpose.mavlink`);
5. ``padpose.pipeline.estimate_frame``: corners and pose;
6. gates (:mod:`padpose.gates`) and the constant-velocity Kalman filter (:mod:`padpose.filter`),
   whose innovation gate rejects jumps; a new track sends nothing until it is confirmed;
7. LANDING_TARGET predicted to the send time, in the autopilot's convention;
8. one JSON record per frame in the flight log (:mod:`padpose.flightlog`).

Every failure of one frame (unreadable, no box, no attitude, gated) is recorded with its reason and
the loop goes on; only the source's end (or Ctrl-C) stops it.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .filter import ConstantVelocityKF, FilterOptions
from .gates import GateOptions, attitude_gates, pose_gates


# ----------------------------------------------------------------------------- box providers
class _Box(SimpleNamespace):
    pass


class TruthBoxes:
    """Boxes from a simulator truth file (JSON lines ``{"index": i, "name": "...", "bbox": [x, y, w, h]}``
    or one JSON list of such records). Matched to frames by file name, else by index. This is a stand-in
    for the detector in tests and simulated flights; it does not test detection."""

    def __init__(self, path: str | Path):
        text = Path(path).read_text(encoding="utf-8").strip()
        recs = json.loads(text) if text.startswith("[") else [json.loads(x) for x in text.splitlines() if x.strip()]
        self.by_name = {r["name"]: r for r in recs if r.get("name")}
        self.by_index = {int(r["index"]): r for r in recs if "index" in r}
        self._frame = None

    def set_frame(self, frame) -> None:
        self._frame = frame

    def detect(self, image):
        import padpose

        f = self._frame
        r = None
        if f is not None:
            r = self.by_name.get(f.name) if f.name else None
            if r is None:
                r = self.by_index.get(int(f.index))
        if r is None or not r.get("bbox"):
            return []
        x, y, w, h = (float(v) for v in r["bbox"])
        return [_Box(box=padpose.Box(x, y, w, h), score=1.0, x=x, y=y, w=w, h=h)]


class NoDetector:
    """Stands in when no detector can be loaded: every frame is "no detector" (nothing is sent)."""

    def __init__(self, reason: str):
        self.reason = reason

    def detect(self, image):
        return []


def make_box_source(model: str | None, min_score: float | None = None):
    """(box provider, description). ``truth:FILE`` -> TruthBoxes; otherwise the ONNX detector with its
    threshold lowered to ``min_score`` (default ``padpose.detect.CANDIDATE_SCORE``; its boxes are candidates the corner stage verifies), or
    NoDetector with the reason when it cannot be loaded (the loop then reports "no detector")."""
    if model and model.startswith("truth:"):
        return TruthBoxes(model[len("truth:"):]), "truth boxes " + model[len("truth:"):]
    try:
        from padpose import detect  # noqa: PLC0415 - optional: needs onnxruntime and a model
    except ImportError as exc:
        return NoDetector(f"no detector: padpose.detect cannot be imported ({exc})"), "none"
    try:
        det = detect.candidate_detector(model, detect.CANDIDATE_SCORE if min_score is None else min_score)
    except (ValueError, ImportError, OSError) as exc:
        return NoDetector(f"no detector: {exc}"), "none"
    return det, f"ONNX {getattr(det, 'path', model)}"


# ----------------------------------------------------------------------------- estimate
METHODS = ("lines", "paper", "sharp")


def _estimate(img, box, camera, pad, attitude, pose_options, method="lines", prior_corners=None):
    """Frame + box -> FrameResult by the chosen corner method (as ``padpose estimate --method``);
    ``prior_corners``: a tracked frame's last outline (used by the lines method's corner stage)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    if method == "sharp":
        from padpose.sharp import estimate_frame_sharp  # noqa: PLC0415

        return estimate_frame_sharp(img, box, camera, pad, attitude, pose_options=pose_options)
    from padpose import _core
    from padpose.pipeline import estimate_frame  # noqa: PLC0415 - the lead's composition

    copt = _core.CornerOptions()
    copt.method = getattr(_core.CornerMethod, method)
    return estimate_frame(img, box, camera, pad, attitude=attitude, corner_options=copt, pose_options=pose_options,
                          prior_corners=prior_corners)


# ----------------------------------------------------------------------------- activation
def haversine_m(lat1, lon1, lat2, lon2) -> float:
    r = 6371008.8
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(math.sqrt(min(1.0, a)))


class Activation:
    """When the loop looks for the pad (paper: detection starts near the landing point).

    ``always``; ``gps``: once GLOBAL_POSITION_INT puts the vehicle within ``within_m`` of ``land_at``
    (latched: it stays on); ``autopilot_mode``: while the HEARTBEAT's flight mode is one of ``modes``
    (LAND, RTL); ``gps_or_mode``: either. ``reason`` says why the last frame was (not) used.
    """

    def __init__(self, cfg: dict):
        self.mode = cfg["activation.mode"]
        self.land_at = cfg["activation.land_at"]
        self.within_m = cfg["activation.within_m"]
        self.modes = set(cfg["activation.modes"])
        self.gps_latched = False
        self.reason = ""

    def _gps(self, link, t: float) -> bool:
        if self.gps_latched:
            self.reason = f"within {self.within_m:g} m of the landing point"
            return True
        g = link.global_position_at(t)
        if g is None:
            g = link.global_pos.latest()[1]
        if g is None:
            self.reason = "no GPS position (GLOBAL_POSITION_INT) yet"
            return False
        d = haversine_m(g[0], g[1], self.land_at[0], self.land_at[1])
        if d <= self.within_m:
            self.gps_latched = True
            self.reason = f"{d:.2f} m from the landing point, within {self.within_m:g} m"
            return True
        self.reason = f"{d:.2f} m from the landing point, starts within {self.within_m:g} m"
        return False

    def _flight_mode(self, link, t: float) -> bool:
        # The mode announced before the frame's capture (a frame taken before the switch to LAND is not used).
        mode = link.mode_at(t) if hasattr(link, "mode_at") else link.mode
        if not mode:
            self.reason = "no flight mode from the autopilot's HEARTBEAT yet"
            return False
        ok = mode.upper() in self.modes
        self.reason = f"mode {mode}" + ("" if ok else f", starts in {' or '.join(sorted(self.modes))}")
        return ok

    def active(self, link, t: float) -> bool:
        if self.mode == "always":
            self.reason = "always"
            return True
        if link is None:
            self.reason = "no MAVLink link to activate from"
            return False
        ok = False
        why = []
        if self.mode in ("gps", "gps_or_mode"):
            ok = self._gps(link, t)
            why.append(self.reason)
        if not ok and self.mode in ("autopilot_mode", "gps_or_mode"):
            ok = self._flight_mode(link, t)
            why.append(self.reason)
        self.reason = "; ".join(why)
        return ok


# ----------------------------------------------------------------------------- the loop
@dataclass
class LoopStats:
    frames: int = 0
    inactive: int = 0
    sent: int = 0
    gated: int = 0
    bad_frames: int = 0
    reasons: dict = field(default_factory=dict)

    def count(self, reasons):
        for r in reasons:
            key = r.split(" (")[0].split(":")[0]
            self.reasons[key] = self.reasons.get(key, 0) + 1


def _vec(a):
    return None if a is None else [round(float(x), 5) for x in np.asarray(a).reshape(-1)]


class FlightLoop:
    """Composes the stages; ``run()`` until the source ends. ``link`` and ``log`` may be None."""

    def __init__(self, cfg: dict, source, camera, pad, link=None, log=None, box_source=None, out=None):
        import padpose

        self.cfg = cfg
        self.source = source
        self.camera = camera
        self.pad = pad
        self.link = link
        self.log = log
        self.out = out if out is not None else sys.stdout
        self.mount = np.asarray(cfg["mount"], float)
        self.cam_offset = np.asarray(cfg["camera_offset_m"], float)
        self.pose_options = padpose.PoseOptions()
        self.pose_options.R_body_cam = self.mount
        self.gates = GateOptions(**{k.split(".", 1)[1]: cfg[k] for k in cfg if k.startswith("gates.")})
        self.kf = ConstantVelocityKF(FilterOptions(**{k.split(".", 1)[1]: cfg[k] for k in cfg if k.startswith("filter.")}))
        self.activation = Activation(cfg)
        if box_source is None:
            box_source, desc = make_box_source(cfg["detector.model"], cfg["detector.min_score"])
        else:
            desc = type(box_source).__name__
        self.box_desc = desc
        self.detector = box_source
        self.tracker = None
        if not isinstance(box_source, (TruthBoxes, NoDetector)):
            try:
                from padpose.tracker import Tracker  # noqa: PLC0415

                self.tracker = Tracker(box_source, max_reprojection_px=self.gates.max_reprojection_px,
                                       max_tracked=cfg["detector.max_tracked"])
            except ImportError:
                self.tracker = None
        self.stats = LoopStats()
        self.autopilot = cfg["mavlink.autopilot"]
        self.method = cfg.get("method", "lines")
        self._was_active = False
        self._header_done = False

    # -------------------------------------------------------------- helpers
    def _box(self, frame):
        if isinstance(self.detector, NoDetector):
            return [], {"source": "none", "reason": self.detector.reason}
        if isinstance(self.detector, TruthBoxes):
            self.detector.set_frame(frame)
        if self.tracker is not None:
            step = self.tracker.box_for(frame.image)
            info = step.to_json() if hasattr(step, "to_json") else {"source": step.source}
            b = step.box
            if b is not None:  # replay needs the exact box the flight used
                info["box"] = [float(b.x), float(b.y), float(b.w), float(b.h)]
            info["detector_runs"] = int(self.tracker.stats.get("detector", 0) + self.tracker.stats.get("none", 0))
            return step.candidates(self.cfg["detector.candidates"]), info
        dets = self.detector.detect(frame.image)
        if not dets:
            return [], {"source": "none"}
        b = dets[0].box
        return [d.box for d in dets[:self.cfg["detector.candidates"]]], {
            "source": "detector", "score": getattr(dets[0], "score", None),
            "box": [float(b.x), float(b.y), float(b.w), float(b.h)]}  # replay needs the exact box

    def _print(self, rec):
        every = self.cfg["print_every"]
        if not every or rec["index"] % every:
            return
        if not self._header_done:
            print(f"{'frame':>6} {'t_capture':>17} {'x_m':>7} {'y_m':>7} {'z_m':>7} {'rms_px':>6}  result", file=self.out)
            self._header_done = True
        p = rec.get("pose") or {}
        pos = p.get("position_m") or [float("nan")] * 3
        rms = p.get("reprojection_rms_px")
        what = "sent" if rec.get("sent") else ("; ".join(rec.get("gates") or []) or "-")
        print(f"{rec['index']:6d} {rec['t_capture']:17.6f} {pos[0]:7.3f} {pos[1]:7.3f} {pos[2]:7.3f} "
              f"{(rms if rms is not None else float('nan')):6.2f}  {what}", file=self.out)
        self.out.flush()

    def bad_frame(self, index, name, reason):
        """Called by the source for a frame it could not read: recorded, nothing sent."""
        self.stats.bad_frames += 1
        self.stats.frames += 1
        rec = {"index": int(index), "name": name, "t_capture": time.time(), "active": None,
               "gates": [f"bad frame: {reason}"], "sent": None}
        self.stats.count(rec["gates"])
        if self.log is not None:
            self.log.record(rec)
        self._print(rec)

    # -------------------------------------------------------------- one frame
    def process(self, frame) -> dict:
        import padpose
        from padpose.pipeline import first_found_or_redetect  # noqa: PLC0415 - needs the core, as _estimate

        cfg = self.cfg
        link = self.link
        tc = float(frame.t_capture)
        rec = {"index": int(frame.index), "name": frame.name, "t_capture": tc, "t_start": time.time(), "gates": [],
               "sent": None}
        self.stats.frames += 1
        active = self.activation.active(link, tc)
        rec["active"] = active
        if not active:
            rec["gates"] = [f"inactive ({self.activation.reason})"]
            self.stats.inactive += 1
            if self._was_active:
                # Left LAND/RTL: the old track and the held box are void when detection starts again.
                self.kf.reset()
                if self.tracker is not None:
                    self.tracker.reset()
            self._was_active = False
            return rec
        if not self._was_active:
            rec["activated"] = self.activation.reason
        self._was_active = True
        if link is not None:
            rec["link"] = {"connected": link.connected, "mode": link.mode, "offset_s": link.offset_s}
        # Step 1: a box.
        boxes, info = self._box(frame)
        rec["box"] = info
        if not boxes:
            rec["gates"] = [info.get("reason", "no box: the detector found nothing")]
            return rec
        # Step 2: attitude at capture time.
        att = None
        if link is not None:
            att = link.attitude_at(tc, wait_s=cfg["attitude.wait_s"], max_hold_s=cfg["attitude.max_hold_s"])
        att_reasons = attitude_gates(att, self.gates)
        rec["attitude"] = None if att is None else {"roll": att.roll, "pitch": att.pitch, "yaw": att.yaw}
        if att_reasons and cfg["attitude.require"]:
            rec["gates"] = att_reasons
            return rec
        att_ok = att is not None and not att_reasons
        prior = padpose.Attitude(att.roll, att.pitch, att.yaw) if att_ok and cfg["attitude.use_for_pose"] else None
        # Step 3: corners and pose.
        # The detector's boxes are candidates, best first: the first the corner stage accepts is the pad.
        t0 = time.perf_counter()

        held = info.get("prior") if info.get("source") == "tracked" else None

        def estimate(b, outline=None):
            return _estimate(frame.image, b, self.camera, self.pad, prior, self.pose_options, self.method, outline)

        def redetect():
            # The pad left the held box (fast motion): the detector on this same frame, not the next.
            nonlocal info
            step = self.tracker.detect_now(frame.image)
            info = {**step.to_json(), "fallback_from": "tracked", "box": info.get("box")}
            rec["box"] = info
            return step.candidates(cfg["detector.candidates"])

        tracked = self.tracker is not None and info.get("source") == "tracked"
        fr, k, boxes, _ = first_found_or_redetect(boxes, estimate, held, redetect if tracked else None)
        rec["ms_estimate"] = round(1e3 * (time.perf_counter() - t0), 2)
        if len(boxes) > 1 or "fallback_from" in info:
            b = boxes[k]
            info["box"] = [float(b.x), float(b.y), float(b.w), float(b.h)]  # the box replay must use
        if len(boxes) > 1:
            info["candidates_tried"] = len(boxes) if not fr.found else k + 1
            if k > 0 and info.get("score") is not None and self.tracker is not None and self.tracker.last:
                info["score"] = float(self.tracker.last.detections[k].score)
        if not fr.found and fr.reason.startswith("estimate failed"):
            rec["gates"] = [fr.reason]
            if self.tracker is not None:
                self.tracker.update(fr)
            return rec
        if self.tracker is not None:
            self.tracker.update(fr)
        obs = getattr(fr, "observation", None)
        if obs is not None and getattr(obs, "found", False):
            rec["corners"] = np.asarray(obs.corners).round(3).tolist()
        pose = getattr(fr, "pose", None)
        if pose is not None and pose.ok:
            rec["pose"] = {"position_m": _vec(pose.position_m), "t_cam_pad": _vec(pose.t_cam_pad),
                           "rpy_deg": _vec(pose.rpy_deg), "reprojection_rms_px": float(pose.reprojection_rms_px),
                           "attitude_used": bool(pose.attitude_used),
                           "gravity_error_deg": float(getattr(pose, "gravity_error_deg", 0.0))}
        reasons = pose_gates(fr, self.gates)
        if reasons:
            rec["gates"] = reasons
            return rec
        # Step 4: the point to land on (the pad's centre, or its touchdown_m) into the filter's frame (level, NED axes).
        t_cam = self._touchdown_in_camera(pose)
        t_body = self.mount @ t_cam
        M = self.mount.copy()
        R_nb = None
        if att_ok:
            from .mavlink import rotation_zyx

            R_nb = rotation_zyx(att.yaw, att.pitch, att.roll)
            M = R_nb @ self.mount
        cov = M @ np.asarray(pose.t_cov, float).reshape(3, 3) @ M.T
        if self.autopilot == "px4":
            pv = link.local_position_at(tc) if link is not None else None
            if pv is None or R_nb is None:
                rec["gates"] = ["no vehicle local position or attitude at capture time (px4 needs both)"]
                return rec
            z = pv + R_nb @ (t_body + self.cam_offset)
            rec["vehicle_ned"] = _vec(pv)
        else:
            z = R_nb @ t_body if R_nb is not None else t_body
        rec["meas"] = _vec(z)
        accepted = self.kf.update(tc, z, cov)
        rec["nis"] = round(self.kf.last_nis, 3)
        if not accepted:
            rec["gates"] = [f"position jump (the pad moved {self.kf.last_nis ** 0.5:.1f} sigma from where the track "
                            f"predicted it, {self.kf.opt.gate_chi2 ** 0.5:.1f} allowed)" if self.kf.initialised else
                            f"position jump ({self.kf.opt.reset_after} in a row: the track is dropped and the next "
                            "find starts a new one)"]
            return rec
        if not self.kf.confirmed:
            rec["gates"] = [f"confirming new track ({self.kf.n_updates}/{self.kf.opt.confirm})"]
            return rec
        if cfg["mavlink.target_relative"] and link is not None and R_nb is not None:
            # PX4's Vision Target Estimator takes the measurement itself, at its capture time.
            self._send_target_relative(rec, tc, pose, R_nb)
        # Step 5: predict to the send time; the message describes the target at that time.
        if link is None:
            rec["gates"] = ["no MAVLink link (nothing to send to)"]
            return rec
        from .mavlink import landing_target_fields, rotation_zyx as _rot

        # The instant the message describes: now, or the newest attitude sample if that is older, so that the
        # predicted target, the attitude and the vehicle position all belong to one time.
        t_send = time.time()
        if t_send - tc > self.gates.max_age_s:
            rec["gates"] = [f"too old: {t_send - tc:.2f} s since capture > {self.gates.max_age_s:g} s (the loop is behind the camera)"]
            return rec
        t_att, _ = link.attitude.latest()
        t_ref = max(tc, min(t_send, t_att)) if t_att is not None else tc
        p_pred, _ = self.kf.predicted(t_ref)
        att_s = link.attitude_at(t_ref, wait_s=0.0, max_hold_s=cfg["attitude.max_hold_s"])
        R_s = R_nb
        if att_s is not None and not attitude_gates(att_s, self.gates):
            R_s = _rot(att_s.yaw, att_s.pitch, att_s.roll)
        elif R_nb is not None:
            rec["gates"] = ["no trusted attitude at send time"]
            return rec
        if self.autopilot == "px4":
            pv_s = link.local_position_at(t_ref)
            if pv_s is None:
                pv_s = pv
            body_out = R_s.T @ (p_pred - pv_s) - self.cam_offset
            target_ned = p_pred
        else:
            body_out = R_s.T @ p_pred if R_s is not None else p_pred
            target_ned = None
        fields = landing_target_fields(link.mav, self.autopilot, body_out, t_ref, link.to_autopilot_us(t_ref),
                                       max(self.pad.width_m, self.pad.height_m), target_ned)
        if link.send_landing_target(fields):
            rec["sent"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}
            rec["t_send"] = t_send
            rec["t_ref"] = t_ref
            self.stats.sent += 1
        else:
            rec["gates"] = ["link down: LANDING_TARGET not sent"]
        return rec

    def _touchdown_in_camera(self, pose) -> np.ndarray:
        """Where to land in the camera frame: the pad's centre moved by its ``touchdown_m`` (pad frame)."""
        tx, ty = self.pad.touchdown_m
        t = np.asarray(pose.t_cam_pad, float).reshape(3)
        if tx or ty:
            t = t + np.asarray(pose.R_cam_pad, float) @ np.array([tx, ty, 0.0])
        return t

    def _send_target_relative(self, rec, tc, pose, R_nb) -> None:
        from .mavlink import target_relative_fields

        corners = np.asarray(rec.get("corners") or [], float).reshape(-1, 2)
        r_px = float(np.mean(np.linalg.norm(corners - corners.mean(0), axis=1))) if len(corners) >= 4 else 0.0
        # The pad's yaw in the image is fixed to about (corner noise) / (corner radius) radians; three times
        # that covers the rotation error of 90 % of the frames in tests/test_target_relative.py (once: 70 %).
        yaw_std = 3.0 * max(float(pose.pixel_sigma_px), 0.1) / r_px if r_px > 0 else math.pi
        fields = target_relative_fields(tc, self._touchdown_in_camera(pose), pose.t_cov, pose.R_cam_pad,
                                        R_nb @ self.mount, yaw_std)
        if self.link.send_target_relative(fields):
            rec["sent_target_relative"] = fields

    def run(self, max_frames: int | None = None) -> LoopStats:
        if isinstance(self.detector, NoDetector):
            print(f"padpose run: {self.detector.reason}; frames are logged, nothing is sent", file=sys.stderr)
        try:
            for frame in self.source:
                try:
                    rec = self.process(frame)
                except Exception as exc:  # noqa: BLE001 - one frame must never stop the loop
                    rec = {"index": int(frame.index), "name": frame.name, "t_capture": float(frame.t_capture),
                           "gates": [f"internal error: {type(exc).__name__}: {exc}"], "sent": None}
                if rec["gates"] and rec.get("active", True) is not False:
                    self.stats.gated += 1
                self.stats.count(rec["gates"])
                if self.log is not None:
                    self.log.record(rec, frame.image)
                self._print(rec)
                if max_frames is not None and self.stats.frames >= max_frames:
                    break
        except KeyboardInterrupt:
            pass
        return self.stats
