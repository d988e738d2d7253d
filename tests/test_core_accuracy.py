"""Accuracy of corners and pose on renders with known truth, against issue 14's targets.

The renders (``padpose.eval.suites``) form the camera's image in the order physics applies it
(``padpose.sim.sensor``): optics blur 0.3-1.2 px and motion blur up to 4 px on linear light, the Pi
camera's colour filter array and demosaic, shot and read noise, the sRGB curve, 4:2:0 and JPEG 70-95, a
cast shadow on 30 % of the frames; grounds mixed: real photos at their true scale (../shared/data; brick in
their place when absent), brick, gravel, tarmac with painted lines, procedural. Seeds the tuning never saw
(101, 102; the tuning used 5 and 6). Each box is the truth box with every edge moved by up to 5 %.

A target the core does not meet yet is asserted as it stands in the issue and marked xfail (strict: the
day it passes, the mark must go), with the figure measured on these frames in its reason; beside it a
regression bound at about what the core reaches now, so a step back fails.
The suites take minutes to render: marked slow (`make test-slow`, which CI runs after `make test`).
"""

import numpy as np
import pytest

from padpose.eval.suites import full_suite, quarter_suite, run_case, summarise

pytestmark = pytest.mark.slow

SS = 3  # supersamples per pixel side


@pytest.fixture(scope="module")
def full_results():
    return [run_case(c, supersample=SS) for c in full_suite(40, seed=101)]


@pytest.fixture(scope="module")
def quarter_results():
    return [run_case(c, supersample=SS) for c in quarter_suite(24, seed=102)]


@pytest.fixture(scope="module")
def full(full_results):
    return summarise(full_results)


@pytest.fixture(scope="module")
def quarter(quarter_results):
    return summarise(quarter_results)


# ----------------------------------------------------------------------------- the targets
@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 97.5 % (39 of 40): a 36 px pad on a photo ground, edges not found")
def test_full_pad_found_99_percent(full_results, full):
    assert full["found_rate"] >= 0.99, [r["reason"] for r in full_results if not r["found"]]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured mean 0.48 px, p95 1.30 px, max 3.5 px (procedural "
                          "ground 0.20 px; brick, gravel, tarmac, photos 0.5-0.6 px)")
def test_full_pad_corner_error_targets(full):
    assert full["corner_mean_px"] <= 0.25
    assert full["corner_p95_px"] <= 0.6
    assert full["corner_max_px"] <= 2.0


def test_full_pad_height_median_target(full):
    assert full["height_med"] <= 0.005  # measured 0.38 %


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured p95 2.25 %")
def test_full_pad_height_p95_target(full):
    assert full["height_p95"] <= 0.02


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured median 2.44 deg (no attitude; 30-60 px pads on busy ground)")
def test_full_pad_rotation_target(full):
    assert full["rot_med_deg"] <= 1.0


def test_full_pad_lateral_target(full):
    assert full["lateral_med"] <= 0.015  # the pad's x, y in the camera frame / height (LANDING_TARGET)


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured +0.12 px bright against -0.05 px dark: 0.17 px")
def test_bright_and_dark_corners_are_not_moved_apart(full):
    # Each corner's signed shift along its diagonal (outward +), bright-on-dark against dark-on-bright.
    assert abs(full["systematic_px"]) <= 0.05


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 50 % (12 of 24): 9-31 px pads under blur, motion up to 4 px "
                          "and JPEG 70; refused as edges not found or a pose that does not fit")
def test_quarter_pad_found_97_percent(quarter):
    assert quarter["found_rate"] >= 0.97


def test_quarter_pad_with_attitude_height_and_lateral(quarter):
    assert quarter["found"] >= 12
    assert quarter["height_med"] <= 0.015
    assert quarter["lateral_med"] <= 0.02


# ----------------------------------------------------------------------------- regression bounds (today's level)
def test_full_pad_regression_bounds(full):
    """About what the core reaches on these frames now (found 97.5 %, corners 0.48 px, bright +0.12 / dark
    -0.05 px, height 0.38 % / 2.25 %, rotation 2.44 deg); the corner stage before it worked in linear light
    gave 82 %, 0.87 px, +0.57 / -0.47 px, 1.18 % / 8.4 %, 6.3 deg on the same frames."""
    assert full["found_rate"] >= 0.95
    assert full["corner_mean_px"] <= 0.6
    assert abs(full["systematic_px"]) <= 0.3
    assert full["height_p95"] <= 0.04
    assert full["rot_med_deg"] <= 3.5


def test_quarter_pad_regression_bounds(quarter):
    """Found 50 %, corners 0.62 px (the corner stage before linear light: 58 %, 0.87 px)."""
    assert quarter["found_rate"] >= 0.45
    assert quarter["corner_mean_px"] <= 0.8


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
