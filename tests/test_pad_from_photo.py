"""``padpose pad-from-photo``: the pad file made from a rendered photo of the H pad (a 1280x960 view at an angle,
its corners from the truth) gives back the printed design, and a pose as good as the design's own file; bad
input is one line and exit code 2."""
from __future__ import annotations

import json

import numpy as np
import pytest

from padpose import _core
from padpose.cli import main
from padpose.pipeline import Pipeline
from padpose.sim.helipad import h_pad, h_pad_image
from padpose.sim.plane import PlaneCamera, PlaneScene
from padpose.sim.render import pose_from_attitude
from padpose.sim.sensor import SensorModel


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    """A photo (and its camera's file) of the 0.40 m H pad from 0.9 m, turned and tilted by 8 deg, on a 1280x960 camera."""
    cam = _core.camera_preset("rpi_v2_640x480").scaled(2.0)
    pad = h_pad()
    R, C = pose_from_attitude(0.9, 0.0, 0.0, 0.35, 0.12, -0.08)
    img, truth = PlaneCamera(cam, PlaneScene(pad, seed=5)).capture(R, C, seed=1, sensor=SensorModel())
    d = tmp_path_factory.mktemp("photo")
    path = d / "photo.png"
    _core.imwrite(str(path), img, 95)
    _core.save_camera(cam, str(d / "camera.yaml"))
    return str(path), np.asarray(truth["corners_px"]), d


def test_pad_file_from_photo_gives_back_the_design_and_the_pose(photo, tmp_path, capsys, camera):
    path, corners, d = photo
    out = tmp_path / "mypad.yaml"
    arg = ",".join(f"{v:.2f}" for v in corners.ravel())
    rc = main(["pad-from-photo", path, "--corners", arg, "--width-m", "0.4", "--height-m", "0.4", "--out", str(out), "--json",
               "--camera", str(d / "camera.yaml")])
    assert rc == 0
    info = json.loads(capsys.readouterr().out)
    pad = _core.load_pad(str(out))
    assert pad.kind == _core.PadKind.template and pad.width_m == 0.4
    made = np.asarray(_core.to_gray(pad.image), float)
    n = made.shape[0]
    assert info["image_px"] == [n, n] and n >= 300
    design = np.asarray(_core.to_gray(_core.resize(h_pad_image(1024), n, n)), float)
    # The rectified photo against the printed design, after the photo's own gain and offset: within a few levels.
    A = np.c_[design.ravel(), np.ones(design.size)]
    gain, off = np.linalg.lstsq(A, made.ravel(), rcond=None)[0]
    diff = np.abs(made - (gain * design + off))[8:-8, 8:-8]
    print(f"rectified photo vs design: {n} px, median |diff| {np.median(diff):.1f} levels, gain {gain:.2f}")
    assert gain > 0.5 and np.median(diff) <= 5.0
    # The made pad file flies: points and height on renders of the design, as the design's own file does.
    sc = PlaneScene(h_pad(), seed=6)
    pc = PlaneCamera(camera, sc)
    pipe = Pipeline(camera, pad)
    rng = np.random.default_rng(17)
    dh = []
    for k in range(6):
        h = rng.uniform(1.0, 4.0)
        R, C = pose_from_attitude(h, 0.1 * h, 0.0, rng.uniform(-3, 3), 0.1, -0.05)
        img, truth = pc.capture(R, C, seed=k, sensor=SensorModel())
        res = pipe.process(img, box=truth["bbox"])
        assert res.found, res.reason
        dh.append(abs(res.pose.position_m[2] - C[2]) / C[2])
    print(f"pose from the made pad file: height error median {100 * np.median(dh):.2f} %")
    assert np.median(dh) <= 0.005  # reached: 0.04 % (the target: 1 %)


@pytest.mark.parametrize("extra, why", [
    (["--corners", "1,2,3"], "expected 8 finite numbers"),
    (["--corners", "a,b,c,d,e,f,g,h"], "expected 8 numbers"),
    (["--corners", "10,10,5000,10,5000,900,10,900"], "inside the 1280x960 photo"),
    (["--corners", "10,10,900,900,900,10,10,900"], "convex quadrilateral"),
])
def test_bad_corners_exit_2(photo, tmp_path, capsys, extra, why):
    path, _, _ = photo
    rc = main(["pad-from-photo", path, "--width-m", "0.4", "--height-m", "0.4", "--out", str(tmp_path / "p.yaml")] + extra)
    err = capsys.readouterr().err
    assert rc == 2 and why in err and len(err.strip().splitlines()) == 1


def test_bad_photo_and_size_exit_2(photo, tmp_path, capsys):
    path, _, d = photo
    (d / "junk.jpg").write_bytes(b"not a jpeg")
    c = "10,10,500,10,500,500,10,500"
    for args in (["pad-from-photo", str(d / "none.jpg"), "--corners", c, "--width-m", "1", "--height-m", "1", "--out", str(tmp_path / "a.yaml")],
                 ["pad-from-photo", str(d / "junk.jpg"), "--corners", c, "--width-m", "1", "--height-m", "1", "--out", str(tmp_path / "a.yaml")],
                 ["pad-from-photo", path, "--corners", c, "--width-m", "-1", "--height-m", "1", "--out", str(tmp_path / "a.yaml")],
                 ["pad-from-photo", path, "--corners", c, "--width-m", "1", "--height-m", "1", "--out", str(tmp_path)]):
        rc = main(args)
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("padpose pad-from-photo") and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "a.yaml").exists()


def test_help_shows_an_example(capsys):
    assert main(["pad-from-photo", "--help"]) == 0
    assert "Example: padpose pad-from-photo photo.jpg --corners" in capsys.readouterr().out
