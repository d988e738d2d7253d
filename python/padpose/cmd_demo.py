"""``padpose demo``: the main job on a built-in default, with nothing but the clone.

Renders a simulated descent (``padpose.sim.trajectory``: 30 m to touchdown, wind drift, attitude
oscillation) and flies the flight loop itself on it (``padpose.loop.FlightLoop``, as ``padpose run`` does):
the pipeline -- detector (or, without a bundled model, the simulator's truth box jittered like a detector,
and it says so), tracker, corners, pose with the simulated IMU's attitude as prior -- then the gates, the
Kalman filter and LANDING_TARGET, sent to a simulated autopilot (``padpose.link.SimLink``); so what the demo
shows is what flies. Prints a per-second table of estimated against true position. Writes into ``--out``:

- ``frames/NNNN.png``: the raw rendered frames (lossless), to try ``padpose estimate``, ``detect`` and
  ``run`` on (``--no-frames``: none);
- ``frames.jsonl``: one object per frame (keys: :data:`FRAME_KEYS`);
- ``demo.avi``: the annotated frames (PNG frames in ``demo_frames/`` when the core has no video writer);
- ``trajectory.png``: estimated against true position over time;
- ``summary.json``: the figures the table ends with (keys: :data:`SUMMARY_KEYS`);
- ``log/``: the flight loop's own log (``padpose replay out/demo/log`` re-runs it).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time

import numpy as np

from .cli import UsageError

#: What each line of ``frames.jsonl`` holds (pad frame: x right, y toward the pad's top edge, z up; metres).
FRAME_KEYS = {
    "index": "frame number (its file is frames/NNNN.png)",
    "t": "time since the first frame, s",
    "image": "the raw frame, relative to the output folder (absent with --no-frames)",
    "true": "the camera's true position in the pad frame, m",
    "true_rpy_deg": "the vehicle's true roll, pitch, yaw against the pad's NED frame (N = pad +y, E = pad +x), deg",
    "attitude_deg": "the simulated IMU's roll, pitch given to the pose (truth + 0.5 deg noise), deg: "
                    "what --attitude=ROLL,PITCH takes",
    "visible": "the whole pad is in the image",
    "pad_px": "the pad's width in the image, px",
    "source": "where the frame's box came from: detector, tracked or none",
    "bbox": "the box the corner stage accepted (or the last tried), x, y, w, h px; null: none",
    "found": "the pipeline found the pad",
    "measured": "the camera position it measured in the pad frame, m (null when not found)",
    "filtered": "the flight loop's Kalman filter: the camera's position at this frame, m (null before the first find)",
    "corner_err_px": "mean distance of the four found corners from the true ones, px (found frames only)",
    "sent": "the flight loop sent a LANDING_TARGET for the frame",
    "gates": "why it did not (the flight log's reasons)",
    "ms": "pipeline time for the frame (detector, corners, pose), ms wall clock",
}

#: What ``summary.json`` holds. Errors are over the frames with the whole pad in view, in % of the true height.
SUMMARY_KEYS = {
    "frames": "frames rendered", "fps": "frames per simulated second", "seconds": "length of the descent, s",
    "seed": "seed of the flight and the render", "note": "where the boxes came from",
    "visible_frames": "frames with the whole pad in view", "found_frames": "of those, frames where it was found",
    "found_rate": "found_frames / visible_frames",
    "measured": "per-frame measurements: n, height_err_med_pct, height_err_p95_pct, horiz_err_med_pct, "
                "horiz_err_p95_pct (horizontal = |(x, y) error| / true height)",
    "filtered": "the same for the Kalman filter's positions",
    "corner_err_mean_px": "mean corner error of the found frames, px", "corner_err_median_px": "its median, px",
    "wrong_finds": "found frames whose height is more than 10 % off",
    "pipeline_ms_median": "median pipeline time of a found frame, ms wall clock",
    "tracker": "boxes by source (detector, tracked, none)",
    "fallbacks": "tracked frames that lost the pad and went to the detector on the same frame",
    "sent": "frames the flight loop sent a LANDING_TARGET for", "gated": "frames it sent nothing for",
    "reasons": "why, counted", "log": "the flight loop's log (padpose replay reads it)",
    "rows": "the printed table: one row per second", "wall_s": "the demo's wall time, s",
    "frames_dir": "the raw frames' folder (null with --no-frames)", "video": "the annotated video (or folder)",
    "video_kind": "video or png", "plot": "trajectory.png", "try": "commands to run next on the demo's frames",
}

NOTE_TRUTH_BOX = ("no bundled detector model: boxes come from the simulator's truth, each edge jittered by up to "
                  "5 % of the box like a detector's")


def register(subparsers):
    from .cli import bounded

    p = subparsers.add_parser(
        "demo", help="render a simulated descent and run the whole pipeline on it",
        description="Renders a simulated descent from 30 m to touchdown (wind drift, attitude oscillation), runs "
                    "detector, tracker, corners, pose and the Kalman filter on it, prints estimated vs true "
                    "position once a second, and writes an annotated video and a trajectory plot.",
        epilog="Example: padpose demo --out out/demo --seconds 12 --fps 10")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--seconds", type=bounded(float, 0, 600, lo_open=True), default=12.0,
                   help="length of the simulated descent, s, at most 600 (default 12)")
    p.add_argument("--fps", type=bounded(float, 0, 120, lo_open=True), default=10.0, help="frames per simulated second, at most 120 (default 10)")
    p.add_argument("--frames", type=bounded(int, 1), default=None, help="stop after this many frames (default: all)")
    p.add_argument("--start-height", type=bounded(float, 1, 100), default=30.0, help="start height, m, 1 to 100 (default 30)")
    p.add_argument("--seed", type=int, default=3, help="seed of the flight and the render (default 3)")
    p.add_argument("--supersample", type=bounded(int, 1, 8), default=3, help="supersampling of the pad per axis, 1 to 8 (default 3)")
    p.add_argument("--no-detector", action="store_true", help="use the jittered truth box even if a model exists")
    p.add_argument("--no-video", action="store_true", help="write no annotated video")
    p.add_argument("--no-frames", action="store_true", help="do not keep the raw frames (frames/NNNN.png)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object instead of the table")
    p.set_defaults(func=run)
    return p


class TruthBoxDetector:
    """Stands in for the ONNX detector: the simulator's truth box, each edge moved by up to ``jitter``
    of the box size (seeded), as ``padpose.eval.suites.run_case`` does. ``truth`` is set per frame."""

    def __init__(self, jitter=0.05, seed=0):
        self.jitter = jitter
        self.rng = np.random.default_rng(seed)
        self.truth = None

    def detect(self, image):
        from .detect import Detection

        t = self.truth
        if t is None or not t.get("visible") or t.get("bbox") is None:
            return []
        x, y, w, h = t["bbox"]
        j = self.rng.uniform(-self.jitter, self.jitter, 4)
        return [Detection(x + j[0] * w, y + j[1] * h, w * (1 + j[2] - j[0]), h * (1 + j[3] - j[1]), 1.0)]


def _make_detector(force_truth):
    """(detector, note): the bundled ONNX model when it loads, else the truth-box stand-in."""
    if not force_truth:
        try:
            from .detect import CANDIDATE_SCORE, DEFAULT_MODEL, candidate_detector

            if DEFAULT_MODEL.is_file():
                return candidate_detector(), (f"detector: {DEFAULT_MODEL.name}, boxes scored >= {CANDIDATE_SCORE} "
                                              "verified by the corner stage")
        except (ImportError, ValueError) as exc:  # ModelError is a ValueError
            return TruthBoxDetector(), f"{NOTE_TRUTH_BOX} (detector unavailable: {exc})"
    return TruthBoxDetector(), NOTE_TRUTH_BOX


def _annotate(img, truth, rec, filt_pos, t):
    from .eval import plot

    out = np.array(img, copy=True)
    if truth.get("corners_px") is not None and truth.get("visible"):
        for u, v in truth["corners_px"]:
            plot.marker(out, u, v, (0, 0, 255), 4)
    box = rec.get("box") or {}
    if box.get("box"):
        plot.box(out, box["box"], (0, 255, 255) if box.get("source") == "detector" else (255, 160, 0))
    if rec.get("corners"):
        c = np.asarray(rec["corners"])
        plot.polyline(out, c, (0, 255, 0), thickness=1, closed=True)
        plot.fill_rect(out, c[0, 0] - 2, c[0, 1] - 2, 5, 5, (0, 255, 0))  # TL
    z = truth["position_m"][2]
    line1 = f"T {t:5.1f}S  TRUE H {z:5.2f} X {truth['position_m'][0]:+5.2f} Y {truth['position_m'][1]:+5.2f}"
    if filt_pos is not None:
        line2 = f"EST  H {filt_pos[2]:5.2f} X {filt_pos[0]:+5.2f} Y {filt_pos[1]:+5.2f}"
    else:
        line2 = "EST  NONE"
    src = str(box.get("source", "-")).upper() + ("  SENT" if rec.get("sent") else "")
    plot.text(out, line1, 6, 6, (255, 255, 255), bg=(0, 0, 0))
    plot.text(out, line2 + f"  {src}", 6, 18, (0, 255, 0) if filt_pos is not None else (0, 0, 255), bg=(0, 0, 0))
    return out


class _DemoLog:
    """The flight loop's log in the demo: the FlightLog (``log/``, which ``padpose replay`` reads: each record
    names its raw frame), and the demo's own per-frame bookkeeping (``on_record``)."""

    def __init__(self, flightlog, on_record):
        self.flightlog = flightlog
        self.on_record = on_record

    def record(self, rec, image=None):
        self.on_record(rec, image)
        self.flightlog.record(rec)

    def event(self, what, **kw):
        self.flightlog.event(what, **kw)

    def close(self):
        self.flightlog.close()


def demo_config(fps: float) -> dict:
    """The flight loop's configuration in the demo: the defaults, the detector at least once a second, and a
    filter for its descent (up to 4 m/s toward the pad: faster than a landing, so a wider velocity prior)."""
    from . import config as config_mod

    return config_mod.validate({"print_every": 0, "activation.mode": "always",
                                "detector.max_tracked": max(1, int(round(fps))), "attitude.sigma_deg": 0.5,
                                "filter.init_vel_sigma": 5.0, "filter.accel_sigma": 3.0})


def run_demo(out_dir, seconds=12.0, fps=10.0, frames=None, start_height=30.0, seed=3, supersample=3,
             force_truth_box=False, video=True, progress=True, stream=None, raw_frames=True):
    """Runs the demo: the flight loop itself (``padpose.loop.FlightLoop``: pipeline, gates, filter, targets) on
    the rendered descent against a simulated autopilot (``padpose.link.SimLink``, fed the simulated IMU's
    attitude), on the simulation's clock. Returns the summary dict (keys: :data:`SUMMARY_KEYS`)."""
    from . import _core
    from .flightlog import FlightLog
    from .link import SimLink
    from .loop import FlightLoop
    from .pipeline import Pipeline
    from .sim.render import Ground
    from .sim.trajectory import DescentOptions, FrameWriter, descent, render_descent
    from .sources import Frame
    from .train.progress import Progress

    stream = stream or sys.stdout
    camera = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    opts = DescentOptions(start_height_m=start_height, seconds=seconds, fps=fps, seed=seed)
    states = descent(opts)
    if frames is not None:
        states = states[:max(1, frames)]
    detector, note = _make_detector(force_truth_box)
    cfg = demo_config(fps)
    popt = _core.PoseOptions()
    popt.R_body_cam = np.asarray(cfg["mount"], float)
    popt.attitude_sigma_deg = cfg["attitude.sigma_deg"]  # the simulated IMU's noise
    # At 10 fps the attitude oscillation moves the pad up to ~15 px between frames, so the held box is grown
    # 1.8x about the last corners (the corner stage adds its own 1.5x ROI).
    pipeline = Pipeline(camera, pad, detector=detector, pose_options=popt, candidates=cfg["detector.candidates"],
                        max_tracked=cfg["detector.max_tracked"], margin=1.8 if fps < 20 else 1.3,
                        max_reprojection_px=cfg["gates.max_reprojection_px"])
    link = SimLink(boot_offset_s=5.0, mode="LAND")
    imu_rng = np.random.default_rng(seed + 11)
    imu_sigma = math.radians(0.5)
    os.makedirs(out_dir, exist_ok=True)
    writer = FrameWriter(os.path.join(out_dir, "demo.avi"), fps, camera.width, camera.height) if video else None
    frames_dir = os.path.join(out_dir, "frames") if raw_frames else None
    if frames_dir:
        os.makedirs(frames_dir, exist_ok=True)
        for old in os.listdir(frames_dir):  # a shorter run must not leave an older run's frames behind
            if old.endswith(".png"):
                os.remove(os.path.join(frames_dir, old))
    log_dir = os.path.join(out_dir, "log")
    if os.path.isdir(log_dir):
        for old in ("frames.jsonl", "events.jsonl", "meta.json"):
            if os.path.exists(os.path.join(log_dir, old)):
                os.remove(os.path.join(log_dir, old))
    flightlog = FlightLog(log_dir, meta={"config": cfg, "camera": {
        "fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy, "dist": list(camera.dist),
        "width": camera.width, "height": camera.height}, "pad": {"width_m": pad.width_m, "height_m": pad.height_m},
        "demo": {"seed": seed, "fps": fps}})
    bar = Progress(len(states), "demo") if progress else None
    records = []
    now = {"t": 0.0, "t0": 0.0}  # the simulation's clock: a frame's capture time plus the pipeline's own time
    current = {}

    def clock():
        return now["t"] + (time.perf_counter() - now["t0"])

    def on_record(rec, image):
        st, truth, att = current["state"], current["truth"], current["att"]
        records.append(_frame_record(rec, st, truth, att, loop, camera, pad, frames_dir))
        if writer is not None:
            writer.write(_annotate(image, truth, rec, records[-1]["filtered"], st.t))
        if bar:
            bar.update(1, f"h {st.position_m[2]:5.1f} m")

    def source():
        ground = Ground("procedural", seed=seed + 5)
        for (img, truth), st in zip(render_descent(states, camera, pad, ground=ground, supersample=supersample),
                                    states):
            if isinstance(detector, TruthBoxDetector):
                detector.truth = truth
            name = f"{st.index:04d}.png"
            if frames_dir:
                _core.imwrite(os.path.join(frames_dir, name), img, 95)
            att = (st.roll + imu_rng.normal(0, imu_sigma), st.pitch + imu_rng.normal(0, imu_sigma), st.yaw)
            link.feed_attitude(st.t, *att)
            current.update(state=st, truth=truth, att=att)
            now["t"], now["t0"] = st.t, time.perf_counter()
            yield Frame(img, st.t, st.index, name)

    t_start = time.perf_counter()
    loop = FlightLoop(cfg, source(), camera, pad, link=link, log=_DemoLog(flightlog, on_record), pipeline=pipeline,
                      clock=clock)
    stats = loop.run()
    flightlog.close()
    if bar:
        bar.close()
    if writer is not None:
        writer.close()
    wall = time.perf_counter() - t_start
    summary = summarise_demo(records, fps)
    summary.update({"note": note, "frames": len(records), "fps": fps, "seconds": seconds, "seed": seed,
                    "wall_s": round(wall, 2), "tracker": dict(pipeline.tracker.stats) if pipeline.tracker else {},
                    "fallbacks": sum(1 for r in records if r.get("fallback")), "sent": stats.sent,
                    "gated": stats.gated, "reasons": stats.reasons, "log": log_dir,
                    "frames_dir": frames_dir,
                    "video": None if writer is None else writer.path, "video_kind": None if writer is None else writer.kind,
                    "try": next_commands(out_dir, records, fps) if frames_dir else []})
    with open(os.path.join(out_dir, "frames.jsonl"), "w") as f:
        for r in records:
            f.write(json.dumps({k: v for k, v in r.items() if k != "fallback"}) + "\n")
    plot_path = os.path.join(out_dir, "trajectory.png")
    write_trajectory_plot(records, plot_path)
    summary["plot"] = plot_path
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return summary


def _frame_record(rec, st, truth, att, loop, camera, pad, frames_dir):
    """The demo's line of frames.jsonl for one flight-loop record, against the truth."""
    box = rec.get("box") or {}
    pose = rec.get("pose")
    found = pose is not None and "corners" in rec
    filt = None
    if loop.kf.initialised and not loop.kf.stale(st.t):
        p, _ = loop.kf.predicted(st.t)  # the pad relative to the camera, pad-NED axes
        filt = [float(-p[1]), float(-p[0]), float(p[2])]  # the camera in the pad frame (x = E, y = N, z = -D)
    out = {"index": st.index, "t": st.t, "true": [float(v) for v in st.position_m],
           "true_rpy_deg": [round(math.degrees(a), 4) for a in (st.roll, st.pitch, st.yaw)],
           "attitude_deg": [round(math.degrees(att[0]), 2), round(math.degrees(att[1]), 2)],
           "visible": truth["visible"], "pad_px": truth["pad_px"], "source": box.get("source", "none"),
           "bbox": [round(float(v), 2) for v in box["box"]] if box.get("box") else None,
           "found": bool(found), "measured": pose["position_m"] if found else None, "filtered": filt,
           "sent": bool(rec.get("sent")), "gates": rec.get("gates") or [],
           "ms": round(float(rec.get("ms_estimate", 0.0)) + float(box.get("ms", 0.0)), 3),
           "fallback": box.get("fallback_from") == "tracked"}
    if frames_dir:
        out["image"] = f"frames/{st.index:04d}.png"
        rec["frame_file"] = f"../frames/{st.index:04d}.png"  # the flight log's record names its frame (replay)
    if found:
        out["corner_err_px"] = float(np.mean(np.linalg.norm(np.asarray(rec["corners"])
                                                            - np.asarray(truth["corners_px"]), axis=1)))
    return out


def _xywh(b):
    """[x, y, w, h] of a core Box or a sequence."""
    if hasattr(b, "w"):
        return [b.x, b.y, b.w, b.h]
    return list(b)[:4]


def next_commands(out_dir, records, fps):
    """What to run next on the demo's own frames: estimate (with the attitude the demo gave the pose) and
    detect on the frame at 4 s (or the first found frame), and the flight loop on all the frames."""
    pick = next((r for r in records if r["index"] == int(round(4 * fps)) and r["found"]), None)
    pick = pick or next((r for r in records if r["found"]), records[len(records) // 2])
    img = os.path.join(out_dir, "frames", f"{pick['index']:04d}.png")
    roll, pitch = pick["attitude_deg"]
    return [f"padpose estimate {img} --attitude={roll:g},{pitch:g}",
            f"padpose detect {img}",
            "T0=$(( $(date +%s) + 5 ))",
            f"python -m padpose.sim.autopilot --flight {os.path.join(out_dir, 'frames.jsonl')} --t0 $T0 &",
            f"padpose run --source {os.path.join(out_dir, 'frames')} --fps {fps:g} --start-time $T0"]


def summarise_demo(records, fps):
    """Per-second rows (the frame at each whole second) and error statistics over the frames where the pad
    was fully in view. Height error = |z_est - z| / z; horizontal = |(x, y)_est - (x, y)| / z (position_m)."""
    rows = []
    step = max(1, int(round(fps)))
    for r in records[::step]:
        row = {"t": round(r["t"], 2), "true": r["true"], "visible": r["visible"], "source": r["source"],
               "filtered": r["filtered"], "measured": r["measured"]}
        if r["filtered"] is not None and r["visible"]:
            z = r["true"][2]
            row["height_err_pct"] = 100 * abs(r["filtered"][2] - z) / z
            row["horiz_err_pct"] = 100 * math.hypot(r["filtered"][0] - r["true"][0], r["filtered"][1] - r["true"][1]) / z
        rows.append(row)
    vis = [r for r in records if r["visible"]]
    found = [r for r in vis if r["found"]]
    filt = [r for r in vis if r["filtered"] is not None]

    def errs(rs, key):
        h = [abs(r[key][2] - r["true"][2]) / r["true"][2] for r in rs]
        xy = [math.hypot(r[key][0] - r["true"][0], r[key][1] - r["true"][1]) / r["true"][2] for r in rs]
        return h, xy

    out = {"rows": rows, "visible_frames": len(vis), "found_frames": len(found),
           "found_rate": len(found) / max(1, len(vis))}
    for key, rs in (("measured", found), ("filtered", filt)):
        h, xy = errs(rs, key)
        out[key] = {"n": len(rs),
                    "height_err_med_pct": 100 * float(np.median(h)) if h else float("nan"),
                    "height_err_p95_pct": 100 * float(np.percentile(h, 95)) if h else float("nan"),
                    "horiz_err_med_pct": 100 * float(np.median(xy)) if xy else float("nan"),
                    "horiz_err_p95_pct": 100 * float(np.percentile(xy, 95)) if xy else float("nan")}
    ce = [r["corner_err_px"] for r in found if "corner_err_px" in r]
    out["corner_err_mean_px"] = float(np.mean(ce)) if ce else float("nan")
    out["corner_err_median_px"] = float(np.median(ce)) if ce else float("nan")
    # A pose more than 10 % off in height counts as a wrong find (the filter's gate should reject it).
    out["wrong_finds"] = int(sum(1 for r in found if abs(r["measured"][2] - r["true"][2]) > 0.1 * r["true"][2]))
    ms = [r["ms"] for r in records if r["found"]]
    out["pipeline_ms_median"] = float(np.median(ms)) if ms else float("nan")
    return out


def format_table(summary) -> str:
    lines = [f"{'t s':>5} {'true x':>7} {'true y':>7} {'true h':>7} | {'est x':>7} {'est y':>7} {'est h':>7} | "
             f"{'h err %':>7} {'xy err %':>8}  box"]
    for r in summary["rows"]:
        tx, ty, tz = r["true"]
        if r["filtered"] is not None and r["visible"]:
            ex, ey, ez = r["filtered"]
            note = "" if r["measured"] is not None else " (predicted: no measurement this frame)"
            lines.append(f"{r['t']:5.1f} {tx:7.2f} {ty:7.2f} {tz:7.2f} | {ex:7.2f} {ey:7.2f} {ez:7.2f} | "
                         f"{r['height_err_pct']:7.2f} {r['horiz_err_pct']:8.2f}  {r['source']}{note}")
        else:
            why = "pad not fully in view" if not r["visible"] else "no estimate"
            lines.append(f"{r['t']:5.1f} {tx:7.2f} {ty:7.2f} {tz:7.2f} | {'-':>7} {'-':>7} {'-':>7} | "
                         f"{'-':>7} {'-':>8}  {r['source']} ({why})")
    m, f = summary["measured"], summary["filtered"]
    lines.append("")
    lines.append(f"pad fully in view in {summary['visible_frames']} of {summary['frames']} frames; found in "
                 f"{summary['found_frames']} ({100 * summary['found_rate']:.1f} %)")
    lines.append(f"per frame (measured): height error median {m['height_err_med_pct']:.2f} % (p95 "
                 f"{m['height_err_p95_pct']:.2f} %), horizontal median {m['horiz_err_med_pct']:.2f} % of height "
                 f"(p95 {m['horiz_err_p95_pct']:.2f} %), corners {summary['corner_err_median_px']:.3f} px median "
                 f"({summary['corner_err_mean_px']:.3f} mean); {summary['wrong_finds']} wrong finds (height off > 10 %)")
    lines.append(f"filtered (Kalman):    height error median {f['height_err_med_pct']:.2f} % (p95 "
                 f"{f['height_err_p95_pct']:.2f} %), horizontal median {f['horiz_err_med_pct']:.2f} % of height "
                 f"(p95 {f['horiz_err_p95_pct']:.2f} %)")
    tr = summary["tracker"]
    lines.append(f"boxes: {tr.get('detector', 0)} detector, {tr.get('tracked', 0)} tracked, {tr.get('none', 0)} none "
                 f"({summary.get('fallbacks', 0)} tracked frames lost the pad and went to the detector at once); "
                 f"pipeline {summary['pipeline_ms_median']:.2f} ms median per found frame")
    return "\n".join(lines)


def write_trajectory_plot(records, path):
    from . import _core
    from .eval import plot

    t = np.array([r["t"] for r in records])
    true = np.array([r["true"] for r in records])
    meas = np.array([r["measured"] if r["measured"] is not None else [np.nan] * 3 for r in records])
    # The filter keeps predicting for a while after the pad leaves the view: plot it only while in view.
    filt = np.array([r["filtered"] if r["filtered"] is not None and r["visible"] else [np.nan] * 3 for r in records])
    panels = []
    for k, name in ((2, "HEIGHT M"), (0, "X M (PAD RIGHT)"), (1, "Y M (PAD TOP)")):
        panels.append(plot.chart([
            {"x": t, "y": true[:, k], "colour": (0, 0, 0), "label": "TRUE", "thickness": 2},
            {"x": t, "y": meas[:, k], "colour": (0, 0, 220), "label": "MEASURED", "style": "dots"},
            {"x": t, "y": filt[:, k], "colour": (0, 160, 0), "label": "FILTERED", "thickness": 1},
        ], width=720, height=260, title=f"ESTIMATED VS TRUE: {name}", xlabel="TIME S"))
    img = plot.stack(panels, cols=1)
    _core.imwrite(path, np.ascontiguousarray(img), 95)
    return path


def run(args):
    if args.seconds <= 0 or args.fps <= 0:
        raise UsageError("--seconds and --fps must be positive")
    if args.frames is not None and args.frames < 1:
        raise UsageError("--frames must be at least 1")
    if args.start_height <= 1.0:
        raise UsageError("--start-height must be above 1 m")
    if args.supersample < 1 or args.supersample > 4:
        raise UsageError("--supersample must be 1-4")
    s = run_demo(args.out, args.seconds, args.fps, args.frames, args.start_height, args.seed, args.supersample,
                 args.no_detector, not args.no_video, progress=True, raw_frames=not args.no_frames)
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"padpose demo: {s['frames']} frames, {s['seconds']:g} s at {s['fps']:g} fps, seed {s['seed']}")
    print(f"note: {s['note']}")
    print("attitude: the simulated IMU's roll and pitch (0.5 deg noise) go to the pose as its prior")
    print(format_table(s))
    wrote = ([f"{s['video']} ({s['video_kind']})"] if s["video"] else []) + [
        s["plot"], os.path.join(args.out, "frames.jsonl"), os.path.join(args.out, "summary.json")] + (
        [f"{s['frames']} raw frames in {s['frames_dir']}/"] if s["frames_dir"] else [])
    print(f"wrote {', '.join(wrote)} in {s['wall_s']:.1f} s")
    if s["try"]:
        print("next, on the demo's own frames (the last two: the flight loop against a fake autopilot):")
        for c in s["try"]:
            print("  " + c)
    return 0
