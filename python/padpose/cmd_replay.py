"""``padpose replay LOG``: re-runs the pipeline on a flight log's saved frames and prints the same table.

Each record with a saved frame (``--save-frames jpg``) is estimated again with the box and the attitude
that the flight used; the table shows the new pose and, per frame, how far it lies from the logged one.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers):
    p = subparsers.add_parser(
        "replay", help="re-run the pipeline on a flight log and print the same table",
        description="Re-estimates every logged frame that has its image saved (padpose run --save-frames png) "
                    "with the box and attitude the flight used, and compares with the logged pose.",
        epilog="Example: padpose replay /var/log/padpose/20250101-120000 --json")
    p.add_argument("log", help="a flight log folder (holds meta.json and frames.jsonl)")
    p.add_argument("--json", action="store_true", help="one JSON line per frame, then a summary line")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    import padpose
    from padpose.cli import UsageError
    from padpose.flightlog import read_meta, read_records
    from padpose.pipeline import Pipeline

    folder = Path(args.log)
    try:
        meta = read_meta(folder)
        recs = read_records(folder)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{folder}: not a padpose flight log ({exc})") from exc
    try:  # meta.json as padpose run writes it; anything else is a log this cannot replay
        from .config import defaults

        # the run's config; a key an older log lacks has its default
        cam_m, pad_m, cfg = meta.get("camera"), meta.get("pad"), {**defaults(), **(meta.get("config") or {})}
        if not cam_m or not pad_m:
            raise UsageError(f"{folder}/meta.json has no camera or pad")
        cam = padpose.Camera(cam_m["fx"], cam_m["fy"], cam_m["cx"], cam_m["cy"], cam_m["dist"], cam_m["width"], cam_m["height"])
        names = [n.strip() for n in str(cfg["pad"]).split(",") if n.strip()] or [defaults()["pad"]]
        pads = [padpose.load_pad(n) if Path(n).exists() else padpose.pad_preset(n) for n in names]
        opts = padpose.PoseOptions()
        if cfg.get("mount"):
            opts.R_body_cam = np.asarray(cfg["mount"], float)
        if cfg.get("attitude.sigma_deg"):
            opts.attitude_sigma_deg = float(cfg["attitude.sigma_deg"])
        # A pipeline per pad (boxes: the flight's); a record of a several-pad flight names the pad it is of.
        pipes = {p.name: Pipeline(cam, p, method=cfg["method"], pose_options=opts) for p in pads}
        first = pipes[pads[0].name]
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"{folder}/meta.json: not the meta of a padpose flight log ({type(exc).__name__}: {exc})") from exc
    with_frames = [r for r in recs if isinstance(r, dict) and r.get("frame_file")]
    if not with_frames:
        raise UsageError(f"{folder}: no saved frames in the log (fly with --save-frames png or jpg to replay)")
    out = {"n": 0, "worst": 0.0}
    missing = bad = 0
    if not args.json:
        print(f"{'frame':>6} {'t_capture':>17} {'x_m':>7} {'y_m':>7} {'z_m':>7} {'rms_px':>6}  result")
    for r in with_frames:
        try:
            if _replay_one(r, folder, pipes.get(r.get("pad"), first), cfg, args.json, out) is None:
                missing += 1
        except (AttributeError, KeyError, TypeError, ValueError):  # a record padpose run did not write
            bad += 1
    n, worst = out["n"], out["worst"]
    summary = {"frames": len(with_frames), "compared": n, "max_difference_m": worst, "missing_frame_files": missing,
               "bad_records": bad}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"padpose replay: {len(with_frames)} frames, {n} compared, largest difference {worst:.6f} m"
              + (f", {missing} frame files missing or unreadable" if missing else "")
              + (f", {bad} records it could not use" if bad else ""), file=sys.stderr)
    return 0


def _replay_one(r, folder, pipe, cfg, as_json, out):
    """Re-estimates one record's frame through the pipeline with the flight's box and held outline, and prints
    its row (out: the running count and largest difference). False for a record without a box (the edge
    tracker's frames, which start from the last pose instead); None when its frame file is missing or
    unreadable: a run killed mid-flight may leave its last records' frames unwritten (never a frame without
    its record)."""
    import numpy as np

    import padpose

    box = (r.get("box") or {}).get("box")
    if not box:
        return False
    try:
        img = padpose.imread(str(folder / r["frame_file"]))
    except ValueError:
        return None
    a = r.get("attitude")
    att = padpose.Attitude(a["roll"], a["pitch"], a["yaw"]) if a and cfg["attitude.use_for_pose"] else None
    held = (r.get("box") or {}).get("prior")  # the tracked outline the flight refined first, if any
    fr = pipe.process(img, att, box=box, prior=held)
    pose = fr.pose if getattr(fr, "pose", None) is not None and fr.pose.ok else None
    pos = np.asarray(pose.position_m) if pose is not None else np.full(3, np.nan)
    logged = (r.get("pose") or {}).get("position_m")
    d = float(np.linalg.norm(pos - np.asarray(logged))) if logged is not None and pose is not None else None
    if d is not None:
        out["worst"] = max(out["worst"], d)
        out["n"] += 1
    if as_json:
        print(json.dumps({"index": r["index"], "position_m": None if pose is None else pos.tolist(),
                          "logged_position_m": logged, "difference_m": d}))
    else:
        what = "sent" if r.get("sent") else ("; ".join(r.get("gates") or []) or "-")
        rms = pose.reprojection_rms_px if pose is not None else float("nan")
        print(f"{r['index']:6d} {r['t_capture']:17.6f} {pos[0]:7.3f} {pos[1]:7.3f} {pos[2]:7.3f} {rms:6.2f}  {what}"
              + (f"  (replay differs by {d:.4f} m)" if d is not None and d > 1e-6 else ""))
    return True
