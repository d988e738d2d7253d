"""Marker pads (ArUco through OpenCV's aruco module, AprilTag through libapriltag): pad files, and corners and
height on rendered markers with known truth (the sim's plane renderer through the Pi camera's sensor chain),
through the one pipeline; and the same frames through AprilTag 3 itself."""
from __future__ import annotations

import numpy as np
import pytest

import padpose
from padcases import assert_pad_files_refused, processed_renders, views
from padpose import _core
from padpose.pipeline import Pipeline
from padpose.sim.plane import PlaneCamera, PlaneScene
from padpose.sim.render import pose_from_attitude
from padpose.sim.sensor import SensorModel

needs_apriltag = pytest.mark.skipif(not _core.have_apriltag(), reason="built without libapriltag")


def _pad(kind):
    if kind == "aruco":
        return _core.make_marker_pad(_core.PadKind.aruco, "DICT_4X4_50", 7, 0.15)
    return _core.make_marker_pad(_core.PadKind.apriltag, "tag36h11", 3, 0.15)


def test_marker_pad_files(tmp_path):
    f = tmp_path / "aruco.yaml"
    f.write_text("kind: aruco\ndictionary: DICT_5X5_100\nid: 42\nsize_m: 0.2\n")
    p = _core.load_pad(str(f))
    assert p.kind == _core.PadKind.aruco and p.marker_id == 42 and p.width_m == p.height_m == 0.2
    assert not p.has_quadrants() and p.is_marker()
    bad = {
        "kind: aruco\ndictionary: DICT_5X5_100\nid: 100\nsize_m: 0.2\n": "has ids 0 to 99",
        "kind: aruco\ndictionary: DICT_9X9\nid: 1\nsize_m: 0.2\n": "unknown ArUco dictionary",
        "kind: aruco\ndictionary: DICT_4X4_50\nsize_m: 0.2\n": "needs id",
        "kind: aruco\ndictionary: DICT_4X4_50\nid: 1\n": "needs size_m",
        "kind: aruco\ndictionary: DICT_4X4_50\nid: 1\nwidth_m: 0.2\nheight_m: 0.3\n": "square",
        "kind: apriltag\nid: 1\nsize_m: 0.2\n": "needs family",
        "kind: marker\nsize_m: 0.2\n": "unknown kind",
        "kind: aruco\ndictionary: DICT_4X4_50\nid: 1\nsize_m: 0.2\nquadrants: [red, blue, white, black]\n": "quadrants",
    }
    assert_pad_files_refused(f, bad)
    if _core.have_apriltag():
        f.write_text("kind: apriltag\nfamily: tag36h11\nid: 586\nsize_m: 0.1\n")
        assert _core.load_pad(str(f)).marker_id == 586
        f.write_text("kind: apriltag\nfamily: tag36h11\nid: 587\nsize_m: 0.1\n")
        with pytest.raises(ValueError, match="0 to 586"):
            _core.load_pad(str(f))


@pytest.mark.parametrize("kind", ["aruco", pytest.param("apriltag", marks=needs_apriltag)])
def test_rendered_marker_corners_and_height(kind, camera):
    """20 views at 0.5-3 m (the 0.15 m marker 30-200 px across), yaw all round, tilt to 11 deg, the Pi camera's
    sensor chain (PSF, Bayer, noise, 4:2:0): found on >= 90 %, corners <= 0.3 px from the truth (mean), height
    within 1 % (median). Seeds 101-102 (the options were set on seed 5)."""
    pad = _pad(kind)
    pc = PlaneCamera(camera, PlaneScene(pad, seed=3))
    pipe = Pipeline(camera, pad)
    errs, dh, found, n = [], [], 0, 0
    for _, truth, C, res in processed_renders(pc, pipe, views(101 if kind == "aruco" else 102, 20, 0.5, 3.0, 0.25)):
        n += 1
        if not res.found:
            continue
        found += 1
        errs += list(np.linalg.norm(np.asarray(res.observation.corners) - np.asarray(truth["corners_px"]), axis=1))
        dh.append(abs(res.pose.position_m[2] - C[2]) / C[2])
    assert n >= 15
    print(f"{kind}: found {found}/{n}, corner error mean {np.mean(errs):.3f} px, height error median "
          f"{100 * np.median(dh):.2f} %")
    assert found >= 0.9 * n
    assert np.mean(errs) <= 0.3
    assert np.median(dh) <= 0.01


@needs_apriltag
def test_marker_pad_reaches_as_far_as_apriltag3(camera):
    """The same rendered frames of a 0.10 m tag36h11 at 0.5-4.5 m (60 to 12 px across), through the pipeline (apriltag pad, the box from
    the truth) and through AprilTag 3 on the whole frame (libapriltag, quad_decimate 1: its longest range):
    the pipeline finds every frame AprilTag 3 finds, and its corners are as close to the truth (mean). Speed:
    ``tools/bench_markers.py``."""
    from padpose.eval.apriltag import AprilTagDetector

    pad = _core.make_marker_pad(_core.PadKind.apriltag, "tag36h11", 0, 0.10)
    pc = PlaneCamera(camera, PlaneScene(pad, seed=4))
    pipe = Pipeline(camera, pad)
    at = AprilTagDetector(quad_decimate=1.0)
    ours, theirs, both_err_ours, both_err_theirs = 0, 0, [], []
    for k, h in enumerate(np.linspace(0.5, 4.5, 9)):
        R, C = pose_from_attitude(h, 0.1 * h, -0.05 * h, 0.4 + k, 0.05, -0.04)
        img, truth = pc.capture(R, C, seed=200 + k, sensor=SensorModel())
        t = np.asarray(truth["corners_px"])
        res = pipe.process(img, box=truth["bbox"])
        dets = [d for d in at.detect(np.asarray(padpose.to_gray(img))) if d.id == 0]
        ours += res.found
        theirs += bool(dets)
        if dets:
            assert res.found, f"AprilTag 3 found the tag at {h:.1f} m and the pipeline did not ({res.reason})"
            # libapriltag's order reversed (TL TR BR BL as printed), and its pixel convention (pixel (0, 0)'s centre
            # at (0.5, 0.5)) moved to padpose's (at (0, 0)): 0.5 px of its error is only the convention.
            c = dets[0].corners[::-1] - 0.5
            both_err_theirs += list(np.linalg.norm(c - t, axis=1))
            both_err_ours += list(np.linalg.norm(np.asarray(res.observation.corners) - t, axis=1))
    print(f"found: pipeline {ours}/9, AprilTag 3 {theirs}/9; corner error on both: pipeline "
          f"{np.mean(both_err_ours):.3f} px, AprilTag 3 {np.mean(both_err_theirs):.3f} px")
    assert theirs >= 4 and ours >= theirs
    assert np.mean(both_err_ours) <= np.mean(both_err_theirs)
