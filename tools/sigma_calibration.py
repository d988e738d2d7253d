#!/usr/bin/env python3
"""Are the corner stage's point sigmas honest? Renders the accuracy suites' frames (``padpose.eval.suites``:
the full pad without attitude, the quarter pad with it), finds the pad's points given the truth box
(``--box-jitter``), and compares each found point's error with its reported 1-sigma
(``PadObservation.point_sigma_px``, per image axis): z = |error| / (sqrt 2 sigma), whose RMS is 1 for an
honest sigma. Every found observation counts, also one whose pose is then refused. Prints per suite the
RMS, median and p90 of z, the points' error RMS and median sigma, and the pose stage's outcome (found, the
refusal reasons).

    PYTHONPATH=build/python .venv/bin/python tools/sigma_calibration.py [--seed-full 7] [--seed-quarter 8]
        [--n-full 40] [--n-quarter 24] [--box-jitter 0] [--cache DIR] [--json]

A median of z near 0.83 and a p90 near 1.52 are what a 2-D Gaussian of that sigma gives; "of the posed": the
points of the frames whose pose is then accepted.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import Counter

import numpy as np


def score(cases, box_jitter, cache, corner_options=None):
    from padpose import _core
    from padpose.eval.suites import render_cases

    camera = _core.camera_preset("rpi_v2_640x480")
    z, za, err, sig, reasons, rows = [], [], [], [], Counter(), []
    for c, img, truth, R, C in render_cases(cases, cache):
        if truth.get("bbox") is None or not truth.get("visible"):
            reasons["pad not fully in view"] += 1
            continue
        pad = _core.pad_preset(c.pad)
        rng = np.random.default_rng(c.seed + 7)
        x, y, w, h = truth["bbox"]
        j = rng.uniform(-box_jitter, box_jitter, 4)
        box = _core.Box(x + j[0] * w, y + j[1] * h, w * (1 + j[2] - j[0]), h * (1 + j[3] - j[1]))
        att, popt = None, _core.PoseOptions()
        if c.attitude_noise_deg is not None:
            s = math.radians(c.attitude_noise_deg)
            att = _core.Attitude(c.roll + rng.normal(0, s), c.pitch + rng.normal(0, s), 0.0)
            popt.attitude_sigma_deg = max(c.attitude_noise_deg, 0.1)
        obs = _core.detect_corners(img, box, camera, pad, corner_options or _core.CornerOptions())
        if not obs.found:
            reasons["corners: " + obs.reason] += 1
            continue
        tp = np.asarray(truth["points_px"], float)
        e = np.linalg.norm(np.asarray(obs.points, float) - tp[np.asarray(obs.point_ids)], axis=1)
        s_ = np.asarray(obs.point_sigma_px, float)
        pe = _core.estimate_pose(obs, camera, pad, att, popt)
        z += list(e / (math.sqrt(2) * s_))
        za += list(e / (math.sqrt(2) * s_)) if pe.ok else []
        err += list(e)
        sig += list(s_)
        reasons["found" if pe.ok else "pose: " + pe.reason.split("(")[0].strip()] += 1
        rows.append({"seed": c.seed, "pad_px": round(truth["pad_px"], 1), "ground": c.ground, "ok": bool(pe.ok),
                     "reason": pe.reason, "rms_px": round(pe.reprojection_rms_px, 3), "nrms": round(getattr(pe, "normalised_rms", 0.0), 3),
                     "err": np.round(e, 2).tolist(), "sigma": np.round(s_, 2).tolist()})
    z, za, err, sig = np.asarray(z), np.asarray(za), np.asarray(err), np.asarray(sig)
    out = {"n": len(cases), "points": int(z.size), "found": reasons.get("found", 0),
           "z_rms": float(np.sqrt(np.mean(z ** 2))) if z.size else float("nan"),
           "z_median": float(np.median(z)) if z.size else float("nan"),
           "z_p90": float(np.percentile(z, 90)) if z.size else float("nan"),
           "z_rms_posed": float(np.sqrt(np.mean(za ** 2))) if za.size else float("nan"),
           "err_rms_px": float(np.sqrt(np.mean(err ** 2))) if z.size else float("nan"),
           "sigma_median_px": float(np.median(sig)) if z.size else float("nan"),
           "outcomes": dict(reasons.most_common())}
    return out, rows


def add_suite_arguments(ap):
    """The two suites' seeds and sizes, and the render cache (this tool's and tools/pose_calibration.py's)."""
    ap.add_argument("--seed-full", type=int, default=7)
    ap.add_argument("--seed-quarter", type=int, default=8)
    ap.add_argument("--n-full", type=int, default=40)
    ap.add_argument("--n-quarter", type=int, default=24)
    ap.add_argument("--cache", default="", help="a folder that keeps the renders between runs")


def calibration_suites(a):
    """(name, cases) of the full pad without attitude and the quarter pad with it, as the arguments ask (a size
    of 0 leaves a suite out); makes the cache folder."""
    from padpose.eval.suites import full_suite, quarter_suite

    if a.cache:
        os.makedirs(a.cache, exist_ok=True)
    if a.n_full:
        yield "full_no_attitude", full_suite(a.n_full, seed=a.seed_full)
    if a.n_quarter:
        yield "quarter_with_attitude", quarter_suite(a.n_quarter, seed=a.seed_quarter)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_suite_arguments(ap)
    ap.add_argument("--box-jitter", type=float, default=0.0)
    ap.add_argument("--rows", action="store_true", help="also print each frame's points")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--set", default="", help="CornerOptions fields to set, e.g. edge_bias_px=0.3,edge_noise_gain=2")
    a = ap.parse_args(argv)
    from padpose import _core

    copt = _core.CornerOptions()
    for kv in filter(None, a.set.split(",")):
        k, v = kv.split("=")
        setattr(copt, k.strip(), type(getattr(copt, k.strip()))(float(v)))
    for name, cases in calibration_suites(a):
        s, rows = score(cases, a.box_jitter, a.cache, copt)
        if a.rows:
            for r in rows:
                print(json.dumps(r))
        if a.json:
            print(name, json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in s.items()}), flush=True)
        else:
            print(f"{name}: {s['found']} of {s['n']} found, {s['points']} points: z = |error| / (sqrt2 sigma) RMS "
                  f"{s['z_rms']:.2f} (of the posed: {s['z_rms_posed']:.2f}), median {s['z_median']:.2f}, p90 {s['z_p90']:.2f}; error RMS {s['err_rms_px']:.2f} px, "
                  f"sigma median {s['sigma_median_px']:.3f} px; {s['outcomes']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
