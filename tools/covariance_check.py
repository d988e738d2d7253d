#!/usr/bin/env python3
"""Is the pose's reported uncertainty honest? Renders views with known truth through the closed loop's
camera model (padpose.sim.plane + the physically ordered sensor chain, randomised as
padpose.sim.sensor.sample_model draws it), estimates each with the pipeline (the autopilot's attitude given
with noise), and compares each axis of the pad's position in the camera frame (what LANDING_TARGET and
TARGET_RELATIVE carry) with the reported sigma (sqrt of the diagonal of PoseEstimate.t_cov, times
--scale).

    PYTHONPATH=build/python .venv/bin/python tools/covariance_check.py [--n 200] [--seed 1] [--scale 1]

Prints, per axis and for the lateral pair: the fraction of errors within 2 sigma (a Gaussian gives 0.954)
and the ratio of the median sigma to the errors' RMS (1 for an exact sigma).
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def collect(n: int, seed: int, heights=(2.0, 25.0)):
    import padpose
    from padpose.pipeline import estimate_frame
    from padpose.sim.plane import PlaneCamera, PlaneScene
    from padpose.sim.render import Ground, pose_from_attitude
    from padpose.sim.sensor import expose, sample_model

    cam = padpose.camera_preset("rpi_v2_640x480")
    pad = padpose.pad_preset("paper")
    rng = np.random.default_rng(seed)
    rows = []
    scenes = {}
    for i in range(n):
        gseed = int(rng.integers(0, 8))
        if gseed not in scenes:
            scenes[gseed] = PlaneCamera(cam, PlaneScene(pad, Ground("procedural", seed=100 + gseed), seed=gseed))
        pc = scenes[gseed]
        h = float(np.exp(rng.uniform(math.log(heights[0]), math.log(heights[1]))))
        roll, pitch = rng.uniform(-0.2, 0.2, 2)
        R, C = pose_from_attitude(h, rng.uniform(-0.25, 0.25) * h, rng.uniform(-0.2, 0.2) * h, rng.uniform(-math.pi, math.pi),
                                  pitch, roll)
        img = expose(pc.radiance(R, C), sample_model(rng, motion_blur_px=(0.0, 2.0)), i)
        from padpose.sim.render import pad_truth

        tr = pad_truth(cam, pad, R, C)
        if not tr["visible"]:
            continue
        noise = np.radians(0.5) * rng.standard_normal(2)
        att = padpose.Attitude(roll + noise[0], pitch + noise[1], 0.0)
        r = estimate_frame(img, tr["bbox"], cam, pad, attitude=att)
        if not r.found:
            continue
        err = np.asarray(r.pose.t_cam_pad) - np.asarray(tr["t_cam_pad"])
        sig = np.sqrt(np.diag(np.asarray(r.pose.t_cov)))
        rows.append((h, err, sig))
    return rows


def report(rows, scale: float = 1.0) -> dict:
    err = np.array([r[1] for r in rows])
    sig = np.array([r[2] for r in rows]) * scale
    out = {}
    for k, name in enumerate(("x", "y", "z")):
        z = np.abs(err[:, k]) / sig[:, k]
        out[name] = {"within_2_sigma": float(np.mean(z <= 2)),
                     "sigma_over_rms": float(np.median(sig[:, k]) / np.sqrt(np.mean(err[:, k] ** 2)))}
    lat = np.hypot(err[:, 0], err[:, 1])
    out["n"] = len(rows)
    out["lateral_error_median_pct_of_height"] = float(np.median(lat / np.array([r[0] for r in rows])) * 100)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the reported sigma by this")
    a = ap.parse_args(argv)
    rows = collect(a.n, a.seed)
    rep = report(rows, a.scale)
    print(f"{rep['n']} found views of {a.n}; lateral error median {rep['lateral_error_median_pct_of_height']:.3f} % of the height")
    for name in ("x", "y", "z"):
        r = rep[name]
        print(f"  {name}: within 2 sigma {r['within_2_sigma']:.3f}, median sigma / error RMS {r['sigma_over_rms']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
