"""Scenario suites of rendered frames with exact truth, and the pose/corner error metrics.

A suite is a list of ``Case``: a pose, render settings and truth. ``run_case`` renders it, runs the
pipeline on a detector-like box (the truth box with seeded jitter), and returns the errors.
Errors follow the README's definitions:
  height error   |z_est - z_true| / z_true of position_m (camera height above the pad plane);
  lateral error  |(t_x, t_y)_est - (t_x, t_y)_true| / z_true, t = pad centre in the camera frame
                 (what LANDING_TARGET carries), as a fraction of the height;
  rotation error angle of R_est^T R_true, degrees;
  corner error   mean distance of the four corners to the truth, pixels.
Every scoring call takes ``method``: ``lines`` (the default corner method), ``paper`` (the seed
paper's Canny + Hough + Harris) or ``sharp`` (Sharp, Shakernia & Sastry: ``padpose.sharp``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from ..pipeline import METHODS, Pipeline
from ..sim.render import Ground, photo_grounds, pose_from_attitude, render_frame


@dataclass
class Case:
    height: float
    x: float
    y: float
    yaw: float  # radians
    pitch: float
    roll: float
    pad: str = "paper"
    seed: int = 0
    render: dict = field(default_factory=dict)
    attitude_noise_deg: float | None = None  # None: no attitude given




def frame_estimator(method="lines", corner_options=None):
    """The frame + box -> pose call of one method, as ``fn(img, box, camera, pad, attitude, pose_options)
    -> FrameResult``: ``pipeline.estimate_frame`` with ``CornerOptions.method`` set (lines, paper), or
    ``sharp.estimate_frame_sharp`` (sharp). ``corner_options``, when given, is used as it is (lines and
    paper only). An unknown method raises ValueError."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: one of {', '.join(METHODS)}")
    copt = corner_options if method != "sharp" else None
    return lambda img, box, camera, pad, att, popt: Pipeline(
        camera, pad, method=method, corner_options=copt, pose_options=popt).process(img, att, box=box)


def _sample_cases(n, seed, pad, h_range, tilt_deg, attitude_noise_deg, effects, camera):
    rng = np.random.default_rng(seed)
    cases = []
    padm = _core.pad_preset(pad)
    tries = 0
    while len(cases) < n and tries < 50 * n:
        tries += 1
        h = rng.uniform(*h_range)
        # Lateral offset keeping the pad in view: within ~60 % of the half field of view.
        half = 0.6 * h * min(camera.cx / camera.fx, camera.cy / camera.fy)
        x, y = rng.uniform(-half, half, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        pitch, roll = np.deg2rad(rng.uniform(-tilt_deg, tilt_deg, 2))
        R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
        from ..sim.render import pad_truth

        tr = pad_truth(camera, padm, R, C)
        if not tr["visible"]:
            continue
        render = {}
        if effects:
            render = dict(blur_sigma=float(rng.uniform(0.3, 0.9)), noise_sigma=float(rng.uniform(1, 3)),
                          jpeg_quality=int(rng.integers(75, 95)), exposure=float(rng.uniform(0.8, 1.15)),
                          white_balance=tuple(rng.uniform(0.92, 1.08, 3)), vignette=float(rng.uniform(0, 0.25)))
        cases.append(Case(h, x, y, yaw, pitch, roll, pad, int(rng.integers(1 << 30)), render, attitude_noise_deg))
    return cases


def full_suite(n, seed=1, camera=None, effects=True):
    """The full pad at 2-30 m, any yaw, roll and pitch within 15 deg, no attitude."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    return _sample_cases(n, seed, "paper", (2.0, 30.0), 15.0, None, effects, camera)


def quarter_suite(n, seed=2, camera=None, effects=True, attitude_noise_deg=0.5):
    """The paper's quarter pad at 6.65-16.1 m with the attitude given (0.5 deg noise)."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    return _sample_cases(n, seed, "paper_quarter", (6.65, 16.1), 15.0, attitude_noise_deg, effects, camera)


def make_ground(kind, seed, photos=None):
    if kind == "photo" and photos:
        return Ground("photo", seed=seed, photo=photos[seed % len(photos)], metres_per_texel=0.004 + 0.004 * (seed % 3))
    return Ground("procedural", seed=seed)


def run_case(case: Case, camera=None, ground="procedural", photos=None, supersample=3, box_jitter=0.05,
             corner_options=None, pose_options=None, method="lines"):
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset(case.pad)
    R, C = pose_from_attitude(case.height, case.x, case.y, case.yaw, case.pitch, case.roll)
    img, truth = render_frame(camera, pad, R, C, ground=make_ground(ground, case.seed, photos), supersample=supersample,
                              seed=case.seed, **case.render)
    out, _ = score_frame(case, img, truth, pad, R, C, camera, box_jitter, corner_options, pose_options, method)
    return out


def score_frame(case: Case, img, truth, pad, R, C, camera, box_jitter=0.05, corner_options=None, pose_options=None,
                method="lines"):
    """Runs the pipeline of ``method`` (see ``frame_estimator``) on one rendered frame of ``case`` and
    scores it against ``truth``: a detector-like box (each edge off by up to ``box_jitter`` of the size),
    the case's attitude noise, and the error definitions at the top of this module. Every method gets the
    same box and attitude. Returns (scores dict, FrameResult or None)."""
    estimate = frame_estimator(method, corner_options)
    base = {"height": case.height, "yaw_deg": math.degrees(case.yaw), "pad_px": truth["pad_px"],
            "attitude": case.attitude_noise_deg is not None}
    if truth.get("bbox") is None or not truth.get("visible"):
        return {**base, "found": False, "reason": "pad not fully in view", "ms": {}}, None
    rng = np.random.default_rng(case.seed + 7)
    x, y, w, h = truth["bbox"]
    j = rng.uniform(-box_jitter, box_jitter, 4)
    box = [x + j[0] * w, y + j[1] * h, w * (1 + j[2] - j[0]), h * (1 + j[3] - j[1])]
    att = None
    popt = pose_options or _core.PoseOptions()
    if case.attitude_noise_deg is not None:
        s = math.radians(case.attitude_noise_deg)
        att = _core.Attitude(case.roll + rng.normal(0, s), case.pitch + rng.normal(0, s), 0.0)
        if pose_options is None:
            popt.attitude_sigma_deg = max(case.attitude_noise_deg, 0.1)
    res = estimate(img, box, camera, pad, att, popt)
    out = {**base, "found": res.found, "reason": res.reason, "ms": res.ms}
    if not res.found:
        return out, res
    tc = np.asarray(truth["corners_px"])
    out["corner_err_px"] = float(np.mean(np.linalg.norm(np.asarray(res.observation.corners) - tc, axis=1)))
    p = res.pose
    pos = np.asarray(p.position_m)
    C = np.asarray(C, float)
    t_true = np.asarray(truth["t_cam_pad"])
    t_est = np.asarray(p.t_cam_pad)
    out["height_err"] = abs(pos[2] - C[2]) / C[2]
    out["lateral_err"] = float(np.linalg.norm(t_est[:2] - t_true[:2]) / C[2])
    out["lateral_pad_err"] = float(np.linalg.norm(pos[:2] - C[:2]) / C[2])
    out["rot_err_deg"] = _core.rotation_angle_deg(np.asarray(p.R_pad_cam), np.asarray(R))
    # The paper's percent formula, for its Table 4.
    out["paper_pct"] = [100 * abs((C[2] - pos[2]) / C[2]),
                        100 * abs((C[0] - pos[0]) / C[0]) if abs(C[0]) > 1e-9 else float("nan"),
                        100 * abs((C[1] - pos[1]) / C[1]) if abs(C[1]) > 1e-9 else float("nan")]
    out["sigma_z"] = float(math.sqrt(max(np.asarray(p.position_cov)[2, 2], 0)))
    out["err_z"] = float(pos[2] - C[2])
    return out, res


def summarise(results):
    ok = [r for r in results if r["found"]]
    def stat(key, q):
        v = [r[key] for r in ok]
        return float(np.percentile(v, q)) if v else float("nan")
    return {
        "n": len(results), "found": len(ok), "found_rate": len(ok) / max(1, len(results)),
        "height_med": stat("height_err", 50), "height_p95": stat("height_err", 95),
        "lateral_med": stat("lateral_err", 50), "lateral_pad_med": stat("lateral_pad_err", 50),
        "rot_med_deg": stat("rot_err_deg", 50), "corner_mean_px": float(np.mean([r["corner_err_px"] for r in ok])) if ok else float("nan"),
    }


__all__ = ["Case", "METHODS", "frame_estimator", "full_suite", "quarter_suite", "run_case", "summarise", "photo_grounds"]


def main(argv=None):
    """Prints the core's accuracy on the two suites the tests assert (a benchmark, not a test):
    python -m padpose.eval.suites [--method lines|paper|sharp] [--n-full 40] [--n-quarter 24] [--seed-full 101]
    [--seed-quarter 102]"""
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m padpose.eval.suites", description=main.__doc__)
    ap.add_argument("--method", choices=METHODS, default="lines", help="corner/pose method (default lines)")
    ap.add_argument("--n-full", type=int, default=40)
    ap.add_argument("--n-quarter", type=int, default=24)
    ap.add_argument("--seed-full", type=int, default=101)
    ap.add_argument("--seed-quarter", type=int, default=102)
    ap.add_argument("--supersample", type=int, default=4)
    ap.add_argument("--ground", choices=["procedural", "photo"], default="procedural",
                    help="procedural (what the tests assert) or real photos from ../shared/data")
    a = ap.parse_args(argv)
    photos = photo_grounds(limit=12) if a.ground == "photo" else []
    if a.ground == "photo" and not photos:
        raise SystemExit("no ground photos: ../shared/data (or $PADPOSE_DATA) is absent")
    ground = a.ground
    out = {}
    for name, cases in (("full_no_attitude", full_suite(a.n_full, seed=a.seed_full)),
                        ("quarter_with_attitude", quarter_suite(a.n_quarter, seed=a.seed_quarter))):
        res = [run_case(c, ground=ground, photos=photos, supersample=a.supersample, method=a.method) for c in cases]
        s = summarise(res)
        errs = [r["corner_err_px"] for r in res if r["found"] and r["pad_px"] >= 20]
        s["corner_median_px"] = float(np.median(errs)) if errs else float("nan")
        s["ms_corners_median"] = float(np.median([r["ms"].get("corners", np.nan) for r in res if r["found"]]))
        out[name] = {"method": a.method, **{k: round(v, 4) if isinstance(v, float) else v for k, v in s.items()}}
        print(name, json.dumps(out[name]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
