#!/usr/bin/env python3
"""Is the pose's reported covariance honest? Renders the accuracy suites' frames (``padpose.eval.suites``:
the full pad without attitude, the quarter pad with it), scores each with the suites' own
``score_frame`` (the truth box, or a jittered one: ``--box-jitter``) and compares every found pose's error
with its covariance per axis (``suites.pose_z``): the pad centre in the camera frame (t_cam_pad, against
``PoseEstimate.t_cov``: what LANDING_TARGET and TARGET_RELATIVE carry) and the rotation (a small rotation in
the camera frame, against ``PoseEstimate.R_cov``). Prints per suite and axis the RMS and p90 of
z = error / sigma (honest: RMS 1, p90 1.64), the same for the points (``point_sigma_px``; and their joint
covariance ``point_cov_px``: ``suites.joint_calibration``), and the height and
rotation errors (medians), so a covariance change that moves the pose shows.

    PYTHONPATH=build/python .venv/bin/python tools/pose_calibration.py [--seed-full 7] [--seed-quarter 8]
        [--n-full 40] [--n-quarter 24] [--box-jitter 0 0.05] [--cache DIR] [--json]

``--cache DIR`` keeps the renders (one pickle a case) so that a rebuilt core is scored on the same frames.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from sigma_calibration import add_suite_arguments, calibration_suites  # this folder's tool


def score(cases, box_jitters, cache):
    """{box_jitter: [score dict per case]} (suites.score_frame's)."""
    from padpose import _core
    from padpose.eval.suites import render_cases, score_frame

    camera = _core.camera_preset("rpi_v2_640x480")
    out = {j: [] for j in box_jitters}
    for c, img, truth, R, C in render_cases(cases, cache):
        pad = _core.pad_preset(c.pad)
        for j in box_jitters:
            out[j].append(score_frame(c, img, truth, pad, R, C, camera, j)[0])
    return out


def summary(results):
    from padpose.eval.suites import POSE_AXES, pose_calibration, sigma_calibration

    ok = [r for r in results if r["found"]]
    pc = pose_calibration(ok)
    return {"n": len(results), "found": len(ok),
            "pose_z_rms": {a: round(pc["pose_z_rms"][a], 3) for a in POSE_AXES},
            "pose_z_p90": {a: round(pc["pose_z_p90"][a], 3) for a in POSE_AXES},
            "point_z_rms": round(sigma_calibration(ok)["z_rms"], 3),
            **{k: round(v, 3) for k, v in sigma_calibration(ok).items() if k.startswith(("mean_z", "joint_z"))},
            "height_med_pct": round(100 * float(np.median([r["height_err"] for r in ok])), 3) if ok else None,
            "rot_med_deg": round(float(np.median([r["rot_err_deg"] for r in ok])), 3) if ok else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_suite_arguments(ap)
    ap.add_argument("--box-jitter", type=float, nargs="+", default=[0.0, 0.05])
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from padpose.eval.suites import POSE_AXES

    for name, cases in calibration_suites(a):
        for j, res in score(cases, a.box_jitter, a.cache).items():
            s = summary(res)
            if a.json:
                print(name, json.dumps({"box_jitter": j, **s}), flush=True)
                continue
            rms = " / ".join("%.2f" % s["pose_z_rms"][k] for k in POSE_AXES)
            p90 = " / ".join("%.2f" % s["pose_z_p90"][k] for k in POSE_AXES)
            print(f"{name}, box jitter {j}: {s['found']} of {s['n']} posed; z = error / sigma (x, y, z, rx, ry, rz) "
                  f"RMS {rms}, p90 {p90}; point z RMS {s['point_z_rms']:.2f} (their mean per axis "
                  f"{s['mean_z_rms']:.2f}, as if independent {s['mean_z_rms_indep']:.2f}; joint {s['joint_z_rms']:.2f}); "
                  f"height median {s['height_med_pct']:.2f} %, rotation median {s['rot_med_deg']:.2f} deg", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
