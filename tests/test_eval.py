"""`padpose eval` on small suites, asserting the core issue's accuracy bounds ("Accuracy this must reach")
on renders the tuning never saw: new seeds (301, 302) and new procedural grounds, each frame through a
randomised camera in the order physics applies it (``padpose.sim.sensor.sample_model``: blur 0.3-1.2 px,
motion up to 4 px, the colour filter array, noise, sRGB, 4:2:0, JPEG 70-95) and a cast shadow on some. A
bound not met on these renders is an xfail (strict) with the figure measured here. The same full-pad frames
are also scored with `--method sharp` (Sharp, Shakernia & Sastry), and the slides' tripod case runs through
`padpose eval --suite tripod --method sharp`. The full suites run as benchmarks (`padpose eval --suite full`,
`padpose eval --compare lines,sharp`, `make eval`)."""
import json

import pytest

from padpose import _core
from padpose.cli import main
from padpose.eval import report as R


@pytest.fixture(scope="module")
def camera():
    return _core.camera_preset("rpi_v2_640x480")


def _by_method(cases, camera):
    # Procedural grounds only, so the numbers do not depend on whether ../shared/data is present. Each
    # frame is rendered once and scored by both methods (same box).
    return R.run_cases_methods(cases, camera, R.Grounds(photos=False), ("lines", "sharp"))


@pytest.fixture(scope="module")
def full_by_method(camera):
    return _by_method(R.full_suite(24, seed=301, camera=camera), camera)


@pytest.fixture(scope="module")
def full_results(full_by_method):
    return full_by_method["lines"]


@pytest.fixture(scope="module")
def quarter_by_method(camera):
    return _by_method(R.quarter_suite(16, seed=302, camera=camera), camera)


@pytest.fixture(scope="module")
def quarter_results(quarter_by_method):
    return quarter_by_method["lines"]


def _checks(checks, select):
    return [c for c in checks if select(c[0])]


def _per_yaw_height_or_rotation(name):
    return name.startswith("rot_med") or (name.startswith("height_med yaw"))


def test_full_pad_no_attitude_height_lateral_corners(full_results):
    """Full pad 2-30 m, any yaw, roll/pitch within 15 deg, no attitude: height median <= 0.5 %, lateral
    median <= 1.5 % of the height (also per yaw quadrant); corners <= 0.3 px for pads >= 20 px (measured
    0.25 px), found >= 95 % (24 of 24). The height p95 is below."""
    checks = _checks(R.check_full(full_results), lambda name: not _per_yaw_height_or_rotation(name))
    assert len(checks) == 3 + 4 + 2
    failed = [c for c in checks if not c[3] and c[0] != "height_p95"]
    assert not failed, failed


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured height p95 2.78 % (bound 2 %)")
def test_full_pad_no_attitude_height_p95(full_results):
    [c] = [c for c in R.check_full(full_results) if c[0] == "height_p95"]
    assert c[3], c


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="measured rotation median 1.29 deg (per quadrant 1.66 / 2.91 / 0.70 / 0.54), height median "
                          "per quadrant 1.11 / 1.07 / 0.34 / 0.43 % (bounds 1 deg, 0.5 %)")
def test_full_pad_no_attitude_rotation_and_height_for_every_yaw(full_results):
    """Rotation median <= 1 deg overall and in every yaw quadrant, height median <= 0.5 % in every quadrant.
    At this range the bound is near what the points allow (`tools/rotation_floor.py`): six frames a quadrant."""
    checks = _checks(R.check_full(full_results), _per_yaw_height_or_rotation)
    assert len(checks) == 1 + 4 + 4
    failed = [c for c in checks if not c[3]]
    assert not failed, failed


def test_quarter_pad_with_attitude(quarter_results):
    """Quarter pad at 6.65-16.1 m (11-27 px) with attitude (0.5 deg noise): height median <= 2.5 %,
    lateral median <= 2 % of the height (the paper: 4 % and 12.5 %); measured 0.67 %, 0.11 %."""
    failed = [c for c in R.check_quarter(quarter_results) if not c[3]]
    assert not failed, failed


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured 88 % (14 of 16; 13 before the corner stage "
                          "took the attitude, 15 with its tilt-outline fallback, off by default): a 15 px pad whose "
                          "edges are not found, a 17 px one whose quadrants are not uniform colours")
def test_quarter_pad_found_90_percent(quarter_results):
    """(Seed 302's poses are also the quarter pad's tuning suite's, on other grounds.)"""
    assert R.summarise(quarter_results)["found_rate"] >= 0.9


def _eval_json(args, out, report):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["eval", *args, "--out", str(out), "--json"])
    return rc, json.loads(buf.getvalue()), (out / report).read_text()


@pytest.fixture(scope="module")
def negatives(tmp_path_factory):
    # Procedural grounds (--no-photos), so the outcome does not depend on ../shared/data.
    return _eval_json(["--suite", "negatives", "--n", "8", "--seed", "303", "--no-photos"],
                      tmp_path_factory.mktemp("neg"), "report_negatives.md")


def test_eval_cli_negatives_report(negatives):
    rc, res, report = negatives
    assert rc == 0
    neg = res["negatives"]
    assert neg["n"] == 8
    assert neg["false_poses"] + sum(neg["reasons"].values()) == 8
    assert f"{neg['false_poses']} false poses" in report


def test_no_pose_without_a_pad(negatives):
    """8 pad-free procedural frames, a random box each: no pose. (The corner stage's straightness and
    colour-uniformity checks and the pose's reprojection bound; `padpose eval --suite negatives --n 100
    --seed 303`, photo and procedural grounds: 1 false pose in 100.)"""
    assert negatives[1]["negatives"]["false_poses"] == 0


def test_no_pose_without_a_pad_on_photo_grounds(camera):
    """The same on real-photo grounds (3 of these 8 frames gave a pose before the checks above)."""
    grounds = R.Grounds()
    if not grounds.photos:
        pytest.skip("real ground photos not present under ../shared/data (see ../shared/data/README.md)")
    assert R.run_negatives(8, camera, seed=303, grounds=grounds)["false_poses"] == 0


def test_no_pose_without_a_pad_sharp(camera):
    """The sharp method on the same 8 pad-free frames, real photos when present: no pose."""
    assert R.run_negatives(8, camera, seed=303, method="sharp")["false_poses"] == 0


def test_eval_cli_rejects_bad_n(capsys):
    assert main(["eval", "--suite", "full", "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err


def test_sharp_method_on_the_full_suite(full_by_method):
    """`--method sharp` on the same 24 full-pad frames (2-30 m, no attitude). Measured: found 22/24, corner
    mean 0.36 px, height median 0.41 % (p95 2.9 %), lateral median 0.05 %, rotation median 0.98 deg."""
    s = R.summarise(full_by_method["sharp"])
    assert s["n"] == 24
    assert s["height_p95"] <= 0.04
    assert s["lateral_med"] <= 0.002
    assert s["rot_med_deg"] <= 2.0


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="measured 22 of 24 (91.7 %), corner mean 0.36 px, height median 0.41 %")
def test_sharp_method_finds_the_full_pad(full_by_method):
    s = R.summarise(full_by_method["sharp"])
    assert s["found_rate"] >= 0.95
    assert s["corner_mean_px"] <= 0.3
    assert s["height_med"] <= 0.004


def test_sharp_method_on_the_quarter_pad_with_attitude(quarter_by_method):
    """`--method sharp` on the quarter-pad frames (6.65-16.1 m, attitude given), where it finds the pad: height
    median 0.57 %, lateral median 0.21 % (bounds: the core issue's 2.5 % and 2 %)."""
    failed = [c for c in R.check_quarter(quarter_by_method["sharp"]) if not c[3]]
    assert not failed, failed


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="measured 6 of 16 (37.5 %), corner mean 1.19 px: its global threshold on 11-27 px pads under "
                          "blur and motion")
def test_sharp_method_finds_the_quarter_pad(quarter_by_method):
    s = R.summarise(quarter_by_method["sharp"])
    assert s["found_rate"] >= 0.9
    assert s["corner_mean_px"] <= 1.0


@pytest.fixture(scope="module")
def tripod_sharp(tmp_path_factory):
    return _eval_json(["--suite", "tripod", "--method", "sharp"], tmp_path_factory.mktemp("tripod"),
                      "report_tripod_sharp.md")


def test_eval_cli_tripod_case_sharp_beats_the_slides(tripod_sharp):
    """The slides' tripod poses through `padpose eval --suite tripod --method sharp`: the issue requires
    rotation error < 1 deg and translation error < 1 % of the range (the slides: 1.6 deg, 79.9 mm at 1.1 m)."""
    rc, res, report = tripod_sharp
    assert rc == 0
    assert res["method"] == "sharp"
    rows = res["tripod"]
    assert len(rows) == len(R.SLIDES_TRIPOD) == 5
    for r in rows:
        assert r["found"], r["reason"]
        assert r["rot_err_deg"] < 1.0, r
        assert r["T_err_pct_of_range"] < 1.0, r
        assert max(r["angle_err_deg"]) < 1.0, r
    assert res["summary"]["found"] == 5
    assert "--method sharp" in report and report.count("| yes |") == 5


def test_eval_cli_rejects_bad_method_lists(capsys):
    assert main(["eval", "--compare", "lines"]) == 2
    assert "--compare" in capsys.readouterr().err
    assert main(["eval", "--compare", "lines,hough"]) == 2
    assert main(["eval", "--compare", "lines,sharp", "--suite", "full"]) == 2
    capsys.readouterr()
    assert main(["eval", "--suite", "full", "--method", "hough"]) == 2  # argparse's choice error, on one line
    assert capsys.readouterr().err.count("\n") == 1
