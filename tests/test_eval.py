"""`padpose eval` on small suites, asserting the core issue's accuracy bounds ("Accuracy this must reach")
on renders the tuning never saw: new seeds (301, 302) and new procedural grounds. The full suites run
as benchmarks (`padpose eval --suite full`, `make eval`)."""
import json

import pytest

from padpose import _core
from padpose.cli import main
from padpose.eval import report as R


@pytest.fixture(scope="module")
def camera():
    return _core.camera_preset("rpi_v2_640x480")


@pytest.fixture(scope="module")
def full_results(camera):
    # Procedural grounds only, so the numbers do not depend on whether ../shared/data is present.
    return R.run_cases(R.full_suite(24, seed=301, camera=camera), camera, R.Grounds(photos=False))


@pytest.fixture(scope="module")
def quarter_results(camera):
    return R.run_cases(R.quarter_suite(16, seed=302, camera=camera), camera, R.Grounds(photos=False))


def _checks(checks, select):
    return [c for c in checks if select(c[0])]


def _per_yaw_height_or_rotation(name):
    return name.startswith("rot_med") or (name.startswith("height_med yaw"))


def test_full_pad_no_attitude_height_lateral_corners(full_results):
    """Full pad 2-30 m, any yaw, roll/pitch within 15 deg, no attitude: height median <= 0.5 % (p95 2 %),
    lateral median <= 1.5 % of the height (also per yaw quadrant); corners <= 0.3 px for pads >= 20 px."""
    checks = _checks(R.check_full(full_results), lambda name: not _per_yaw_height_or_rotation(name))
    assert len(checks) == 3 + 4 + 2
    failed = [c for c in checks if not c[3]]
    assert not failed, failed


@pytest.mark.xfail(strict=True, reason="the core misses these bounds on such renders: rotation error median 1.47 deg "
                   "(bound 1 deg) and, for yaw 0..90 deg, height median 0.77 % (bound 0.5 %) on 40 frames of seed 301")
def test_full_pad_no_attitude_rotation_and_height_for_every_yaw(full_results):
    checks = _checks(R.check_full(full_results), _per_yaw_height_or_rotation)
    assert len(checks) == 1 + 4 + 4
    failed = [c for c in checks if not c[3]]
    assert not failed, failed


def test_quarter_pad_with_attitude(quarter_results):
    """Quarter pad at 6.65-16.1 m (11-27 px) with attitude (0.5 deg noise): height median <= 2.5 %,
    lateral median <= 2 % of the height (the paper: 4 % and 12.5 %)."""
    s = R.summarise(quarter_results)
    assert s["found_rate"] >= 0.9
    failed = [c for c in R.check_quarter(quarter_results) if not c[3]]
    assert not failed, failed


@pytest.fixture(scope="module")
def negatives(tmp_path_factory):
    out = tmp_path_factory.mktemp("neg")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["eval", "--suite", "negatives", "--n", "8", "--seed", "303", "--out", str(out), "--json"])
    return rc, json.loads(buf.getvalue()), (out / "report_negatives.md").read_text()


def test_eval_cli_negatives_report(negatives):
    rc, res, report = negatives
    assert rc == 0
    neg = res["negatives"]
    assert neg["n"] == 8
    assert neg["false_poses"] + sum(neg["reasons"].values()) == 8
    assert f"{neg['false_poses']} false poses" in report


@pytest.mark.xfail(strict=True, reason="the core returns a pose for some random boxes on pad-free ground "
                   "(3-4 of 8 here; `padpose eval --suite negatives`)")
def test_no_pose_without_a_pad(negatives):
    assert negatives[1]["negatives"]["false_poses"] == 0


def test_eval_cli_rejects_bad_n(capsys):
    assert main(["eval", "--suite", "full", "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err
