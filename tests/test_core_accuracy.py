"""Accuracy of corners and pose on renders with known truth, against issue 14's targets.

The renders (``padpose.eval.suites``) form the camera's image in the order physics applies it
(``padpose.sim.sensor``): optics blur 0.3-1.2 px and motion blur up to 4 px on linear light, the Pi
camera's colour filter array and demosaic, shot and read noise, the sRGB curve, 4:2:0 and JPEG 70-95, a
cast shadow on 30 % of the frames; grounds mixed: real photos at their true scale (../shared/data; brick in
their place when absent), brick, gravel, tarmac with painted lines, procedural. Seeds the tuning never saw
(101, 102; the tuning used 5 and 6). Every frame is scored twice: given the truth box, and given the truth
box with every edge moved by up to 5 % (what a detector gives).

A target the core does not meet yet is asserted as it stands in the issue and marked xfail (strict: the
day it passes, the mark must go), with the figure measured on these frames in its reason; beside it a bound
at what the core reaches now (a step back fails), named ``..._as_reached``. The figures in the comments are
those of ``python -m padpose.eval.suites --json --box-jitter 0`` and ``--box-jitter 0.05``.
The suites take minutes to render: marked slow (`make test-slow`, which CI runs after `make test`).
"""

import numpy as np
import pytest

from padpose.eval.suites import full_suite, quarter_suite, run_case_boxes, summarise

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _ground_photos():
    from padpose.eval.suites import suite_photos

    if not suite_photos():
        pytest.skip("the suites' ground photos are in ../shared/data (absent here; set PADPOSE_DATA): the bounds "
                    "below were measured on them")

SS = 3  # supersamples per pixel side
BOXES = {"truth": 0.0, "jitter": 0.05}  # box_jitter of each scoring


def _by_box(cases):
    """Each case rendered once and scored with each of BOXES' boxes: {box name: [result per case]}."""
    res = [run_case_boxes(c, tuple(BOXES.values()), supersample=SS) for c in cases]
    return {name: [r[k] for r in res] for k, name in enumerate(BOXES)}


@pytest.fixture(scope="module")
def full_by_box():
    return _by_box(full_suite(40, seed=101))


@pytest.fixture(scope="module")
def quarter_by_box():
    return _by_box(quarter_suite(24, seed=102))


@pytest.fixture(scope="module")
def full_results(full_by_box):
    return full_by_box["jitter"]


@pytest.fixture(scope="module")
def full(full_by_box):
    return summarise(full_by_box["jitter"])


@pytest.fixture(scope="module")
def full_truth(full_by_box):
    return summarise(full_by_box["truth"])


@pytest.fixture(scope="module")
def quarter(quarter_by_box):
    return summarise(quarter_by_box["jitter"])


@pytest.fixture(scope="module")
def quarter_truth(quarter_by_box):
    return summarise(quarter_by_box["truth"])


# ----------------------------------------------------------------------------- the targets
@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 97.5 % (39 of 40): the 37 px pad at 28 m on a "
                          "photo of white dots under blur 1.1 px, where an outline turned by 30 deg was taken until "
                          "the inner lines had to be where the outline puts them; it is refused now, as with the "
                          "jittered box")
def test_full_pad_found_99_percent_given_the_truth_box(full_truth):
    assert full_truth["found_rate"] >= 0.99


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 97.5 % (39 of 40): a 37 px pad at 28 m on a "
                          "photo of white dots under blur 1.1 px, whose pose is 1.44 px RMS off its points")
def test_full_pad_found_99_percent(full_results, full):
    assert full["found_rate"] >= 0.99, [r["reason"] for r in full_results if not r["found"]]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured mean 0.44 / 0.44 px, p95 1.08 / 1.13 px, max 3.5 / "
                          "2.4 px (5 % jitter / truth box; procedural ground 0.22 px, brick, gravel, tarmac, photos "
                          "0.43-0.65 px)")
@pytest.mark.parametrize("box", BOXES)
def test_full_pad_corner_error_targets(full_by_box, box):
    s = summarise(full_by_box[box])
    assert s["corner_mean_px"] <= 0.25
    assert s["corner_p95_px"] <= 0.6
    assert s["corner_max_px"] <= 2.0


@pytest.mark.parametrize("box", BOXES)
def test_full_pad_height_median_target(full_by_box, box):
    assert summarise(full_by_box[box])["height_med"] <= 0.005  # measured 0.39 % (truth box), 0.45 % (jitter)


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured p95 2.32 % (truth box), 2.46 % (jitter)")
@pytest.mark.parametrize("box", BOXES)
def test_full_pad_height_p95_target(full_by_box, box):
    assert summarise(full_by_box[box])["height_p95"] <= 0.02


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured median 2.16 deg (truth box), 2.16 deg (jitter): "
                          "no attitude, 30-60 px pads on busy ground")
@pytest.mark.parametrize("box", BOXES)
def test_full_pad_rotation_target(full_by_box, box):
    assert summarise(full_by_box[box])["rot_med_deg"] <= 1.0


@pytest.mark.parametrize("box", BOXES)
def test_full_pad_lateral_target(full_by_box, box):
    # the pad's x, y in the camera frame / height (LANDING_TARGET): measured 0.05 % both ways
    assert summarise(full_by_box[box])["lateral_med"] <= 0.015


@pytest.mark.parametrize("box", ["truth", pytest.param("jitter", marks=pytest.mark.xfail(
    strict=True, raises=AssertionError, reason="measured bright +0.106 / dark -0.031 px: +0.137 px (jitter)"))])
def test_bright_and_dark_corners_are_not_moved_apart(full_by_box, box):
    # Each corner's signed shift along its diagonal (outward +), bright-on-dark against dark-on-bright. Measured
    # given the truth box: bright +0.057 / dark +0.013 px, +0.045 px.
    assert abs(summarise(full_by_box[box])["systematic_px"]) <= 0.05


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 83 % (20 of 24, truth box), 75 % (18 of 24, "
                          "jitter): 12-22 px pads under blur and motion up to 4 px, on photos, brick and tarmac; refused "
                          "as quadrants not uniform colours (3), a pose that does not fit the points (3) or the "
                          "outline (1), pad edges not found (2), an outline not convex (1)")
@pytest.mark.parametrize("box", BOXES)
def test_quarter_pad_found_97_percent(quarter_by_box, box):
    assert summarise(quarter_by_box[box])["found_rate"] >= 0.97


@pytest.mark.parametrize("box", BOXES)
def test_quarter_pad_with_attitude_height_and_lateral_targets(quarter_by_box, box):
    # measured height median 1.41 % / 0.98 %, lateral 0.22 % / 0.19 % (truth box / jitter)
    s = summarise(quarter_by_box[box])
    assert s["height_med"] <= 0.015
    assert s["lateral_med"] <= 0.02


# ----------------------------------------------------------------------------- as reached (a step back fails)
def test_full_pad_as_reached_with_box_jitter(full):
    """Measured: found 39 of 40, corners mean 0.439 / p95 1.08 / max 3.48 px, bright +0.106 / dark -0.031 px,
    height median 0.45 % / p95 2.46 %, rotation median 2.16 deg, lateral 0.05 %."""
    assert full["found"] >= 39
    assert full["corner_mean_px"] <= 0.47
    assert full["corner_p95_px"] <= 1.2
    assert full["corner_max_px"] <= 3.8
    assert abs(full["systematic_px"]) <= 0.16
    assert full["height_med"] <= 0.005
    assert full["height_p95"] <= 0.025
    assert full["rot_med_deg"] <= 2.4
    assert full["lateral_med"] <= 0.001


def test_full_pad_as_reached_given_the_truth_box(full_by_box, full_truth):
    """Measured: found 39 of 40 (the 37 px pad on a dotted photo ground refused: its outline, turned by 30 deg,
    does not put the inner lines where they are), corners mean 0.435 / p95 1.13 / max 2.43 px (3 frames with a
    corner over 2 px), bright +0.057 / dark +0.013 px, height median 0.39 % / p95 2.32 %, rotation median 2.16 deg,
    lateral 0.05 %."""
    s = full_truth
    assert s["found"] >= 39
    assert s["corner_mean_px"] <= 0.47
    assert s["corner_p95_px"] <= 1.25
    assert s["corner_max_px"] <= 2.7
    assert sum(max(r["corner_errs_px"]) > 2.0 for r in full_by_box["truth"] if r["found"]) <= 4
    assert abs(s["systematic_px"]) <= 0.07
    assert s["height_med"] <= 0.0045
    assert s["height_p95"] <= 0.026
    assert s["rot_med_deg"] <= 2.4
    assert s["lateral_med"] <= 0.001


def test_quarter_pad_as_reached(quarter, quarter_truth):
    """Measured (jitter / truth box): found 18 / 20 of 24, corners mean 0.79 / 0.69 px, height median
    0.98 / 1.41 %, lateral 0.19 / 0.22 %."""
    assert quarter["found"] >= 18 and quarter_truth["found"] >= 20
    assert quarter["corner_mean_px"] <= 0.84 and quarter_truth["corner_mean_px"] <= 0.74
    assert quarter["height_med"] <= 0.011 and quarter_truth["height_med"] <= 0.015
    assert quarter["lateral_med"] <= 0.0025 and quarter_truth["lateral_med"] <= 0.003


@pytest.mark.parametrize("suite", ["full", "quarter"])
def test_no_wrong_finds(suite, full_by_box, quarter_by_box):
    """A found pad is one the system believes: none of either suite's found frames, with either box, has its corners
    more than 2 px off on average or its height more than 10 % off (worse than a miss: the autopilot would get a
    target that is not there). Measured: the worst corner mean 1.47 px (full) and 1.82 px (quarter), the worst height
    error 4.6 % (full) and 7.0 % (quarter)."""
    by_box = full_by_box if suite == "full" else quarter_by_box
    found = [r for b in BOXES for r in by_box[b] if r["found"]]
    assert found
    worst_corners = max(r["corner_err_px"] for r in found)
    worst_height = max(r["height_err"] for r in found)
    print(f"{suite}: worst corner mean {worst_corners:.2f} px, worst height error {100 * worst_height:.1f} %")
    assert worst_corners <= 2.0
    assert worst_height <= 0.10


def test_full_pad_error_does_not_depend_on_yaw(full_results):
    # The paper's Table 4 rows 1-2 (52-598 %) come from ordering corners by the image under yaw: a corner
    # labelled wrong moves the pad's centre by a quadrant. Per 90 deg of yaw the centre stays right.
    ok = [r for r in full_results if r["found"]]
    for lo in (-180, -90, 0, 90):
        part = [r for r in ok if lo <= r["yaw_deg"] < lo + 90]
        assert len(part) >= 5
        assert np.median([r["height_err"] for r in part]) <= 0.01
        assert np.median([r["lateral_err"] for r in part]) <= 0.015


def test_reported_height_sigma_is_honest(full_results):
    # |error| / sigma should look like a unit normal: median about 0.67, and rarely above 3.
    z = [abs(r["err_z"]) / r["sigma_z"] for r in full_results if r["found"] and r["sigma_z"] > 0]
    assert 0.2 <= float(np.median(z)) <= 2.0
    assert np.mean(np.asarray(z) > 4.0) <= 0.1


def _pose_z(by_box):
    from padpose.eval.suites import pose_calibration

    s = pose_calibration([r for b in BOXES for r in by_box[b]])
    print("pose z RMS", {k: round(v, 2) for k, v in s["pose_z_rms"].items()},
          "p90", {k: round(v, 2) for k, v in s["pose_z_p90"].items()})
    return s


@pytest.mark.parametrize("suite", ["full", "quarter"])
def test_pose_covariance_is_calibrated(suite, full_by_box, quarter_by_box):
    """PoseEstimate.t_cov against the pad centre's error in the camera frame (what LANDING_TARGET and
    TARGET_RELATIVE carry), per axis, over both boxes: z = error / sigma (suites.pose_z) has an RMS within 0.5-1.5
    and a p90 within 0.8-2.0 (a Gaussian's: 1.64). With the attitude given (the quarter pad) the rotation's axes
    too (R_cov; p90 up to 2.5). The covariance is the fit-spread-weighted estimate's under the corner stage's joint
    point covariance (point_cov_px: a sandwich, plus the planar pose's other minima); nothing in it was chosen on
    these seeds (line_error_shared and edge_bias_len_px on 301 / 302 and 401 / 402; these printed beside). Measured here (x, y, z): full
    RMS 0.67 / 0.71 / 0.68, p90 1.13 / 1.17 / 1.11; quarter RMS 1.05 / 0.98 / 0.99, p90 1.51 / 1.67 / 1.70, rotation
    RMS 0.89 / 1.04 / 1.44. The weights' own inverse Hessian gave (per box) full 1.22-1.49, p90 1.96-2.57, quarter
    1.34-2.43. Held-out 611 / 612 (README, Accuracy): full 0.68-0.97, quarter 1.18-1.28."""
    s = _pose_z(full_by_box if suite == "full" else quarter_by_box)
    axes = ("x", "y", "z") + (("rx", "ry", "rz") if suite == "quarter" else ())
    for a in axes:
        assert 0.5 <= s["pose_z_rms"][a] <= 1.5, a
        assert 0.8 <= s["pose_z_p90"][a] <= (2.5 if a.startswith("r") else 2.0), a


def test_full_pad_rotation_covariance_as_reached(full_by_box):
    """R_cov without the attitude: a far pad's tilt is not linear in its points (its sigma a few degrees, two
    tilts fit nearly alike), which the covariance counts only through the other minima the candidates reach.
    Measured here RMS 2.18 / 1.19 / 1.35 (rx, ry, rz; one frame of the jittered box makes most of rx), held-out 611
    up to 2.70 (ry); the weights' inverse Hessian gave 1.7-7.4 here."""
    s = _pose_z(full_by_box)
    for a in ("rx", "ry", "rz"):
        assert 0.5 <= s["pose_z_rms"][a] <= 2.5, a


def test_point_sigmas_are_calibrated(full_by_box, quarter_by_box):
    """PadObservation.point_sigma_px against the points' errors: z = |error| / (sqrt 2 sigma) (per image axis) over
    every point of every posed frame of both suites and both boxes. The error model's constants
    (CornerOptions.edge_noise_gain ... edge_bias_per_rms) were chosen on seeds 7 and 8, edge_bias_len_px on 401 / 402.
    An honest sigma gives an RMS of 1 (a Gaussian's median 0.83, p90 1.52). Measured on these seeds, all together:
    RMS 0.95, median 0.54, p90 1.39 (the errors' tail is heavier than a Gaussian's)."""
    from padpose.eval.suites import sigma_calibration

    s = sigma_calibration([r for b in BOXES for r in full_by_box[b] + quarter_by_box[b]])
    print("point sigma calibration, both suites and boxes:", s)
    assert 0.7 <= s["z_rms"] <= 1.3
    assert 1.0 <= s["z_p90"] <= 2.0
