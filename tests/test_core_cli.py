"""`padpose estimate`: the JSON contract, bad input exit code 2, unreadable images reported and skipped."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import padpose as pp
from padpose.sim.render import pose_from_attitude, render_frame


def run_cli(*args):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "padpose", *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    cam = pp.camera_preset("rpi_v2_640x480")
    pad = pp.pad_preset("paper")
    R, C = pose_from_attitude(9.0, 0.4, -0.3, math.radians(63), math.radians(4), math.radians(-3))
    img, truth = render_frame(cam, pad, R, C, supersample=4, seed=3, noise_sigma=1.5, jpeg_quality=92)
    path = tmp_path_factory.mktemp("cli") / "frame.png"
    pp.imwrite(str(path), img)
    return str(path), truth


def test_estimate_json_contract(frame, tmp_path):
    path, truth = frame
    x, y, w, h = truth["bbox"]
    r = run_cli("estimate", path, str(tmp_path / "missing.jpg"), "--bbox", f"{x:.2f},{y:.2f},{w:.2f},{h:.2f}",
                "--camera", "rpi_v2_640x480", "--pad", "paper", "--attitude=-3,4", "--json")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(l) for l in r.stdout.splitlines()]
    assert len(lines) == 2
    a, b = lines
    assert a["image"] == path and a["found"] is True
    for key in ("bbox", "corners_px", "position_m", "R_pad_cam", "rpy_deg", "reprojection_rms_px", "ms"):
        assert key in a
    assert set(a["ms"]) == {"detect", "corners", "pose"}
    err = np.linalg.norm(np.asarray(a["corners_px"]) - np.asarray(truth["corners_px"]), axis=1).mean()
    assert err < 0.3
    assert abs(a["position_m"][2] - 9.0) / 9.0 < 0.01
    assert abs(a["rpy_deg"][2] - 63.0) < 1.0  # heading against the pad
    assert b["found"] is False and "cannot read image" in b["reason"]


def test_estimate_without_box_or_detector_is_one_line(frame):
    """Without --bbox and with no detector every image would fail alike: one line, exit code 2."""
    path, _ = frame
    r = run_cli("estimate", path, "--model", "/nonexistent/model.onnx", "--json")
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no detector" in lines[0] and "model file not found" in lines[0] and "--bbox" in lines[0]


@pytest.mark.parametrize("args, msg", [
    (["--bbox", "1,2,3"], "--bbox"),
    (["--bbox", "a,b,c,d"], "--bbox"),
    (["--bbox", "10,10,-5,5"], "positive"),
    (["--attitude", "nan,1"], "--attitude"),
    (["--camera", "/nonexistent.yaml"], "camera"),
    (["--pad", "/nonexistent.yaml"], "pad"),
])
def test_bad_arguments_exit_2_with_one_line(frame, args, msg):
    path, _ = frame
    r = run_cli("estimate", path, *args)
    assert r.returncode == 2
    assert msg in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_pad_file_exit_2(frame, tmp_path):
    path, _ = frame
    bad = tmp_path / "pad.yaml"
    bad.write_text("width_m: -2\nheight_m: 1\n")
    r = run_cli("estimate", path, "--pad", str(bad), "--bbox", "1,1,10,10")
    assert r.returncode == 2 and "positive" in r.stderr


def test_help_shows_an_example():
    r = run_cli("estimate", "--help")
    assert r.returncode == 0 and "example:" in r.stdout
