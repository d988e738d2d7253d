"""``padpose eval`` suites and their report: the paper's tables beside the paper's numbers.

The cases come from ``padpose.eval.suites`` (poses, render settings, attitude noise) and are scored
with its error definitions (see ``suites.run_case``). Frames are rendered with
``padpose.sim.composite.render_composite`` -- the same rays, distortion and truth as
``render.render_frame``, with the pad supersampled and the ground at one sample per pixel -- which
is ~15x faster and lets a suite of hundreds of frames run on a small machine.
"""
from __future__ import annotations

import math
import os

import numpy as np

from .. import _core
from ..sim.composite import pad_target, render_composite
from ..sim.render import Ground, pad_truth, pose_from_attitude, render_frame
from .suites import Case, frame_estimator, full_suite, make_ground, quarter_suite, score_frame, suite_photos, summarise

# ----------------------------------------------------------------------------- the paper's numbers
PAPER_TABLE2 = [  # threshold, average IoU %, TP, FP, FN, F1 (YOLOv3, 38 test images)
    (0.25, 88.85, 38, 0, 0, 1.0), (0.5, 88.85, 38, 0, 0, 1.0), (0.75, 88.85, 38, 0, 0, 1.0),
    (0.85, 88.85, 38, 0, 0, 1.0), (0.9, 89.14, 37, 0, 1, 0.99), (0.95, 89.14, 37, 0, 1, 0.99),
    (0.99, 89.4, 33, 0, 5, 0.93)]
PAPER_TABLE3 = [("YOLOv3, GTX 1060 (Environment 1)", 0.0451, 22.17), ("YOLOv3-tiny, Raspberry Pi 3", 10.901, 0.0917)]
PAPER_CORNER_PX = (4.0, 2.0)  # mean, std of the corner error (paper 5.4)
# Table 4 rows: GT height, X, Y; computed height, X, Y; error % Z, X, Y; the paper's note.
PAPER_TABLE4 = [
    (10.85, 3.6, 2.3, 11.38, 1.72, 0.78, 4.88, 52.22, 66.09, "high yaw difference"),
    (16.1, 0.6, 0.85, 14.05, 4.19, 4.48, 12.73, 598.33, 427.06, "high yaw difference"),
    (6.65, 3.65, 0.05, 6.72, 3.78, 0.06, 1.05, 3.56, 20.00, "low yaw difference"),
    (10.85, 3.6, 2.3, 9.99, 4.7, 3.26, 7.93, 30.56, 41.74, "no correction"),
    (10.85, 3.6, 2.3, 10.28, 4.3, 2.16, 5.25, 19.44, 6.09, "pitch correction"),
]
PAPER_AVERAGE_CORRECTED = (4.0, 12.0, 13.0)  # % Z, X, Y after the pitch correction (paper 5.5)
TABLE4_POSES = [(6.65, 3.65, 0.05), (10.85, 3.6, 2.3), (16.1, 0.6, 0.85)]
TABLE4_YAWS_DEG = (0, 30, 90, 180)
# The slide deck's tripod case (slide 17: measured pose and its computed result) and the four other
# poses of slide 18 (angles alpha, beta, gamma in degrees, T in mm).
SLIDES_TRIPOD = [
    (10.0, -5.0, -90.0, -50.0, 100.0, 1100.0),
    (-4.0896, 13.2417, 0.7939, 20.0179, -44.7538, 1328.044),
    (-9.3765, 1.7582, 88.6290, 104.7199, 12.5841, 1262.6163),
    (25.9018, -2.3746, 1.1843, -81.1413, -24.0769, 981.6103),
    (10.2972, -22.4489, 4.8908, -28.9989, -65.1032, 1097.4525),
]
SLIDES_TRIPOD_ERR = ((1.5833, 0.3937, 0.3855), (5.5957, 3.7444, 79.8926))  # deg alpha beta gamma; mm x y z

# The core issue's accuracy bounds ("Accuracy this must reach").
BOUNDS_FULL = {"height_med": 0.005, "height_p95": 0.02, "lateral_med": 0.015, "rot_med_deg": 1.0}
BOUND_CORNER_PX = 0.3   # mean corner error for pads >= 20 px
BOUNDS_QUARTER = {"height_med": 0.025, "lateral_med": 0.02}


# ----------------------------------------------------------------------------- scoring one case
def render_case(case: Case, camera, ground):
    pad = _core.pad_preset(case.pad)
    R, C = pose_from_attitude(case.height, case.x, case.y, case.yaw, case.pitch, case.roll)
    img = render_composite(camera, R, C, pad_target(pad, seed=case.seed), ground=ground, supersample=3, seed=case.seed,
                           **case.render)
    return img, pad_truth(camera, pad, R, C), pad, R, C


def score(case: Case, img, truth, pad, R, C, camera, box_jitter=0.05, method="lines"):
    """``suites.run_case``'s scoring on a frame rendered elsewhere (see ``suites.score_frame``)."""
    return score_frame(case, img, truth, pad, R, C, camera, box_jitter, method=method)


class Grounds:
    """Ground per case. With photos (the default): the case's own ground kind when it has one (the full and
    quarter suites mix real photos at their true scale from ../shared/data, brick, gravel, tarmac with painted
    lines and procedural ground: ``suites.make_ground``), otherwise every other case a true-scale photo and the
    rest procedural. ``photos=False``: procedural ground only, so the numbers do not depend on that folder."""

    def __init__(self, photos=True):
        self.photos = suite_photos() if photos else []
        self.kinds = photos

    def __call__(self, seed, kind=None):
        if not self.kinds:
            return Ground("procedural", seed=seed)
        if kind is None:
            kind = "photo" if self.photos and seed % 2 else "procedural"
        return make_ground(kind, seed, self.photos)


def run_cases(cases, camera, grounds, progress=None, method="lines"):
    """Renders and scores each case with one method; a list of score dicts."""
    return run_cases_methods(cases, camera, grounds, (method,), progress)[method]


def run_cases_methods(cases, camera, grounds, methods, progress=None):
    """Renders each case once and scores that frame with every method in ``methods`` (same box, same
    attitude): {method: list of score dicts}."""
    out = {m: [] for m in methods}
    for c in cases:
        img, truth, pad, R, C = render_case(c, camera, grounds(c.seed, c.ground))
        for m in methods:
            out[m].append(score(c, img, truth, pad, R, C, camera, method=m)[0])
        if progress:
            progress.update(1, f"h {c.height:4.1f} m")
    return out


# ----------------------------------------------------------------------------- suites
def table4_cases(reps, seed=40):
    rng = np.random.default_rng(seed)
    cases = []
    for h, x, y in TABLE4_POSES:
        for yaw in TABLE4_YAWS_DEG:
            for att in (False, True):
                for _ in range(reps):
                    padm = _core.pad_preset("paper_quarter")
                    cam = _core.camera_preset("rpi_v2_640x480")
                    for _try in range(100):  # a tilt that keeps the whole pad in view
                        pitch, roll = np.deg2rad(rng.uniform(-8, 8, 2))
                        Rm, Cm = pose_from_attitude(h, x, y, math.radians(yaw), pitch, roll)
                        if pad_truth(cam, padm, Rm, Cm)["visible"]:
                            break
                    render = dict(blur_sigma=0.5, noise_sigma=2.0, jpeg_quality=90)
                    cases.append(Case(h, x, y, math.radians(yaw), pitch, roll, "paper_quarter",
                                      int(rng.integers(1 << 30)), render, 0.5 if att else None))
    return cases


def _euler_xyz(Rm):
    """alpha, beta, gamma (deg) of R = Rz(gamma) Ry(beta) Rx(alpha)."""
    beta = math.asin(-max(-1.0, min(1.0, Rm[2, 0])))
    alpha = math.atan2(Rm[2, 1], Rm[2, 2])
    gamma = math.atan2(Rm[1, 0], Rm[0, 0])
    return np.degrees([alpha, beta, gamma])


def _rot(alpha, beta, gamma):
    a, b, g = np.radians([alpha, beta, gamma])
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    Rz = np.array([[math.cos(g), -math.sin(g), 0], [math.sin(g), math.cos(g), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


FACING = np.diag([1.0, -1.0, -1.0])  # R_cam_pad of a camera looking straight at the pad, image top toward its top


def tripod_cases(camera, seed=60):
    """The slides' tripod poses. Interpretation (the slides do not define it): R_cam_pad =
    Rz(gamma) Ry(beta) Rx(alpha) * R_facing, T = the pad centre in the camera frame (t_cam_pad), mm.
    The quarter pad (0.355 x 0.28 m) stands in for the slides' small target."""
    pad = _core.pad_preset("paper_quarter")
    out = []
    for k, (a, b, g, tx, ty, tz) in enumerate(SLIDES_TRIPOD):
        Rcp = _rot(a, b, g) @ FACING
        t = np.array([tx, ty, tz]) / 1000.0
        Rpc = Rcp.T
        C = -Rpc @ t
        img = render_composite(camera, Rpc, C, pad_target(pad, seed=seed + k), ground=Ground("procedural", seed=seed + k),
                               supersample=3, seed=seed + k, blur_sigma=0.5, noise_sigma=2.0, jpeg_quality=90)
        truth = pad_truth(camera, pad, Rpc, C)
        out.append(((a, b, g), t, img, truth, pad, Rpc, C, seed + k))
    return out


def run_tripod(camera, method="lines"):
    """The slides' tripod poses (``tripod_cases``) with one method, no attitude; one row per pose."""
    return run_tripod_methods(camera, (method,))[method]


def run_tripod_methods(camera, methods):
    """``run_tripod`` for several methods on the same frames and boxes: {method: rows}."""
    cases = tripod_cases(camera)
    return {m: [_tripod_row(case, camera, m) for case in cases] for m in methods}


def _tripod_row(case, camera, method):
    (a, b, g), t, img, truth, pad, Rpc, C, s = case
    rng = np.random.default_rng(s)
    x, y, w, h = truth["bbox"]
    j = rng.uniform(-0.05, 0.05, 4)
    res = frame_estimator(method)(img, [x + j[0] * w, y + j[1] * h, w * (1 + j[2] - j[0]), h * (1 + j[3] - j[1])],
                                  camera, pad, None, _core.PoseOptions())
    row = {"true_deg": [a, b, g], "true_T_mm": (1000 * t).tolist(), "found": res.found, "reason": res.reason,
           "pad_px": truth["pad_px"], "range_mm": float(1000 * np.linalg.norm(t))}
    if res.found:
        row["corner_err_px"] = float(np.mean(np.linalg.norm(np.asarray(res.observation.corners)
                                                            - np.asarray(truth["corners_px"]), axis=1)))
        Rcp = np.asarray(res.pose.R_cam_pad)
        est = _euler_xyz(Rcp @ FACING.T)
        d = (est - np.array([a, b, g]) + 180) % 360 - 180
        row["est_deg"] = est.tolist()
        row["angle_err_deg"] = np.abs(d).tolist()
        row["rot_err_deg"] = _core.rotation_angle_deg(np.asarray(res.pose.R_pad_cam), Rpc)
        te = 1000 * np.asarray(res.pose.t_cam_pad)
        row["est_T_mm"] = te.tolist()
        row["T_err_mm"] = np.abs(te - 1000 * t).tolist()
        row["T_err_pct_of_range"] = float(100 * np.linalg.norm(te - 1000 * t) / row["range_mm"])
    return row


def hard_cases(n_per_kind, seed=70, camera=None):
    """Each kind on its own: motion blur, over/under exposure, a shadow over the pad, JPEG 60, pads of
    12-20 px (the full pad at 35-59 m)."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    rng = np.random.default_rng(seed)
    kinds = {}
    base = full_suite(n_per_kind * 5, seed=seed, camera=camera, effects=False)
    it = iter(base)
    for kind in ("motion_blur", "over_exposure", "under_exposure", "shadow", "jpeg60"):
        cs = []
        for _ in range(n_per_kind):
            c = next(it)
            r = dict(blur_sigma=0.5, noise_sigma=2.0)
            if kind == "motion_blur":
                r.update(motion_blur_px=float(rng.uniform(5, 12)), motion_angle_deg=float(rng.uniform(0, 180)))
            elif kind == "over_exposure":
                r.update(exposure=float(rng.uniform(1.5, 1.9)))
            elif kind == "under_exposure":
                r.update(exposure=float(rng.uniform(0.3, 0.45)))
            elif kind == "shadow":
                r.update(shadow=(float(rng.uniform(0.4, 0.6)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(0, 360))))
            else:
                r.update(jpeg_quality=60)
            c.render = r
            cs.append(c)
        kinds[kind] = cs
    tiny = []
    padm = _core.pad_preset("paper")
    while len(tiny) < n_per_kind:
        h = float(rng.uniform(35, 59))
        half = 0.5 * h * min(camera.cx / camera.fx, camera.cy / camera.fy)
        x, y = rng.uniform(-half, half, 2)
        yaw = float(rng.uniform(-math.pi, math.pi))
        pitch, roll = np.deg2rad(rng.uniform(-10, 10, 2))
        R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
        if not pad_truth(camera, padm, R, C)["visible"]:
            continue
        tiny.append(Case(h, x, y, yaw, pitch, roll, "paper", int(rng.integers(1 << 30)),
                         dict(blur_sigma=0.5, noise_sigma=2.0, jpeg_quality=90), 0.5))
    kinds["tiny_12_20px_attitude"] = tiny
    return kinds


def run_negatives(n, camera, seed=90, detector=None, method="lines", grounds=None, progress=None):
    """Frames with no pad: the corner stage is handed a random box (as a false detection would); a
    pose that comes back is a false positive. The detector, when present, is run on the same frames.
    ``progress``: a bar updated once per frame."""
    rng = np.random.default_rng(seed)
    pad = _core.pad_preset("paper")
    grounds = grounds or Grounds()
    estimate = frame_estimator(method)
    fp, det_fp, reasons = 0, 0, {}
    for k in range(n):
        h = float(rng.uniform(2, 30))
        R, C = pose_from_attitude(h, 0, 0, float(rng.uniform(-math.pi, math.pi)), *np.deg2rad(rng.uniform(-10, 10, 2)))
        img, _ = render_frame(camera, pad, R, C, ground=grounds(int(rng.integers(1 << 30))), supersample=1,
                              seed=k, draw_pad=False, blur_sigma=0.5, noise_sigma=2.0, jpeg_quality=90)
        w = float(rng.uniform(20, 160))
        hh = w * float(rng.uniform(0.6, 1.0))
        x = float(rng.uniform(0, camera.width - w - 1))
        y = float(rng.uniform(0, camera.height - hh - 1))
        res = estimate(img, [x, y, w, hh], camera, pad, None, _core.PoseOptions())
        if res.found:
            fp += 1
        else:
            reasons[res.reason] = reasons.get(res.reason, 0) + 1
        if detector is not None and detector.detect(img):
            det_fp += 1
        if progress:
            progress.update(1)
    return {"n": n, "false_poses": fp, "reasons": reasons, "detector_false": det_fp if detector is not None else None}


def load_detector():
    try:
        from ..detect import DEFAULT_MODEL, Detector

        if DEFAULT_MODEL.is_file():
            return Detector(threads=1), f"the bundled model {DEFAULT_MODEL.name}"
        return None, "no bundled detector model (python/padpose/models/ is empty)"
    except (ImportError, ValueError) as exc:
        return None, f"detector unavailable: {exc}"


def run_table2(n, camera, detector, seed=80, grounds=None, progress=None):
    """Detection on fresh renders of the full suite's poses plus as many pad-free frames: Table 2 and
    the detector's time (Table 3). ``progress``: a bar updated once per frame."""
    import time

    from ..train.evaluate import table2

    grounds = grounds or Grounds()
    preds, truths, ms = [], [], []
    for c in full_suite(n, seed=seed, camera=camera):
        img, truth, *_ = render_case(c, camera, grounds(c.seed, c.ground))
        t0 = time.perf_counter()
        dets = detector.detect(img)
        ms.append(1e3 * (time.perf_counter() - t0))
        preds.append(np.array([[d.x, d.y, d.w, d.h] for d in dets]).reshape(-1, 4))
        truths.append(np.array([truth["bbox"]]))
        if progress:
            progress.update(1)
    rows = table2(preds, truths)
    return rows, float(np.median(ms))


# ----------------------------------------------------------------------------- statistics
def yaw_bins(results):
    out = []
    for lo in (-180, -90, 0, 90):
        sel = [r for r in results if lo <= r["yaw_deg"] < lo + 90 or (lo == 90 and r["yaw_deg"] == 180)]
        s = summarise(sel)
        s["yaw"] = [lo, lo + 90]
        out.append(s)
    return out


def check_full(results):
    """The core issue's bounds for the full pad suite: list of (name, value, bound, ok)."""
    s = summarise(results)
    checks = []
    for k, b in BOUNDS_FULL.items():
        checks.append((k, s[k], b, bool(s[k] <= b)))
    for yb in yaw_bins(results):
        for k in ("height_med", "lateral_med", "rot_med_deg"):
            if yb["found"]:
                checks.append((f"{k} yaw {yb['yaw'][0]}..{yb['yaw'][1]}", yb[k], BOUNDS_FULL[k], bool(yb[k] <= BOUNDS_FULL[k])))
    big = [r["corner_err_px"] for r in results if r["found"] and r["pad_px"] >= 20]
    cm = float(np.mean(big)) if big else float("nan")
    checks.append(("corner_mean_px (pads >= 20 px)", cm, BOUND_CORNER_PX, bool(cm <= BOUND_CORNER_PX)))
    checks.append(("found_rate", s["found_rate"], 0.95, bool(s["found_rate"] >= 0.95)))
    return checks


def check_quarter(results):
    s = summarise(results)
    return [(k, s[k], b, bool(s[k] <= b)) for k, b in BOUNDS_QUARTER.items()]


# ----------------------------------------------------------------------------- formatting
def _pct(v):
    return "-" if v is None or not np.isfinite(v) else f"{100 * v:.2f} %"


def md_checks(checks, title):
    lines = [f"**{title}** (bounds from the core issue)", "", "| quantity | measured | bound | |", "|---|---:|---:|---|"]
    for name, v, b, ok in checks:
        unit = (lambda x: f"{x:.3f}") if ("px" in name or "deg" in name) else (lambda x: f"{100 * x:.2f} %")
        lines.append(f"| {name} | {unit(v)} | {unit(b)} | {'ok' if ok else 'FAIL'} |")
    return "\n".join(lines)


def md_summary_table(groups):
    lines = ["| set | frames | found | height med | height p95 | lateral med | rot med deg | corner mean px |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, res in groups:
        s = summarise(res)
        lines.append(f"| {name} | {s['n']} | {100 * s['found_rate']:.1f} % | {_pct(s['height_med'])} | "
                     f"{_pct(s['height_p95'])} | {_pct(s['lateral_med'])} | {s['rot_med_deg']:.3f} | {s['corner_mean_px']:.3f} |")
    return "\n".join(lines)


def md_table4(results):
    lines = ["| height m | GT X, Y m | yaw diff deg | attitude | found | Z % | X % | Y % | lateral % of h |",
             "|---:|---|---:|---|---:|---:|---:|---:|---:|"]
    k = 0
    for h, x, y in TABLE4_POSES:
        for yaw in TABLE4_YAWS_DEG:
            for att in (False, True):
                sel = [r for r in results if abs(r["height"] - h) < 1e-9 and abs(((r["yaw_deg"] - yaw + 180) % 360) - 180) < 1e-6
                       and r["attitude"] == att]
                ok = [r for r in sel if r["found"]]
                pct = np.array([r["paper_pct"] for r in ok]) if ok else np.full((1, 3), np.nan)
                med = np.nanmedian(pct, axis=0) if ok else [float("nan")] * 3
                lat = float(np.median([r["lateral_pad_err"] for r in ok])) if ok else float("nan")
                lines.append(f"| {h} | {x}, {y} | {yaw} | {'given' if att else 'none'} | {len(ok)}/{len(sel)} | "
                             f"{med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} | {100 * lat:.2f} |")
                k += 1
    lines.append("")
    lines.append("The paper's Table 4 (one image per row; error % = |GT - result| / GT):")
    lines.append("")
    lines.append("| height m | GT X, Y m | result h, X, Y m | Z % | X % | Y % | note |")
    lines.append("|---:|---|---|---:|---:|---:|---|")
    for r in PAPER_TABLE4:
        lines.append(f"| {r[0]} | {r[1]}, {r[2]} | {r[3]}, {r[4]}, {r[5]} | {r[6]} | {r[7]} | {r[8]} | {r[9]} |")
    lines.append(f"\nThe paper's average after its pitch correction: Z {PAPER_AVERAGE_CORRECTED[0]} %, "
                 f"X {PAPER_AVERAGE_CORRECTED[1]} %, Y {PAPER_AVERAGE_CORRECTED[2]} %.")
    return "\n".join(lines)


def md_tripod(rows):
    lines = ["| true alpha, beta, gamma deg | true T mm | found | angle err deg (a, b, g) | rotation err deg | T err mm (x, y, z) "
             "| T err % of range |",
             "|---|---|---|---|---:|---|---:|"]
    for r in rows:
        if r["found"]:
            lines.append(f"| {', '.join(f'{v:.2f}' for v in r['true_deg'])} | {', '.join(f'{v:.1f}' for v in r['true_T_mm'])} | yes | "
                         f"{', '.join(f'{v:.3f}' for v in r['angle_err_deg'])} | {r['rot_err_deg']:.3f} | "
                         f"{', '.join(f'{v:.2f}' for v in r['T_err_mm'])} | {r['T_err_pct_of_range']:.3f} |")
        else:
            lines.append(f"| {', '.join(f'{v:.2f}' for v in r['true_deg'])} | {', '.join(f'{v:.1f}' for v in r['true_T_mm'])} | "
                         f"no ({r['reason']}) | - | - | - | - |")
    a, t = SLIDES_TRIPOD_ERR
    lines.append(f"\nThe slides' result for the first pose: angle errors {a[0]}, {a[1]}, {a[2]} deg; "
                 f"T errors {t[0]}, {t[1]}, {t[2]} mm.")
    return "\n".join(lines)


def summarise_tripod(rows):
    """found, rotation error median/max (deg), the largest Euler-angle error (deg, what the slides give),
    the largest translation component error (mm) and the largest translation error in % of the range."""
    ok = [r for r in rows if r["found"]]
    def agg(fn, key):
        return float(fn([r[key] for r in ok])) if ok else float("nan")
    return {"n": len(rows), "found": len(ok), "found_rate": len(ok) / max(1, len(rows)),
            "rot_med_deg": agg(np.median, "rot_err_deg"), "rot_max_deg": agg(np.max, "rot_err_deg"),
            "angle_max_deg": agg(np.max, "angle_err_deg"), "T_err_max_mm": agg(np.max, "T_err_mm"),
            "T_err_max_pct_of_range": agg(np.max, "T_err_pct_of_range"),
            "corner_mean_px": agg(np.mean, "corner_err_px")}


def compare_methods(methods, n, camera, grounds, seed=None, progress=None):
    """The same frames scored by each method: the full pad (2-30 m, no attitude), the quarter pad with
    attitude (6.65-16.1 m), the hard conditions (``n // 5`` per kind, all kinds together) and the slides'
    tripod poses. Returns {set name: {method: score dicts}} and the tripod rows {method: rows}."""
    kh = max(1, n // 5)
    sets = {"full pad, 2-30 m, no attitude": full_suite(n, seed=seed or 21, camera=camera),
            "quarter pad, 6.65-16.1 m, attitude": quarter_suite(n, seed=(seed or 11) + 1, camera=camera),
            "hard (blur, exposure, shadow, JPEG 60, 12-20 px)": [c for cs in hard_cases(kh, seed=seed or 70,
                                                                                       camera=camera).values() for c in cs]}
    out = {name: run_cases_methods(cases, camera, grounds, methods, progress) for name, cases in sets.items()}
    tri = run_tripod_methods(camera, methods)
    if progress:
        progress.update(len(SLIDES_TRIPOD))
    return out, tri


SLIDES_FLIGHT = (0.05, 4.0)  # the slides' in-flight result: position error m, rotation error deg


def md_compare(results, tripod, methods):
    """The side-by-side Markdown tables of ``compare_methods`` with the slides' own results."""
    lines = ["| set | method | frames | found | corner mean px | height med | height p95 | lateral med | rotation med deg |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, by in results.items():
        for m in methods:
            s = summarise(by[m])
            lines.append(f"| {name} | {m} | {s['n']} | {100 * s['found_rate']:.1f} % | {s['corner_mean_px']:.3f} | "
                         f"{_pct(s['height_med'])} | {_pct(s['height_p95'])} | {_pct(s['lateral_med'])} | "
                         f"{s['rot_med_deg']:.3f} |")
    lines += ["", f"The slides in flight (Sharp et al., no per-frame truth): position error about "
              f"{100 * SLIDES_FLIGHT[0]:.0f} cm, rotation error about {SLIDES_FLIGHT[1]:.0f} deg."]
    a, t = SLIDES_TRIPOD_ERR
    lines += ["", f"The slides' tripod poses (quarter pad at ~1.1 m, no attitude, {len(SLIDES_TRIPOD)} poses):", "",
              "| method | found | corner mean px | rotation err med deg | rotation err max deg | largest angle err deg "
              "| largest T err mm (x, y or z) | T err max % of range |",
              "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for m in methods:
        s = summarise_tripod(tripod[m])
        lines.append(f"| {m} | {s['found']}/{s['n']} | {s['corner_mean_px']:.3f} | {s['rot_med_deg']:.3f} | "
                     f"{s['rot_max_deg']:.3f} | {s['angle_max_deg']:.3f} | {s['T_err_max_mm']:.2f} | "
                     f"{s['T_err_max_pct_of_range']:.3f} |")
    rng = float(np.linalg.norm(SLIDES_TRIPOD[0][3:]))
    terr = float(np.linalg.norm(t))
    lines.append(f"| the slides (first pose only) | 1/1 | - | - | - | {max(a):.1f} | {max(t):.1f} | {100 * terr / rng:.2f} |")
    return "\n".join(lines)


def md_table2(rows, det_ms):
    lines = ["| IoU threshold | avg IoU % | TP | FP | FN | F1 | paper avg IoU % | paper TP/FP/FN | paper F1 |",
             "|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r, p in zip(rows, PAPER_TABLE2):
        lines.append(f"| {r.threshold} | {100 * r.average_iou:.2f} | {r.tp} | {r.fp} | {r.fn} | {r.f1:.3f} | {p[1]} | "
                     f"{p[2]}/{p[3]}/{p[4]} | {p[5]} |")
    lines.append(f"\nDetector time (Table 3): {det_ms:.2f} ms median per 640x480 frame, one thread "
                 f"({1000 / det_ms:.1f} FPS); the paper: " + "; ".join(f"{n} {s} s ({f} FPS)" for n, s, f in PAPER_TABLE3))
    return "\n".join(lines)


def plots(results_by_name, out_dir, prefix):
    from . import plot

    paths = []
    allres = [r for _, res in results_by_name for r in res]
    ok = [r for r in allres if r["found"]]
    if ok:
        h = np.array([r["height"] for r in ok])
        series = [{"x": h, "y": 100 * np.array([r["height_err"] for r in ok]), "colour": (200, 0, 0),
                   "label": "HEIGHT ERR %", "style": "dots"},
                  {"x": h, "y": 100 * np.array([r["lateral_err"] for r in ok]), "colour": (0, 0, 200),
                   "label": "LATERAL ERR %", "style": "dots"}]
        ymax = float(np.percentile(np.concatenate([s["y"] for s in series]), 98)) * 1.2 + 1e-3
        img = plot.chart(series, width=720, height=360, title="ERROR AGAINST HEIGHT", xlabel="HEIGHT M",
                         ylim=(0.0, ymax))
        p = os.path.join(out_dir, f"{prefix}_error_vs_height.png")
        _core.imwrite(p, np.ascontiguousarray(img), 95)
        paths.append(p)
    if allres:
        px = np.array([r["pad_px"] for r in allres])
        edges = np.array([0, 12, 16, 20, 30, 50, 80, 120, 200, 400, 1000])
        xs, ys = [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = [r["found"] for r, v in zip(allres, px) if lo <= v < hi]
            if sel:
                xs.append((lo + hi) / 2 if hi < 1000 else lo)
                ys.append(100 * float(np.mean(sel)))
        img = plot.chart([{"x": np.array(xs), "y": np.array(ys), "colour": (0, 120, 0), "label": "FOUND %"}],
                         width=720, height=360, title="DETECTION RATE AGAINST PAD SIZE", xlabel="PAD WIDTH PX",
                         ylim=(0.0, 105.0))
        p = os.path.join(out_dir, f"{prefix}_found_vs_pad_px.png")
        _core.imwrite(p, np.ascontiguousarray(img), 95)
        paths.append(p)
    return paths


__all__ = ["render_case", "score", "run_cases", "run_cases_methods", "table4_cases", "run_tripod",
           "run_tripod_methods", "summarise_tripod", "compare_methods", "md_compare", "hard_cases", "run_negatives",
           "check_full", "check_quarter", "Grounds", "full_suite", "quarter_suite"]
