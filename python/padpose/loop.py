"""The frame loop that flies: source -> pipeline -> gates and filter -> target -> link -> log.

One frame at a time (paper, Fig. 1, with the attitude prior), in one direction:

1. the frame arrives stamped at capture (:mod:`padpose.sources`);
2. activation (:mod:`padpose.activation`): always, near the GPS landing point, or while the autopilot lands;
3. the autopilot's attitude at the capture time, interpolated (the link: :mod:`padpose.mavlink`, or
   :class:`padpose.link.SimLink`): the pose's roll/pitch prior;
4. :class:`padpose.pipeline.Pipeline`: the box (held by the tracker, or the detector's candidates), corners, pose;
5. gates (:mod:`padpose.gates`) and the constant-velocity Kalman filter (:mod:`padpose.filter`) on the point to
   land on (:mod:`padpose.targets`), whose innovation gate rejects jumps; a new track sends nothing until confirmed;
6. the target predicted to the send time in the autopilot's convention, sent (LANDING_TARGET; TARGET_RELATIVE
   for PX4's vision target estimator when asked);
7. one record per frame in the flight log (:mod:`padpose.flightlog`).

Every failure of one frame (unreadable, no box, no attitude, gated) is recorded with its reason and the loop
goes on; only the source's end (or Ctrl-C) stops it. Time comes from ``clock`` (the wall clock by default;
the simulated demo and the unit tests pass their own).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from . import gimbal as gimbal_mod
from . import targets
from .activation import Activation, haversine_m  # noqa: F401 - the loop's activation
from .filter import ConstantVelocityKF, FilterOptions
from .gates import GateOptions, attitude_gates, pose_gates
from .pipeline import NoDetector, Pipeline, TruthBoxes, make_box_source  # noqa: F401 - the loop's box providers


RANGE_SIGMA_FRAC = 0.03  # the rangefinder's 1-sigma as the flight loop gives it to the edge tracker: 3 % of the
RANGE_SIGMA_MIN_M = 0.06  # distance, at least 6 cm (SITL's sonar reads 9 cm off the camera's height and lags
                          # in a descent; hobby lidars and sonars hold a few cm)


def range_reading(distance_m: float):
    """The rangefinder's distance with the sigma the flight loop trusts it to."""
    return (distance_m, max(RANGE_SIGMA_FRAC * distance_m, RANGE_SIGMA_MIN_M))


def attitude_wait(link, tc: float) -> dict:
    """Why a frame captured at tc had no attitude, as the link stood when the loop gave up waiting: the newest
    sample it had accepted and the newest it had heard (accepted, waiting for a second to agree, or refused), in
    seconds after the capture (negative: before it; None: none yet). Both well before the capture: the stream had
    not arrived (the autopilot, the transport or this process was late); heard after it but not accepted: the link
    held the samples back."""
    newest, _ = link.attitude.latest()
    heard = link.attitude_heard_t
    return {"newest_s": None if newest is None else round(float(newest) - tc, 4),
            "heard_s": None if heard is None else round(float(heard) - tc, 4)}


MAX_SPEED_M_S = 30.0  # a local-position change faster than this between capture and send is a reset, not flight


@dataclass
class LoopStats:
    frames: int = 0
    inactive: int = 0
    sent: int = 0
    gated: int = 0
    bad_frames: int = 0
    dropped: int = 0          # frames the source dropped because the loop was behind it
    gimbal_commands: int = 0
    reasons: dict = field(default_factory=dict)

    def count(self, reasons):
        for r in reasons:
            key = r.split(" (")[0].split(":")[0]
            self.reasons[key] = self.reasons.get(key, 0) + 1


def _vec(a):
    return None if a is None else [round(float(x), 5) for x in np.asarray(a).reshape(-1)]


@dataclass
class FrameRecord:
    """One frame's line in the flight log (``to_json``): what the loop saw, decided and sent. ``gates``
    lists why nothing was sent (empty when a target was); the other fields are None until a step sets them."""

    index: int
    name: str
    t_capture: float
    t_start: float | None = None          # when the loop began this frame (its clock)
    gates: list = field(default_factory=list)
    sent: dict | None = None              # the LANDING_TARGET fields sent
    active: bool | None = None
    activated: str | None = None          # why the loop became active at this frame
    link: dict | None = None              # the link's state: connected, mode, offset_s
    box: dict | None = None               # padpose.pipeline.BoxStep.to_json(): where the box came from
    attitude: dict | None = None          # the autopilot's roll, pitch, yaw at capture (rad)
    attitude_wait: dict | None = None     # no attitude at capture: the newest sample the link had accepted and the
                                          # newest it had heard at all (accepted or not), s after capture (- before)
    ms_estimate: float | None = None      # corners and pose, ms
    corners: list | None = None           # the pad's corners, px (pad order)
    pose: dict | None = None              # position_m, t_cam_pad, rpy_deg, reprojection_rms_px, ...
    vehicle_ned: list | None = None       # PX4: the vehicle's local position at capture
    meas: list | None = None              # the filter's measurement (level NED axes), m
    nis: float | None = None              # its normalised innovation squared
    t_send: float | None = None
    t_ref: float | None = None            # the instant the sent target describes
    t_ref_bound_s: float | None = None    # the most time_usec can be off that instant on the autopilot's clock, s
                                          # (the TIMESYNC round trips' bound; 0 for PX4's, stamped on ours)
    sent_target_relative: dict | None = None  # the TARGET_RELATIVE fields sent
    frame_file: str | None = None         # the saved frame, relative to the log folder
    range_m: float | None = None          # the rangefinder's distance at capture, m (when fitted)
    pad: str | None = None                # several pads: the one this frame's result is of
    landing_on: str | None = None         # several pads: the frame the loop chose the pad it lands on
    gimbal_q: list | None = None          # a gimbal camera: the gimbal's attitude at capture (w, x, y, z)

    _ALWAYS = ("index", "name", "t_capture", "gates", "sent")

    def to_json(self) -> dict:
        out = {}
        for k, v in self.__dict__.items():
            if v is not None or k in self._ALWAYS:
                out[k] = v
        return out


class FlightLoop:
    """Composes the stages; ``run()`` until the source ends. ``link`` and ``log`` may be None; ``pipeline``
    defaults to the one the config describes; ``clock`` gives the time (seconds, the frames' clock)."""

    def __init__(self, cfg: dict, source, camera, pad, link=None, log=None, box_source=None, out=None,
                 pipeline: Pipeline | None = None, clock=time.time):
        """``pad``: one PadModel, or several: each is looked for in turn (a pipeline each, sharing the
        detector) until the filter confirms a track on one; the loop then stays on that pad (never switching
        mid-descent) until it leaves the active state. ``pipeline``: one pipeline (one pad) instead."""
        import padpose

        self.cfg = cfg
        self.source = source
        self.camera = camera
        self.pads = list(pad) if isinstance(pad, (list, tuple)) else [pad]
        self.pad = self.pads[0]
        self.link = link
        self.log = log
        self.out = out if out is not None else sys.stdout
        self.clock = clock
        self.mount = np.asarray(cfg["mount"], float)
        self.cam_offset = np.asarray(cfg["camera_offset_m"], float)
        self.pose_options = padpose.PoseOptions()
        self.pose_options.R_body_cam = self.mount
        self.pose_options.attitude_sigma_deg = cfg["attitude.sigma_deg"]
        self.gates = GateOptions(**{k.split(".", 1)[1]: cfg[k] for k in cfg if k.startswith("gates.")})
        self.kf = ConstantVelocityKF(FilterOptions(**{k.split(".", 1)[1]: cfg[k] for k in cfg if k.startswith("filter.")}))
        self.activation = Activation(cfg)
        if pipeline is None:
            if box_source is None:
                box_source, desc = make_box_source(cfg["detector.model"], cfg["detector.min_score"])
            else:
                desc = type(box_source).__name__
            pipelines = [Pipeline(camera, p, method=cfg["method"], detector=box_source,
                                  candidates=cfg["detector.candidates"], pose_options=self.pose_options,
                                  max_tracked=cfg["detector.max_tracked"],
                                  max_reprojection_px=self.gates.max_reprojection_px) for p in self.pads]
        else:
            desc = type(pipeline.detector).__name__
            pipelines = [pipeline]
        self.pipelines = pipelines
        self.pipeline = pipelines[0]
        self.locked: int | None = None if len(pipelines) > 1 else 0  # the pad landed on (index), once confirmed
        self.detector = self.pipeline.detector
        self.box_desc = desc
        self.stats = LoopStats()
        self.autopilot = cfg["mavlink.autopilot"]
        self._was_active = False
        self._header_done = False
        self._print_off = False
        self._gimbal_sent_at = -math.inf
        self._gimbal_yaw = 0.0
        if getattr(source, "on_dropped", False) is None:
            source.on_dropped = self.dropped_frame

    @property
    def tracker(self):
        """The pipeline's tracker (None for truth boxes or no detector)."""
        return self.pipeline.tracker

    def _print(self, rec):
        every = self.cfg["print_every"]
        if not every or rec["index"] % every or self._print_off:
            return
        try:
            self._print_row(rec)
        except (BrokenPipeError, OSError, ValueError):  # the table's reader went away: the loop flies on
            self._print_off = True

    def _print_row(self, rec):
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
        self._record_unprocessed(FrameRecord(int(index), name, self.clock(), gates=[f"bad frame: {reason}"]))

    def dropped_frame(self, index, name, t_capture, late_s):
        """Called by the source for a frame it dropped because the loop was behind it: recorded, nothing sent."""
        self.stats.dropped += 1
        self._record_unprocessed(FrameRecord(
            int(index), name, float(t_capture), t_start=self.clock(),
            gates=[f"dropped: {late_s:.2f} s late (the loop was behind the camera; newer frames were waiting)"]))

    def _record_unprocessed(self, rec: FrameRecord) -> None:
        """A frame the source reported but never delivered: counted, logged and printed like any other."""
        self.stats.frames += 1
        out = rec.to_json()
        self.stats.count(out["gates"])
        if self.log is not None:
            self.log.record(out)
        self._print(out)

    # -------------------------------------------------------------- one frame
    def process(self, frame) -> FrameRecord:
        import padpose

        cfg = self.cfg
        link = self.link
        tc = float(frame.t_capture)
        rec = FrameRecord(int(frame.index), frame.name, tc, t_start=self.clock())
        self.stats.frames += 1
        # Step 1: activation.
        active = self.activation.active(link, tc)
        rec.active = active
        if not active:
            rec.gates = [f"inactive ({self.activation.reason})"]
            self.stats.inactive += 1
            if self._was_active:
                # Left LAND/RTL: the old track and the held box are void when detection starts again.
                self.kf.reset()
                for p in self.pipelines:
                    p.reset()
                if len(self.pipelines) > 1:
                    self.locked = None
            self._was_active = False
            return rec
        if not self._was_active:
            rec.activated = self.activation.reason
        self._was_active = True
        if link is not None and rec.t_start - tc > self.gates.max_age_s:
            # A frame held in a queue: too old to send whatever its estimate, which would only put the loop further
            # behind. (With no link nothing is sent: a recording's frames are all estimated, whatever their stamps.)
            rec.gates = [f"too old: {rec.t_start - tc:.2f} s since capture > {self.gates.max_age_s:g} s before it "
                         "was estimated (the loop is behind the camera)"]
            return rec
        if link is not None:
            rec.link = {"connected": link.connected, "mode": link.mode, "offset_s": link.offset_s}
        # Step 2: the attitude at capture time: the pose's prior.
        att = None
        if link is not None:
            att = link.attitude_at(tc, wait_s=cfg["attitude.wait_s"], max_hold_s=cfg["attitude.max_hold_s"])
        att_reasons = attitude_gates(att, self.gates)
        att_ok = att is not None and not att_reasons
        if link is not None and att is None:
            rec.attitude_wait = attitude_wait(link, tc)
        prior = padpose.Attitude(att.roll, att.pitch, att.yaw) if att_ok and cfg["attitude.use_for_pose"] else None
        # A camera on a gimbal: its rotation in the body frame at capture, from the gimbal's attitude then.
        mount = self.mount
        if cfg["gimbal.enabled"]:
            self._point_gimbal(tc, att if att_ok else None)
            g = link.gimbal_at(tc, max_hold_s=cfg["gimbal.max_hold_s"]) if link is not None else None
            if g is None or not att_ok:
                rec.gates = ["no gimbal attitude at capture time" if g is None else
                             "no trusted attitude at capture time (the gimbal camera's rotation needs it)"]
                return rec
            mount = gimbal_mod.camera_mount(targets.rotation_zyx(att.yaw, att.pitch, att.roll), g[0], g[1])
            rec.gimbal_q = [round(float(v), 6) for v in g[0]]
            rate = link.gimbal_rate_at(tc)
            if rate is not None and rate > cfg["gimbal.max_rate_dps"]:
                rec.gates = [f"gimbal slewing ({rate:.0f} deg/s > {cfg['gimbal.max_rate_dps']:g} deg/s: its rotation "
                             "at capture is uncertain)"]
                return rec
        self.pose_options.R_body_cam = mount
        # Step 3: the pipeline: a box (held, or the detector's candidates, best first), corners and pose.
        if isinstance(self.detector, TruthBoxes):
            self.detector.set_frame(frame)
        rng = link.distance.at(tc, max_hold_s=0.2) if link is not None else None  # the rangefinder, when fitted
        if rng is not None:
            rec.range_m = round(float(rng[0]), 4)
        t0 = time.perf_counter()
        rr = None if rng is None else range_reading(float(rng[0]))
        k = self.locked if self.locked is not None else 0
        fr = self.pipelines[k].process(frame.image, prior, range_m=rr)
        if self.locked is None:  # several pads, none landed on yet: the first one found
            for j in range(1, len(self.pipelines)):
                if fr.found:
                    break
                k, fr = j, self.pipelines[j].process(frame.image, prior, range_m=rr)
            if not fr.found:
                k = 0
        self.pipeline, self.pad = self.pipelines[k], self.pads[k]
        if len(self.pipelines) > 1:
            rec.pad = self.pad.name
        rec.box = fr.step.to_json()
        if fr.step.box is None and not fr.found:
            rec.gates = [fr.reason]
            return rec
        rec.ms_estimate = round(1e3 * (time.perf_counter() - t0) - fr.step.ms, 2)
        rec.attitude = None if att is None else {"roll": att.roll, "pitch": att.pitch, "yaw": att.yaw}
        if att_reasons and cfg["attitude.require"]:
            rec.gates = att_reasons
            return rec
        if not fr.found and fr.reason.startswith("estimate failed"):
            rec.gates = [fr.reason]
            return rec
        obs = fr.observation
        if obs is not None and getattr(obs, "found", False):
            rec.corners = np.asarray(obs.corners).round(3).tolist()
        pose = fr.pose
        if pose is not None and pose.ok:
            rec.pose = {"position_m": _vec(pose.position_m), "t_cam_pad": _vec(pose.t_cam_pad),
                           "rpy_deg": _vec(pose.rpy_deg), "reprojection_rms_px": float(pose.reprojection_rms_px),
                           "attitude_used": bool(pose.attitude_used),
                           "gravity_error_deg": float(getattr(pose, "gravity_error_deg", 0.0))}
        reasons = pose_gates(fr, self.gates)
        if reasons:
            rec.gates = reasons
            return rec
        # Step 4: the point to land on (the pad's centre, or its touchdown_m) into the filter's frame.
        pv = link.local_position_at(tc) if link is not None and self.autopilot == "px4" else None
        m = targets.measurement(pose, self.pad, mount, att if att_ok else None, self.autopilot, self.cam_offset, pv,
                                math.radians(cfg["attitude.sigma_deg"]))
        if isinstance(m, str):
            rec.gates = [m]
            return rec
        if m.vehicle_ned is not None:
            rec.vehicle_ned = _vec(m.vehicle_ned)
        rec.meas = _vec(m.z)
        accepted = self.kf.update(tc, m.z, m.cov)
        rec.nis = round(self.kf.last_nis, 3)
        if not accepted:
            rec.gates = [f"position jump (the pad moved {self.kf.last_nis ** 0.5:.1f} sigma from where the track "
                            f"predicted it, {self.kf.opt.gate_chi2 ** 0.5:.1f} allowed)" if self.kf.initialised else
                            f"position jump ({self.kf.opt.reset_after} in a row: the track is dropped and the next "
                            "find starts a new one)"]
            return rec
        if not self.kf.confirmed:
            rec.gates = [f"confirming new track ({self.kf.n_updates}/{self.kf.opt.confirm})"]
            return rec
        if self.locked is None:
            self.locked = self.pads.index(self.pad)  # the pad to land on, from now on
            rec.landing_on = self.pad.name
            if self.log is not None:
                self.log.event("landing on pad", pad=self.pad.name)
        if link is not None and not link.clock_confirmed:
            # The link came back after a loss: until a TIMESYNC round trip on it, the autopilot may be another
            # (restarted) one on another clock, and a target stamped on the old one would be believed wrongly.
            rec.gates = ["link back up: waiting for a TIMESYNC round trip to confirm the autopilot's clock"]
            return rec
        if cfg["mavlink.target_relative"] and link is not None and m.R_nb is not None:
            # PX4's Vision Target Estimator takes the measurement itself, at its capture time.
            self._send_target_relative(rec, tc, pose, m.R_nb, mount)
        # Step 5: predict to the send time; the message describes the target at that time.
        if link is None:
            rec.gates = ["no MAVLink link (nothing to send to)"]
            return rec
        self._send_landing_target(rec, tc, m)
        return rec

    def _send_landing_target(self, rec, tc, m) -> None:
        link = self.link
        # The instant the message describes: now, or the newest attitude sample if that is older, so that the
        # predicted target, the attitude and the vehicle position all belong to one time.
        t_send = self.clock()
        if t_send - tc > self.gates.max_age_s:
            rec.gates = [f"too old: {t_send - tc:.2f} s since capture > {self.gates.max_age_s:g} s "
                            "(the loop is behind the camera)"]
            return
        t_att, _ = link.attitude.latest()
        t_ref = max(tc, min(t_send, t_att)) if t_att is not None else tc
        p_pred = None
        if self.autopilot == "ardupilot" and m.R_nb is not None and not self.kf.opt.pad_moves:
            # A still pad: from capture to the send time the pad-relative vector changes by the vehicle's own
            # displacement, which the autopilot's odometry knows far better than the track's velocity (that
            # velocity is the vision's noise differenced: 0.3 s ahead it was off by 2-4 % of the distance).
            v0, v1 = link.local_position_at(tc), link.local_position_at(t_ref)
            if v0 is not None and v1 is not None:
                moved = np.asarray(v1, float) - np.asarray(v0, float)
                # (a displacement no vehicle makes in that time is the estimator's reset, not flight)
                if np.linalg.norm(moved) <= MAX_SPEED_M_S * (t_ref - tc) + 0.2:
                    p_pred = self.kf.predicted(tc)[0] - moved
        if p_pred is None:
            p_pred, _ = self.kf.predicted(t_ref)
        att_s = link.attitude_at(t_ref, wait_s=0.0, max_hold_s=self.cfg["attitude.max_hold_s"])
        R_s = m.R_nb
        if att_s is not None and not attitude_gates(att_s, self.gates):
            R_s = targets.rotation_zyx(att_s.yaw, att_s.pitch, att_s.roll)
        elif m.R_nb is not None:
            rec.gates = ["no trusted attitude at send time"]
            return
        pv_s = None
        if self.autopilot == "px4":
            pv_s = link.local_position_at(t_ref)
            if pv_s is None:
                pv_s = m.vehicle_ned
        body_out, target_ned = targets.send_time_target(p_pred, self.autopilot, R_s, pv_s, self.cam_offset)
        t_ap_us, t_bound = link.to_autopilot(t_ref)
        fields = targets.landing_target_fields(self.autopilot, body_out, t_ref, t_ap_us,
                                               max(self.pad.width_m, self.pad.height_m), target_ned)
        if link.send_landing_target(fields):
            rec.sent = {k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}
            rec.t_send = t_send
            rec.t_ref = t_ref
            if self.autopilot == "px4":
                rec.t_ref_bound_s = 0.0
            elif t_bound is not None:  # (before the first round trip: our own clock, no bound)
                rec.t_ref_bound_s = round(t_bound, 7)
            self.stats.sent += 1
        else:
            rec.gates = ["link down: LANDING_TARGET not sent"]

    def _send_target_relative(self, rec, tc, pose, R_nb, mount) -> None:
        corners = np.asarray(rec.corners or [], float).reshape(-1, 2)
        r_px = float(np.mean(np.linalg.norm(corners - corners.mean(0), axis=1))) if len(corners) >= 4 else 0.0
        # The pad's yaw in the image is fixed to about (corner noise) / (corner radius) radians; three times
        # that covers the rotation error of 90 % of the frames in tests/test_target_relative.py (once: 70 %).
        yaw_std = 3.0 * max(float(pose.pixel_sigma_px), 0.1) / r_px if r_px > 0 else math.pi
        fields = targets.target_relative_fields(tc, targets.touchdown_in_camera(pose, self.pad), pose.t_cov,
                                                pose.R_cam_pad, R_nb @ mount, yaw_std)
        if self.link.send_target_relative(fields):
            rec.sent_target_relative = fields

    def _point_gimbal(self, tc: float, att) -> None:
        """``gimbal.point: track``: at most ``gimbal.point_hz`` times a second, the pitch and yaw that centre
        the tracked pad (the filter's prediction now), or before a track the landing point
        (``activation.land_at``, from the vehicle's global position), go to the gimbal manager."""
        cfg, link = self.cfg, self.link
        if cfg["gimbal.point"] != "track" or link is None or att is None:
            return
        now = self.clock()
        if now - self._gimbal_sent_at < 1.0 / cfg["gimbal.point_hz"]:
            return
        ned = None
        if self.kf.confirmed and not self.kf.stale(now):
            p, _ = self.kf.predicted(now)
            if self.autopilot == "px4":
                pv = link.local_position_at(tc)
                ned = None if pv is None else np.asarray(p) - np.asarray(pv)
            else:
                ned = np.asarray(p)
        elif cfg["activation.land_at"] is not None:
            gp = link.global_position_at(tc)
            if gp is not None:
                lat, lon = cfg["activation.land_at"]
                north = (lat - gp[0]) * 111319.5
                east = (lon - gp[1]) * 111319.5 * math.cos(math.radians(0.5 * (lat + gp[0])))
                ned = np.array([north, east, max(float(gp[3]), 0.5)])
        if ned is None:
            return
        pitch, yaw = gimbal_mod.aim(ned, att.yaw, self._gimbal_yaw)
        if link.send_gimbal_pitchyaw(pitch, yaw):
            self._gimbal_sent_at = now
            self._gimbal_yaw = yaw
            self.stats.gimbal_commands += 1

    def run(self, max_frames: int | None = None) -> LoopStats:
        if isinstance(self.detector, NoDetector):
            print(f"padpose run: {self.detector.reason}; frames are logged, nothing is sent", file=sys.stderr)
        try:
            for frame in self.source:
                try:
                    rec = self.process(frame).to_json()
                except Exception as exc:  # noqa: BLE001 - one frame must never stop the loop
                    rec = FrameRecord(int(frame.index), frame.name, float(frame.t_capture),
                                      gates=[f"internal error: {type(exc).__name__}: {exc}"]).to_json()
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
