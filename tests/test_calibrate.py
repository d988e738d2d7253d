"""padpose calibrate on OpenCV's own chessboard photos must reproduce OpenCV's published result."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import padpose
from padpose.cli import main

DATA = Path(os.environ.get("PADPOSE_DATA") or Path(__file__).resolve().parents[1] / ".." / "shared" / "data") / "chessboard-left"


def _reference():
    import yaml

    text = (DATA / "left_intrinsics.yml").read_text()
    text = text.replace("%YAML:1.0", "").replace("!!opencv-matrix", "")
    return yaml.safe_load(text)


@pytest.fixture(scope="module")
def data():
    if not (DATA / "left_intrinsics.yml").exists():
        pytest.skip(f"real chessboard photos not present at {DATA} (see ../shared/data/README.md)")
    return _reference()


@pytest.mark.parametrize("fix_aspect", [True, False])
def test_reproduces_opencv_calibration(tmp_path, capsys, data, fix_aspect):
    out = tmp_path / "camera.yaml"
    argv = ["calibrate", "--images", str(DATA / "left*.jpg"), "--board", "9x6", "--square", "0.025",
            "-o", str(out), "--json"] + (["--fix-aspect"] if fix_aspect else [])
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    K = data["camera_matrix"]["data"]
    assert len(res["views"]) == 13 and not res["not_found"]
    assert res["fx"] == pytest.approx(K[0], rel=0.01)
    assert res["fy"] == pytest.approx(K[4], rel=0.01)
    assert res["cx"] == pytest.approx(K[2], abs=3.0)
    assert res["cy"] == pytest.approx(K[5], abs=3.0)
    assert abs(res["rms_px"] - data["avg_reprojection_error"]) < 0.05
    # OpenCV's per-view errors: left02 is the bad view (1.18 px); only it is flagged to retake.
    ref_views = data["per_view_reprojection_errors"]["data"]
    for v, ref in zip(res["views"], ref_views):
        assert v["rms_px"] == pytest.approx(ref, abs=0.02)
    assert [Path(v["file"]).name for v in res["views"] if v["retake"]] == ["left02.jpg"]
    cam = padpose.load_camera(str(out))
    assert cam.fx == pytest.approx(res["fx"], rel=1e-9) and cam.width == 640 and cam.height == 480


def test_bad_input_exit_code_2(tmp_path, capsys):
    assert main(["calibrate", "--images", str(tmp_path / "none*.jpg")]) == 2
    assert "no file matches" in capsys.readouterr().err
    assert main(["calibrate", "--images", "x", "--board", "nine"]) == 2
