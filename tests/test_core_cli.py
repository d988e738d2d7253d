"""`padpose estimate` and friends: the JSON contract, bad input exit code 2 with one line, unreadable images
reported on their own line (and exit code 2), the cases of issue 15 (hostile input) each as a regression test."""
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
    assert r.returncode == 2, r.stderr  # the unreadable image: its own line, the other image estimated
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
    assert b["found"] is False and "cannot read image" in b["error"]
    assert r.stderr.strip().splitlines() == [f"padpose estimate: {tmp_path / 'missing.jpg'}: {b['error']}"]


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


# ----------------------------------------------------------------------------- issue 15: each case, one line and exit 2
def one_line_error(r, *needles):
    """Exit code 2, exactly one stderr line starting with 'padpose', no traceback."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("padpose"), r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.mark.parametrize("bbox", ["0,0,1e6,1e6", "0,0,1e20,1e20", "0,0,1e300,1e300", "0,0,1e308,1e308"])
def test_a_huge_finite_bbox_is_one_line_not_an_opencv_error(frame, bbox):
    path, _ = frame
    r = run_cli("estimate", path, f"--bbox={bbox}", "--json")
    assert json.loads(r.stdout)["error"].startswith("--bbox: bbox of")
    one_line_error(r, "times the 640x480 image")


@pytest.mark.parametrize("method", ["lines", "sharp", "paper"])
@pytest.mark.parametrize("values", ["[ 499., 0., -499., 0., 501., 234., 0., 0., 1. ]",
                                    "[ 499., 0., 5e6, 0., 501., 234., 0., 0., 1. ]",
                                    "[ 1e-300, 0., 323., 0., 1e-300, 234., 0., 0., 1. ]"])
def test_a_camera_no_lens_can_have_is_one_line(frame, tmp_path, values, method):
    path, truth = frame
    cam = tmp_path / "cam.yaml"
    cam.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n"
                   f"   cols: 3\n   dt: d\n   data: {values}\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n"
                   "   cols: 5\n   dt: d\n   data: [ 0.17, -0.27, -0.0043, 0.0006, -0.20 ]\n")
    one_line_error(run_cli("estimate", path, "--camera", str(cam), "--method", method), "camera file")


def test_an_unparsable_camera_file_is_one_line(frame, tmp_path):
    path, _ = frame
    cam = tmp_path / "cam.yaml"
    cam.write_text("%YAML:1.0\n---\nimage_width: [640\n")
    one_line_error(run_cli("estimate", path, "--camera", str(cam)), "not OpenCV YAML/XML")


def test_a_big_image_with_the_default_camera_is_refused_at_once(tmp_path):
    big = tmp_path / "big.jpg"
    pp.imwrite(str(big), np.full((8000, 8000, 3), 100, np.uint8), 50)
    r = run_cli("estimate", str(big), "--json")  # the detector path
    assert json.loads(r.stdout)["error"] == "the image is 8000x8000 but the camera is calibrated for 640x480"
    one_line_error(r, "8000x8000")


def test_unreadable_images_follow_one_rule_in_detect_and_estimate(frame, tmp_path):
    path, truth = frame
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not a jpeg")
    for cmd in (["detect", path, str(bad), "--json"], ["estimate", path, str(bad), "--json"]):
        r = run_cli(*cmd)
        out = [json.loads(line) for line in r.stdout.splitlines()]
        assert [o["image"] for o in out] == [path, str(bad)]
        assert "error" not in out[0] and "cannot read image" in out[1]["error"]
        line = one_line_error(r, str(bad), "cannot read image")
        assert line.startswith(f"padpose {cmd[0]}: ")


def test_calibrate_into_a_missing_folder_fails_before_the_work(frame):
    path, _ = frame
    r = run_cli("calibrate", "--images", path, "-o", "/nonexistent/dir/cam.yaml")
    one_line_error(r, "/nonexistent/dir", "does not exist")


@pytest.mark.parametrize("cmd", [["estimate", "{img}", "{img}", "{img}", "--bbox=10,10,50,50", "--json"],
                                 ["detect", "{img}", "{img}", "{img}", "--json"]])
def test_a_closed_stdout_pipe_ends_quietly(frame, cmd):
    """`padpose ... --json | head -1`: no BrokenPipeError traceback; the shell's SIGPIPE code 141."""
    path, _ = frame
    p = subprocess.Popen([sys.executable, "-m", "padpose", *[c.replace("{img}", path) for c in cmd]],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    p.stderr.close()
    assert p.wait(timeout=120) == 141, err
    assert json.loads(first)["image"] == path and err == ""


def test_calibrate_json_into_a_closed_pipe_ends_quietly(data_dir):
    images = data_dir / "chessboard-left" / "left*.jpg"
    p = subprocess.Popen([sys.executable, "-m", "padpose", "calibrate", "--images", str(images), "--json"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # `| head -0`: gone before the result is printed
    err = p.stderr.read().decode()
    p.stderr.close()
    assert p.wait(timeout=300) == 141, err
    assert err == ""


def test_run_with_a_bogus_mavlink_url_is_one_line():
    r = run_cli("run", "--mavlink", "bogus:xyz", "--source", "/nonexistent")
    one_line_error(r, "'bogus:xyz'", "not a MAVLink connection")
    r = run_cli("run", "--mavlink", "udpout:127.0.0.1:99999", "--source", "/nonexistent")
    one_line_error(r, "port 1-65535")


def test_run_with_a_source_that_is_no_image_is_one_line(tmp_path):
    bad = tmp_path / "notimage.jpg"
    bad.write_text("garbage\n")
    r = run_cli("run", "--mavlink", "none", "--source", str(bad), "--no-attitude", "--fast")
    one_line_error(r, "notimage.jpg", "cannot read image")
    video = tmp_path / "notvideo.avi"
    video.write_bytes(bytes(range(256)) * 20)
    r = run_cli("run", "--mavlink", "none", "--source", str(video), "--no-attitude", "--fast")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("padpose run: ")
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["detect", "x.jpg", "--threads", "1000000"], "--threads"),
    (["detect", "x.jpg", "--imgsz", "99999x99999"], "--imgsz"),
    (["bench", "--per-bin", "1000000000"], "--per-bin"),
    (["bench", "--repeat", "0"], "--repeat"),
    (["demo", "--seconds", "1e9"], "--seconds"),
    (["demo", "--supersample", "100"], "--supersample"),
    (["eval", "--n", "100000000"], "--n"),
    (["train", "--epochs", "1000000000"], "--epochs"),
    (["calibrate", "--images", "x", "--board", "100000x100000"], "--board"),
    (["run", "--max-frames", "0"], "--max-frames"),
    (["estimate", "x.jpg", "--attitude-sigma", "1e300"], "--attitude-sigma"),
    (["estimate", "x.jpg", "--bbox=10,10,50,50", "--attitude=1e30,0"], "roll"),
    (["estimate", "x.jpg", "--bogus-flag"], "unrecognized arguments"),
])
def test_options_that_size_time_or_memory_are_bounded_with_one_line(args, needle):
    one_line_error(run_cli(*args), needle)
