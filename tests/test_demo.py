"""`padpose demo` on a very short descent: its per-second table and summary carry the pipeline's errors
against the simulator's truth, and it writes the video (or frames), the plot and the per-frame log."""
import json
import os
import re

import pytest

from padpose.cli import main


def test_demo_short_descent_table_errors(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--seconds", "3", "--fps", "8", "--start-height", "10", "--seed", "4",
               "--supersample", "2", "--no-detector"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "jittered" in text  # the demo says where its boxes came from
    rows = [ln for ln in text.splitlines() if re.match(r"^\s*\d+\.\d\s+-?\d", ln)]
    assert len(rows) == 4  # one row per second, t = 0..3
    checked = 0
    for ln in rows:
        left, est, errs = ln.split("|")
        true_h = float(left.split()[3])
        if "-" in errs.split()[0] or "predicted" in ln:
            continue  # no measurement this second (reported, with the reason)
        h_err, xy_err = (float(v) for v in errs.split()[:2])
        est_h = float(est.split()[2])
        assert abs(est_h - true_h) / true_h * 100 == pytest.approx(h_err, abs=100 * 0.01 / true_h + 0.01)  # table values have 2 decimals
        assert h_err < 2.0 and xy_err < 3.0, ln
        checked += 1
    assert checked >= 3  # the last second is at touchdown: the pad fills more than the view
    s = json.loads((out / "summary.json").read_text())
    assert s["found_rate"] >= 0.8
    assert s["measured"]["height_err_med_pct"] < 1.0
    assert s["measured"]["horiz_err_med_pct"] < 2.0
    assert s["filtered"]["height_err_med_pct"] < 1.5
    assert s["corner_err_median_px"] < 0.5
    assert s["wrong_finds"] <= 1
    assert os.path.getsize(out / "trajectory.png") > 5000
    frames = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert len(frames) == 25
    vid = s["video"]
    assert os.path.exists(vid)
    if s["video_kind"] == "video":
        assert os.path.getsize(vid) > 10000
