"""Scenario suites of rendered frames with exact truth, and the pose/corner error metrics.

A suite is a list of ``Case``: a pose, render settings (a randomised camera, ``sensor.sample_model``:
optics blur 0.3-1.2 px, motion blur up to 4 px, shot and read noise, the Pi camera's colour filter array,
demosaic, sRGB curve and 4:2:0, JPEG 70-95; a cast shadow on some), a ground and truth. ``run_case``
renders it, runs the pipeline on a detector-like box (the truth box with seeded jitter), and returns the
errors. Grounds (``make_ground``): smooth procedural noise, real photos at their true scale
(``render.true_scale_photos``), and busy ones at true scale: brick, gravel, tarmac with painted lines.
Errors follow the README's definitions:
  height error   |z_est - z_true| / z_true of position_m (camera height above the pad plane);
  lateral error  |(t_x, t_y)_est - (t_x, t_y)_true| / z_true, t = pad centre in the camera frame
                 (what LANDING_TARGET carries), as a fraction of the height;
  rotation error angle of R_est^T R_true, degrees;
  corner error   mean distance of the four corners to the truth, pixels;
  corner shift   each corner's signed error along its diagonal, outward positive, split by whether its
                 quadrant is brighter than the ground beside it ("bright") or darker ("dark"): an edge
                 located on gamma-encoded levels moves bright corners out and dark ones in.
Every scoring call takes ``method``: ``lines`` (the default corner method), ``paper`` (the seed
paper's Canny + Hough + Harris) or ``sharp`` (Sharp, Shakernia & Sastry: ``padpose.sharp``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from ..pipeline import DEFAULT_METHOD, METHOD_HELP, METHODS, Pipeline
from ..sim.render import Ground, pose_from_attitude, render_frame, true_scale_photos
from ..sim.sensor import sample_model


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
    ground: str | None = None  # the ground kind of this case (GROUND_KINDS); None: the caller's




def frame_estimator(method="lines", corner_options=None):
    """The frame + box -> pose call of one method, as ``fn(img, box, camera, pad, attitude, pose_options)
    -> FrameResult``: the one ``pipeline.Pipeline`` of that method, given the box. ``corner_options``,
    when given, is used as it is (its method included). An unknown method raises ValueError."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: one of {', '.join(METHODS)}")
    return lambda img, box, camera, pad, att, popt: Pipeline(
        camera, pad, method=method, corner_options=corner_options, pose_options=popt).process(img, att, box=box)


GROUND_KINDS = ("procedural", "photo", "brick", "gravel", "tarmac")
GROUND_SETS = {"procedural": ("procedural",), "photo": ("photo",), "busy": ("brick", "gravel", "tarmac"),
               "mixed": ("photo", "brick", "procedural", "gravel", "photo", "tarmac")}


def _sample_cases(n, seed, pad, h_range, tilt_deg, attitude_noise_deg, effects, camera, grounds="mixed"):
    rng = np.random.default_rng(seed)
    cases = []
    padm = _core.pad_preset(pad)
    kinds = GROUND_SETS[grounds]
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
            render = {"sensor": sample_model(rng)}
            if rng.random() < 0.3:  # a cast shadow across the pad: skylight only, its edge blurred by the sun's disc
                ext = max(padm.width_m, padm.height_m) / 2
                render["shadow"] = (float(rng.uniform(0.4, 0.7)), float(rng.uniform(-0.6, 0.6) * ext),
                                    float(rng.uniform(0, 360)), float(rng.uniform(0.01, 0.08)))
        cases.append(Case(h, x, y, yaw, pitch, roll, pad, int(rng.integers(1 << 30)), render, attitude_noise_deg,
                          kinds[len(cases) % len(kinds)]))
    return cases


def full_suite(n, seed=1, camera=None, effects=True, grounds="mixed"):
    """The full pad at 2-30 m, any yaw, roll and pitch within 15 deg, no attitude."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    return _sample_cases(n, seed, "paper", (2.0, 30.0), 15.0, None, effects, camera, grounds)


def quarter_suite(n, seed=2, camera=None, effects=True, attitude_noise_deg=0.5, grounds="mixed"):
    """The paper's quarter pad at 6.65-16.1 m with the attitude given (0.5 deg noise)."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    return _sample_cases(n, seed, "paper_quarter", (6.65, 16.1), 15.0, attitude_noise_deg, effects, camera, grounds)


_PHOTOS: dict = {}


def suite_photos(limit=48):
    """The true-scale ground photos the suites draw from (cached; empty without ../shared/data)."""
    if limit not in _PHOTOS:
        _PHOTOS[limit] = true_scale_photos(limit=limit)
    return _PHOTOS[limit]


def make_ground(kind, seed, photos=None):
    """The ground of a case: kind one of GROUND_KINDS ("photo" falls back to "brick" without photos; photos:
    a true_scale_photos list, default suite_photos()). Busy textures are turned by a seeded angle, a quarter
    of them not at all (a course or a painted line along the pad's sides)."""
    rng = np.random.default_rng(seed)
    angle = 0.0 if rng.random() < 0.25 else float(rng.uniform(0, 180))
    offset = tuple(float(v) for v in rng.uniform(-1, 1, 2))
    if kind == "photo":
        photos = suite_photos() if photos is None else photos
        if photos:
            name, img, mpt = photos[seed % len(photos)]
            return Ground("photo", seed=seed, photo=img, metres_per_texel=mpt, angle_deg=float(rng.uniform(0, 360)),
                          offset_m=offset)
        kind = "brick"
    if kind in ("brick", "gravel", "tarmac"):
        return Ground(kind, seed=seed, angle_deg=angle, offset_m=offset)
    return Ground("procedural", seed=seed)


def run_case(case: Case, camera=None, ground=None, photos=None, supersample=3, box_jitter=0.05,
             corner_options=None, pose_options=None, method="lines"):
    """Renders a case (on its own ground kind, or ``ground`` when given) and scores it (``score_frame``) with
    one box jitter: ``run_case_boxes`` with one."""
    return run_case_boxes(case, (box_jitter,), camera=camera, ground=ground, photos=photos, supersample=supersample,
                          corner_options=corner_options, pose_options=pose_options, method=method)[0]


def run_case_boxes(case: Case, box_jitters=(0.0, 0.05), camera=None, ground=None, photos=None, supersample=3,
                   corner_options=None, pose_options=None, method="lines"):
    """Renders a case (on its own ground kind, or ``ground`` when given) once and scores it (``score_frame``)
    once per box jitter (0: the truth box): a list of score dicts in the order of ``box_jitters``."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset(case.pad)
    img, truth, R, C = render_case(case, camera, ground, photos, supersample)
    return [score_frame(case, img, truth, pad, R, C, camera, j, corner_options, pose_options, method)[0]
            for j in box_jitters]


def render_case(case: Case, camera=None, ground=None, photos=None, supersample=3):
    """A case's frame on its own ground kind (or ``ground`` when given): (image, truth, R, C)."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    R, C = pose_from_attitude(case.height, case.x, case.y, case.yaw, case.pitch, case.roll)
    kind = ground or case.ground or "procedural"
    img, truth = render_frame(camera, _core.pad_preset(case.pad), R, C, ground=make_ground(kind, case.seed, photos),
                              supersample=supersample, seed=case.seed, **case.render)
    return img, truth, R, C


def render_cases(cases, cache=""):
    """(case, image, truth, R, C) for each case (``render_case``); with ``cache`` a folder that keeps each
    render as a pickle (by pad and seed), so that a rebuilt core is scored on the same frames."""
    import os
    import pickle

    for c in cases:
        path = os.path.join(cache, f"{c.pad}_{c.seed}.pkl") if cache else None
        if path and os.path.exists(path):
            with open(path, "rb") as fh:
                yield c, *pickle.load(fh)
            continue
        frame = render_case(c)
        if path:
            with open(path, "wb") as fh:
                pickle.dump(frame, fh)
        yield c, *frame


def score_frame(case: Case, img, truth, pad, R, C, camera, box_jitter=0.05, corner_options=None, pose_options=None,
                method="lines"):
    """Runs the pipeline of ``method`` (see ``frame_estimator``) on one rendered frame of ``case`` and
    scores it against ``truth``: a detector-like box (each edge off by up to ``box_jitter`` of the size),
    the case's attitude noise, and the error definitions at the top of this module. Every method gets the
    same box and attitude. Returns (scores dict, FrameResult or None)."""
    estimate = frame_estimator(method, corner_options)
    base = {"height": case.height, "yaw_deg": math.degrees(case.yaw), "pad_px": truth["pad_px"],
            "attitude": case.attitude_noise_deg is not None, "ground": case.ground,
            "shadow": "shadow" in case.render}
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
    ec = np.linalg.norm(np.asarray(res.observation.corners) - tc, axis=1)
    out["corner_err_px"] = float(np.mean(ec))
    out["corner_errs_px"] = ec.tolist()
    out["corner_shift"] = corner_shifts(img, truth, np.asarray(res.observation.corners))
    # Each point's error against its reported 1-sigma (per image axis): z = |error| / (sqrt 2 sigma).
    tp, ids = np.asarray(truth["points_px"], float), np.asarray(res.observation.point_ids, int)
    if len(res.observation.point_sigma_px) == len(ids) and ids.size and ids.max() < len(tp):
        d = np.asarray(res.observation.points, float) - tp[ids]
        out["point_errs_px"] = np.linalg.norm(d, axis=1).tolist()
        out["point_sigma_px"] = list(map(float, res.observation.point_sigma_px))
        cov = np.asarray(res.observation.point_cov_px, float)
        if cov.shape == (2 * len(ids), 2 * len(ids)):
            out["point_err_xy_px"] = d.ravel().tolist()
            out["point_cov_px"] = cov.ravel().tolist()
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
    out["pose_z"] = pose_z(p, t_true, np.asarray(R, float).T)
    return out, res


def rotation_log(R):
    """The rotation vector w (rad) of a rotation matrix: R = exp([w]x)."""
    R = np.asarray(R, float)
    c = float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    a = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    if a < 1e-8:
        return v
    if a > math.pi - 1e-6:  # a half turn: the axis from the symmetric part
        k = int(np.argmax(np.diag(R)))
        axis = (R[:, k] + np.eye(3)[k]) / math.sqrt(2 * (1 + R[k, k]))
        return a * axis
    return v * (a / math.sin(a))


POSE_AXES = ("x", "y", "z", "rx", "ry", "rz")


def pose_z(pose, t_cam_pad_true, R_cam_pad_true):
    """A pose's errors against its reported covariance, per axis (POSE_AXES): the pad centre in the camera
    frame (t_cam_pad - truth) / sqrt(diag t_cov), and the rotation error w (R_true = exp([w]x) R_cam_pad,
    camera frame) / sqrt(diag R_cov). An honest covariance gives each axis an RMS of 1 over many frames."""
    et = np.asarray(pose.t_cam_pad, float) - np.asarray(t_cam_pad_true, float)
    w = rotation_log(np.asarray(R_cam_pad_true, float) @ np.asarray(pose.R_cam_pad, float).T)
    st = np.sqrt(np.clip(np.diag(np.asarray(pose.t_cov, float)), 1e-300, None))
    sr = np.sqrt(np.clip(np.diag(np.asarray(pose.R_cov, float)), 1e-300, None))
    return [float(v) for v in np.concatenate([et / st, w / sr])]


def corner_shifts(img, truth, corners):
    """Each corner's signed error along its diagonal (outward positive, px) with whether its quadrant is
    brighter than the ground just outside it: [(shift, bright bool)]. The brightness is the frame's luma
    1.5-3.5 px inside and outside the corner along the diagonal."""
    tc = np.asarray(truth["corners_px"], float)
    centre = np.asarray(truth["points_px"], float)[4]
    g = img.astype(float) @ np.array([0.114, 0.587, 0.299]) if img.ndim == 3 else img.astype(float)
    out = []
    for k in range(4):
        d = tc[k] - centre
        d /= np.linalg.norm(d)

        def luma(t):
            vals = []
            for s_ in t:
                u, v = tc[k] + s_ * d
                iu, iv = int(round(u)), int(round(v))
                if 0 <= iu < g.shape[1] and 0 <= iv < g.shape[0]:
                    vals.append(g[iv, iu])
            return float(np.mean(vals)) if vals else float("nan")
        inside, outside = luma((-1.5, -2.5, -3.5)), luma((1.5, 2.5, 3.5))
        out.append((float((corners[k] - tc[k]) @ d), bool(inside > outside)))
    return out


def summarise(results):
    ok = [r for r in results if r["found"]]
    def stat(key, q):
        v = [r[key] for r in ok]
        return float(np.percentile(v, q)) if v else float("nan")
    allc = [e for r in ok for e in r.get("corner_errs_px", [])]
    shifts = [s_ for r in ok for s_ in r.get("corner_shift", [])]
    bright = [v for v, b in shifts if b]
    dark = [v for v, b in shifts if not b]
    nan = float("nan")
    return {
        "n": len(results), "found": len(ok), "found_rate": len(ok) / max(1, len(results)),
        "height_med": stat("height_err", 50), "height_p95": stat("height_err", 95),
        "lateral_med": stat("lateral_err", 50), "lateral_pad_med": stat("lateral_pad_err", 50),
        "rot_med_deg": stat("rot_err_deg", 50), "corner_mean_px": float(np.mean([r["corner_err_px"] for r in ok])) if ok else nan,
        "corner_p95_px": float(np.percentile(allc, 95)) if allc else nan,
        "corner_max_px": float(np.max(allc)) if allc else nan,
        "shift_bright_px": float(np.mean(bright)) if bright else nan,
        "shift_dark_px": float(np.mean(dark)) if dark else nan,
        "systematic_px": float(np.mean(bright) - np.mean(dark)) if bright and dark else nan,
        **sigma_calibration(ok),
        **pose_calibration(ok),
    }


def sigma_calibration(results):
    """The reported point sigmas against the errors over the found frames of ``results``: z = |error| /
    (sqrt 2 sigma) per point, {"z_rms", "z_median", "z_p90"} (an honest per-axis sigma: RMS 1; a 2-D Gaussian
    gives a median of 0.83 and a p90 of 1.52). Where the frames carry the joint covariance (point_cov_px), how it
    holds across points (``joint_calibration``): "mean_z_rms" (the points' mean error per axis against its sigma
    under that covariance: what the shared lines' errors move together), "mean_z_rms_indep" (the same with the
    points taken as independent, the covariance's diagonal alone), "joint_z_rms" (sqrt(e^T C^+ e / rank) per
    frame); an honest covariance gives 1 for each."""
    z = np.asarray([e / (math.sqrt(2) * s_) for r in results if r.get("found")
                    for e, s_ in zip(r.get("point_errs_px", []), r.get("point_sigma_px", [])) if s_ > 0])
    nan = float("nan")
    return {"z_rms": float(np.sqrt(np.mean(z ** 2))) if z.size else nan, "z_median": float(np.median(z)) if z.size else nan,
            "z_p90": float(np.percentile(z, 90)) if z.size else nan, **joint_calibration(results)}


def joint_calibration(results):
    """The points' joint covariance (PadObservation.point_cov_px) against their errors, over the found frames of
    ``results`` that carry both: {"mean_z_rms", "mean_z_rms_indep", "joint_z_rms", "joint_frames"} (see
    ``sigma_calibration``)."""
    zm, zi, zj = [], [], []
    for r in results:
        if not r.get("found") or "point_cov_px" not in r:
            continue
        e = np.asarray(r["point_err_xy_px"], float)
        C = np.asarray(r["point_cov_px"], float).reshape(e.size, e.size)
        n = e.size // 2
        for ax in (0, 1):
            a = np.zeros(e.size)
            a[ax::2] = 1.0 / n
            v, vi = float(a @ C @ a), float(np.sum(a ** 2 * np.diag(C)))
            if v > 0 and vi > 0:
                zm.append(float(a @ e) / math.sqrt(v))
                zi.append(float(a @ e) / math.sqrt(vi))
        w, U = np.linalg.eigh(C)
        keep = w > 1e-9 * max(float(w.max()), 1e-300)
        if keep.any():
            q = (U[:, keep].T @ e) / np.sqrt(w[keep])
            zj.append(math.sqrt(float(q @ q) / int(keep.sum())))
    nan = float("nan")
    rms = lambda v: float(np.sqrt(np.mean(np.square(v)))) if v else nan  # noqa: E731
    return {"mean_z_rms": rms(zm), "mean_z_rms_indep": rms(zi), "joint_z_rms": rms(zj), "joint_frames": len(zj)}


def pose_calibration(results):
    """The reported pose covariance against the errors over the found frames of ``results`` (``pose_z``):
    {"pose_z_rms": {axis: RMS}, "pose_z_p90": {axis: p90 of |z|}} per POSE_AXES (honest: RMS 1, p90 1.64 of a
    Gaussian)."""
    z = np.asarray([r["pose_z"] for r in results if r.get("found") and r.get("pose_z")], float).reshape(-1, len(POSE_AXES))
    nan = float("nan")
    return {"pose_z_rms": {a: float(np.sqrt(np.mean(z[:, k] ** 2))) if len(z) else nan for k, a in enumerate(POSE_AXES)},
            "pose_z_p90": {a: float(np.percentile(np.abs(z[:, k]), 90)) if len(z) else nan for k, a in enumerate(POSE_AXES)}}


def by_group(results, key):
    """summarise() of the results split by a function of each result: {group: summary}."""
    groups: dict = {}
    for r in results:
        groups.setdefault(key(r), []).append(r)
    return {g: summarise(v) for g, v in sorted(groups.items(), key=lambda kv: str(kv[0]))}


SIZE_BINS = ((0, 30), (30, 60), (60, 120), (120, 10000))


def size_bin(r):
    """The pad-size bin (px across) of a result, e.g. '30-60 px'."""
    for lo, hi in SIZE_BINS:
        if lo <= r["pad_px"] < hi:
            return f"{lo}-{hi} px" if hi < 10000 else f">= {lo} px"
    return "?"


__all__ = ["Case", "GROUND_KINDS", "METHODS", "POSE_AXES", "by_group", "corner_shifts", "frame_estimator", "full_suite",
           "make_ground", "pose_calibration", "pose_z", "quarter_suite", "rotation_log", "run_case", "run_case_boxes",
           "sigma_calibration", "size_bin", "summarise", "suite_photos"]


def main(argv=None):
    """Prints the core's accuracy on the two suites the tests assert (a benchmark, not a test), overall, by
    ground and by pad size: python -m padpose.eval.suites [--method lines|paper|sharp] [--n-full 40]
    [--n-quarter 24] [--seed-full 101] [--seed-quarter 102] [--grounds mixed|procedural|photo|busy]
    [--box-jitter 0.05] [--json]"""
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m padpose.eval.suites", description=main.__doc__)
    ap.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help="corner/pose method: " + METHOD_HELP)
    ap.add_argument("--n-full", type=int, default=40)
    ap.add_argument("--n-quarter", type=int, default=24)
    ap.add_argument("--seed-full", type=int, default=101)
    ap.add_argument("--seed-quarter", type=int, default=102)
    ap.add_argument("--supersample", type=int, default=3)
    ap.add_argument("--box-jitter", type=float, default=0.05,
                    help="each box edge moved by up to this fraction of the box (default 0.05; 0: the truth box)")
    ap.add_argument("--grounds", choices=sorted(GROUND_SETS), default="mixed",
                    help="mixed (photos at true scale, brick, gravel, tarmac, procedural: what the tests assert), or one set")
    ap.add_argument("--json", action="store_true", help="one JSON object per suite")
    a = ap.parse_args(argv)
    out = {}
    for name, cases in (("full_no_attitude", full_suite(a.n_full, seed=a.seed_full, grounds=a.grounds)),
                        ("quarter_with_attitude", quarter_suite(a.n_quarter, seed=a.seed_quarter, grounds=a.grounds))):
        res = [run_case(c, supersample=a.supersample, method=a.method, box_jitter=a.box_jitter) for c in cases]
        rnd = lambda d: {k: round(v, 4) if isinstance(v, float) else v for k, v in d.items()}  # noqa: E731
        s_ = {"method": a.method, "box_jitter": a.box_jitter, **rnd(summarise(res)),
              "by_ground": {g: rnd(v) for g, v in by_group(res, lambda r: r["ground"]).items()},
              "by_size": {g: rnd(v) for g, v in by_group(res, size_bin).items()}}
        s_["ms_corners_median"] = round(float(np.median([r["ms"].get("corners", np.nan) for r in res if r["found"]])), 3)
        out[name] = s_
        if a.json:
            print(name, json.dumps(s_), flush=True)
        else:
            print(format_summary(name, s_), flush=True)
    return 0


def format_summary(name, s):
    """A markdown table of one suite's summary: overall, by ground, by pad size."""
    head = ("| set | frames | found | corner mean / p95 / max px | bright / dark shift px | height med / p95 | "
            "lateral med | rotation med |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    def row(label, v):
        if not v["found"]:
            return f"| {label} | {v['n']} | 0 % | - | - | - | - | - |"
        return (f"| {label} | {v['n']} | {100 * v['found_rate']:.0f} % | {v['corner_mean_px']:.3f} / {v['corner_p95_px']:.2f} / "
                f"{v['corner_max_px']:.2f} | {v['shift_bright_px']:+.3f} / {v['shift_dark_px']:+.3f} | "
                f"{100 * v['height_med']:.2f} % / {100 * v['height_p95']:.2f} % | {100 * v['lateral_med']:.2f} % | "
                f"{v['rot_med_deg']:.2f} deg |")
    lines = [f"### {name}", "", head, row("all", s)]
    lines += [row(f"ground {g}", v) for g, v in s["by_ground"].items()]
    lines += [row(f"pad {g}", v) for g, v in s["by_size"].items()]
    if s.get("found"):
        zr, zp = s["pose_z_rms"], s["pose_z_p90"]
        lines += ["", "pose error / reported sigma (t_cam_pad x, y, z; rotation rx, ry, rz): RMS " +
                  " / ".join(f"{zr[a]:.2f}" for a in POSE_AXES) + ", p90 " + " / ".join(f"{zp[a]:.2f}" for a in POSE_AXES) +
                  f"; point error / point_sigma_px: RMS {s['z_rms']:.2f}, p90 {s['z_p90']:.2f}"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
