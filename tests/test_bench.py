"""The AprilTag side of `padpose bench`: the ctypes binding to Debian's libapriltag reads the 36h11 tag
that the simulator renders, at the corners the truth gives; and the bench runs end to end."""
import json
import math
import os

import numpy as np
import pytest

from padpose import _core
from padpose.cli import main
from padpose.sim.composite import render_composite, tag_target
from padpose.sim.render import Ground, pose_from_attitude, project_points
from padpose.sim.sensor import SensorModel

apriltag = pytest.importorskip("padpose.eval.apriltag")
try:
    apriltag.load_library()
except ImportError as exc:  # pragma: no cover - a machine without libapriltag3
    pytest.skip(f"libapriltag not installed: {exc}", allow_module_level=True)


def test_tag36h11_bits_have_the_family_layout():
    grid, wb, total = apriltag.tag36h11_bits(0)
    assert (wb, total) == (8, 10)
    assert grid[0].all() and grid[-1].all()              # white outer border
    assert not grid[1, 1:9].any() and not grid[8, 1:9].any()  # black border
    assert 0 < grid[2:8, 2:8].sum() < 36                 # data bits, neither all white nor all black


@pytest.mark.parametrize("decimate", [1.0, 2.0])
def test_rendered_tag_is_read_at_its_true_corners(decimate):
    # Through a camera with a linear response (and no colour filter array) AprilTag's edges, fitted on the
    # levels it is given, are the light's: the tag lands where the truth says. (Through the sRGB curve the
    # same tag reads 0.52 px off at decimate 2: a blurred edge is antisymmetric only in linear light.)
    cam = _core.camera_preset("rpi_v2_640x480")
    grid, wb, _ = apriltag.tag36h11_bits(0)
    size = 1.12
    R, C = pose_from_attitude(8.0, 0.4, -0.3, math.radians(35), math.radians(4), math.radians(-3))
    linear = SensorModel(blur_sigma_px=0.5, full_well_e=4000.0, read_noise_e=0.0, bayer="none", tone="linear", chroma="444")
    img = render_composite(cam, R, C, tag_target(grid, size / wb), ground=Ground(seed=3), supersample=3, seed=3,
                           sensor=linear)
    det = apriltag.AprilTagDetector(quad_decimate=decimate, nthreads=1)
    found = det.detect(_core.to_gray(img))
    assert [d.id for d in found] == [0]
    assert found[0].hamming == 0
    W = size / 2
    truth = project_points(cam, R, C, np.array([[-W, -W, 0], [W, -W, 0], [W, W, 0], [-W, W, 0.0]]))
    # AprilTag's pixel origin is the top-left pixel's corner: shift by -0.5 into the project's convention.
    err = [np.min(np.linalg.norm(truth - (p - 0.5), axis=1)) for p in found[0].corners]
    assert max(err) < 0.5, err


def test_bench_runs_and_finds_the_pad_and_the_tag(capsys, monkeypatch):
    from padpose import _core

    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    threads = _core.get_num_threads()
    rc = main(["bench", "--per-bin", "1", "--repeat", "1", "--json"])
    # bench runs on one thread, and leaves the process as it found it (a training later in the same
    # process, or its subprocesses, get their own thread count)
    assert "OMP_NUM_THREADS" not in os.environ and "OPENBLAS_NUM_THREADS" not in os.environ
    assert os.environ["MKL_NUM_THREADS"] == "3" and _core.get_num_threads() == threads
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 6
    m = s["methods"]
    assert m["tracked"]["found_rate"] >= 5 / 6 and m["boxed"]["found_rate"] >= 5 / 6
    assert m["apriltag_d1"]["found_rate"] >= 5 / 6
    assert m["tracked"]["corner_err_mean_px"] < 0.5
    assert s["threads"] == "OpenCV threads 1"
    assert all(v["median_ms"] > 0 for v in m.values())
