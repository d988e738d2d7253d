"""Accuracy of corners and pose on renders with known truth (issue: the core's bounds).

The renders use seeds the tuning never saw (101/102; tuning used 5/6) on procedural ground, through
the paper's distorted camera, with blur, noise, JPEG, exposure, white balance and vignetting.
(On real-photo grounds the same suites do not yet meet every bound; see the README.)
Each box is the truth box with every edge moved by up to 5 % of the size, as a detector would.
The suites take about 1.5 minutes to render: marked slow (`make test-slow`, which CI runs after `make test`).
"""

import numpy as np
import pytest

from padpose.eval.suites import full_suite, quarter_suite, run_case, summarise

pytestmark = pytest.mark.slow

SS = 4  # supersamples per pixel side: the render's own edge quantisation stays under 1/8 px


@pytest.fixture(scope="module")
def full_results():
    return [run_case(c, ground="procedural", supersample=SS) for c in full_suite(40, seed=101)]


@pytest.fixture(scope="module")
def quarter_results():
    return [run_case(c, ground="procedural", supersample=SS) for c in quarter_suite(24, seed=102)]


def test_full_pad_found(full_results):
    s = summarise(full_results)
    assert s["found_rate"] >= 0.95, [r["reason"] for r in full_results if not r["found"]]


def test_corner_error_at_most_0_3_px(full_results, quarter_results):
    errs = [r["corner_err_px"] for r in full_results + quarter_results if r["found"] and r["pad_px"] >= 20]
    assert len(errs) >= 30
    assert float(np.mean(errs)) <= 0.3  # the paper: 4 px mean, 2 px std


def test_full_pad_pose_without_attitude(full_results):
    s = summarise(full_results)
    assert s["height_med"] <= 0.005
    assert s["height_p95"] <= 0.02
    assert s["lateral_med"] <= 0.015
    assert s["rot_med_deg"] <= 1.0


def test_full_pad_error_does_not_depend_on_yaw(full_results):
    # The paper's Table 4 rows 1-2 (52-598 %) come from ordering corners by the image under yaw.
    ok = [r for r in full_results if r["found"]]
    for lo in (-180, -90, 0, 90):
        part = [r for r in ok if lo <= r["yaw_deg"] < lo + 90]
        assert len(part) >= 5
        assert np.median([r["height_err"] for r in part]) <= 0.01
        assert np.median([r["lateral_err"] for r in part]) <= 0.015
        assert np.median([r["rot_err_deg"] for r in part]) <= 2.0


def test_quarter_pad_with_attitude(quarter_results):
    s = summarise(quarter_results)
    assert s["found_rate"] >= 0.9
    assert s["height_med"] <= 0.025  # the paper: 4 % after its pitch correction
    assert s["lateral_med"] <= 0.02  # camera-frame x, y of the pad, fraction of the height
    assert s["lateral_pad_med"] <= 0.02  # camera position x, y in the pad frame (paper: 12.5 %)


def test_reported_height_sigma_is_honest(full_results):
    # |error| / sigma should look like a unit normal: median about 0.67, and rarely above 3.
    z = [abs(r["err_z"]) / r["sigma_z"] for r in full_results if r["found"] and r["sigma_z"] > 0]
    assert 0.2 <= float(np.median(z)) <= 2.0
    assert np.mean(np.asarray(z) > 4.0) <= 0.1
