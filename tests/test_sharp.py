"""The second seed's detector (Sharp, Shakernia & Sastry) through Python: the slides' tripod case,
labels that follow the pad at any heading, the squares pad, and the binding's error handling.
Truth comes from padpose.sim.render (exact projections of the pad model)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from padpose import _core
from padpose.pipeline import FrameResult
from padpose.sharp import estimate_frame_sharp
from padpose.sim import render

CAM = _core.camera_preset("rpi_v2_640x480")


def tripod_pose(alpha_deg, beta_deg, gamma_deg, T_mm):
    """The slides' snapshot parameters: Euler angles of the camera against one looking straight down at
    the pad (R_cam_pad = Rz(gamma) Ry(beta) Rx(alpha) diag(1, -1, -1)); T = pad centre in the camera."""
    d = np.deg2rad
    R_cam_pad = np.asarray(_core.rotation_zyx(d(gamma_deg), d(beta_deg), d(alpha_deg))) @ np.diag([1.0, -1.0, -1.0])
    t = np.asarray(T_mm, float) * 1e-3
    return R_cam_pad, t


def corner_error(obs, truth):
    return float(np.max(np.linalg.norm(np.asarray(obs.corners) - np.asarray(truth["corners_px"]), axis=1)))


def point_error(obs, truth):
    pts = np.asarray(truth["points_px"])[list(obs.point_ids)]
    return float(np.max(np.linalg.norm(np.asarray(obs.points) - pts, axis=1)))


@pytest.mark.parametrize("effects", [{}, {"noise_sigma": 2.0, "blur_sigma": 0.8, "jpeg_quality": 85}],
                         ids=["clean", "noise_blur_jpeg"])
def test_tripod_case_beats_the_slides(effects):
    # Slides: alpha 10, beta -5, gamma -90 deg, T = (-50, 100, 1100) mm; their errors were 1.6 deg and
    # 5.6 / 3.7 / 79.9 mm. Required here: under 1 deg and under 1 % of the range.
    pad = _core.pad_preset("paper_quarter")
    R, t = tripod_pose(10, -5, -90, (-50, 100, 1100))
    img, truth = render.render_frame(CAM, pad, R.T, -R.T @ t, supersample=2, seed=3, **effects)
    res = estimate_frame_sharp(img, truth["bbox"], CAM, pad)
    assert isinstance(res, FrameResult)
    assert res.found, res.reason
    assert res.observation.labelled
    assert point_error(res.observation, truth) < 0.5
    assert corner_error(res.observation, truth) < 1.0
    rot_err = _core.rotation_angle_deg(res.pose.R_cam_pad, R)
    t_err = np.linalg.norm(np.asarray(res.pose.t_cam_pad) - t)
    assert rot_err < 1.0
    assert t_err < 0.01 * np.linalg.norm(t)
    js = res.to_json("tripod.png")
    assert js["found"] and js["labelled"] and js["n_points"] >= 6
    # The linear method alone on the same points: also a valid pose, and the refinement's
    # reprojection error is no larger.
    lin_opt = _core.PoseOptions()
    lin_opt.method = _core.PoseMethod.linear
    lin = _core.estimate_pose_sharp(res.observation, CAM, pad, None, lin_opt)
    assert lin.ok
    assert _core.rotation_angle_deg(lin.R_cam_pad, R) < 3.0
    assert res.pose.reprojection_rms_px <= lin.reprojection_rms_px + 1e-9


HEADINGS = [(p, k, yaw) for p in ("paper", "sharp_squares") for k, yaw in enumerate([0.0, 1.7, -2.6])]


@pytest.mark.parametrize("pad_name, k, yaw", [
    pytest.param(*h, marks=pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
        "8 of 9 points: the white and yellow quadrants (diagonal, both light) join at the centre under the global "
        "threshold in the camera's levels, where a bright region grows (a blurred edge is antisymmetric only in "
        "linear light)"))) if h == ("sharp_squares", 2, -2.6) else h for h in HEADINGS])
def test_labels_follow_the_pad_at_any_heading(pad_name, k, yaw):
    cam = CAM.scaled(0.5)
    pad = _core.pad_preset(pad_name)
    height = 4.0 if pad_name == "paper" else 0.9
    R_pad_cam, pos = render.pose_from_attitude(height, 0.05 * height, -0.04 * height, yaw, 0.12, -0.08)
    img, truth = render.render_frame(cam, pad, R_pad_cam, pos, supersample=2, seed=10 + k, noise_sigma=1.5)
    res = estimate_frame_sharp(img, truth["bbox"], cam, pad)
    assert res.found, (yaw, res.reason)
    # Paper pad: white and black segments (6 points) plus the red/blue half where its edges show.
    assert len(res.observation.points) >= 6 if pad_name == "paper" else len(res.observation.points) == 9, yaw
    assert point_error(res.observation, truth) < 0.6, yaw
    assert corner_error(res.observation, truth) < 1.5, yaw
    # The pad centre in the camera (what LANDING_TARGET carries) within 2 % of the range.
    t_true = np.asarray(truth["t_cam_pad"])
    assert np.linalg.norm(np.asarray(res.pose.t_cam_pad) - t_true) < 0.02 * np.linalg.norm(t_true), yaw


def test_no_pad_is_not_found():
    cam = CAM.scaled(0.5)
    pad = _core.pad_preset("paper")
    R_pad_cam, pos = render.pose_from_attitude(4.0)
    img, truth = render.render_frame(cam, pad, R_pad_cam, pos, supersample=1, seed=5, draw_pad=False)
    res = estimate_frame_sharp(img, truth["bbox"], cam, pad)
    assert not res.found
    assert res.reason
    assert res.pose is None


def test_label_components_4_and_bad_input():
    m = np.zeros((12, 12), np.uint8)
    m[1:4, 1:4] = 1
    m[4:7, 4:7] = 1  # touches the first square only at a corner
    m[9, 2:11] = 1
    n, labels = _core.label_components_4(m)
    assert n == 3
    assert labels[2, 2] != labels[5, 5]
    assert len(np.unique(labels[9, 2:11])) == 1 and labels[9, 2] > 0
    assert (labels == 0).sum() == (m == 0).sum()
    pad = _core.pad_preset("paper")
    with pytest.raises(ValueError):
        _core.detect_corners_sharp(np.zeros((10, 10), np.float32), _core.Box(0, 0, 5, 5), CAM, pad)
    opt = _core.SharpOptions()
    opt.light_pct = 0.1  # below dark_pct
    with pytest.raises(ValueError):
        _core.detect_corners_sharp(np.zeros((100, 100), np.uint8), _core.Box(10, 10, 50, 50), CAM, pad, opt)


# ----------------------------------------------------------------------------- real photos
DATA = Path(os.environ.get("PADPOSE_DATA") or Path(__file__).resolve().parents[1] / ".." / "shared" / "data") / "chessboard-left"


def _rodrigues(r):
    th = np.linalg.norm(r)
    k = r / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def test_square_corners_on_real_chessboard_photos():
    """Steps 1-3 (threshold, 4-connected squares, convexity corners + sub-pixel sides) on OpenCV's 13 real
    chessboard photos: the black squares' corners must land on the board's inner corners as OpenCV's
    own calibration reprojects them (its per-view extrinsics; 0.39 px RMS).

    The camera's response is part of its calibration, as its intrinsics are: this one's frames are linear in
    light. Its squares' corners agree with OpenCV's best with response linear (median 0.25 px) and worse
    the more curved the assumed response (gamma 1.4 0.29, 1.8 0.45, 2.2 0.64, srgb 0.66 px)."""
    if not (DATA / "left_intrinsics.yml").exists():
        pytest.skip(f"real chessboard photos not present at {DATA} (see ../shared/data/README.md)")
    import yaml

    ref = yaml.safe_load((DATA / "left_intrinsics.yml").read_text().replace("%YAML:1.0", "").replace("!!opencv-matrix", ""))
    cam = _core.load_camera(str(DATA / "left_intrinsics.yml"))
    assert cam.response.name == "srgb"  # OpenCV's file says nothing about it: the default
    ext = np.array(ref["extrinsic_parameters"]["data"]).reshape(-1, 6)
    files = sorted(DATA.glob("left*.jpg"))
    assert len(files) == len(ext) == 13
    square = ref["square_size"]
    obj = np.array([[i * square, j * square, 0.0] for j in range(ref["board_height"]) for i in range(ref["board_width"])])
    images = [_core.imread(str(f)) for f in files]

    def corner_distances(response):
        cam.response = response
        dists, well_covered = [], 0
        for f, img, e in zip(files, images, ext):
            R, t = _rodrigues(e[:3]), e[3:]
            truth = np.array([cam.project(R @ p + t) for p in obj])
            quads = _core.find_quads_sharp(img, _core.Box(0, 0, img.shape[1], img.shape[0]), cam, False)
            assert quads, f.name
            pts = np.concatenate(quads)
            d = np.linalg.norm(pts[:, None, :] - truth[None], axis=2)
            near = d.min(axis=1) < 3.0
            dists.extend(d.min(axis=1)[near])
            well_covered += len(set(d.argmin(axis=1)[near])) >= 40
        return np.asarray(dists), well_covered

    dists, well_covered = corner_distances("linear")
    assert np.median(dists) < 0.35
    assert np.percentile(dists, 90) < 0.8
    assert well_covered >= 9  # views where at least 40 of the 54 inner corners were found
    assert np.median(corner_distances("srgb")[0]) > 1.5 * np.median(dists)  # the wrong response costs


@pytest.fixture(scope="module")
def real_photo_ground_results():
    grounds = render.photo_grounds(data_dir=str(DATA.parent), limit=4)
    if not grounds:
        pytest.skip(f"real photos not present under {DATA.parent} (see ../shared/data/README.md)")
    pad = _core.pad_preset("paper")
    out = []
    for k, (h, yaw) in enumerate([(6.0, 0.7), (9.0, -2.2), (12.0, 2.9)]):
        R_pad_cam, pos = render.pose_from_attitude(h, 0.1 * h, -0.05 * h, yaw, 0.1, -0.12)
        ground = render.Ground(kind="photo", photo=grounds[k % len(grounds)], metres_per_texel=0.01 * h)
        img, truth = render.render_frame(CAM, pad, R_pad_cam, pos, supersample=2, seed=k, ground=ground,
                                         noise_sigma=2.0, blur_sigma=0.6, jpeg_quality=85)
        out.append((k, truth, estimate_frame_sharp(img, truth["bbox"], CAM, pad)))
    return out


def test_real_photo_grounds(real_photo_ground_results):
    """The pad on real photos as ground (OpenCV's chessboard views and helipad frames): the dark ground
    touches the black quadrant, the case the slides call the thresholding's weakness. The pipeline
    falls back to the segments that stay separate plus the outlines their homography predicts."""
    for k, truth, res in real_photo_ground_results:
        assert res.found, (k, res.reason)
        assert point_error(res.observation, truth) < 0.8, k


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="measured 0.30 / 0.56 / 3.03 deg: at 12 m (a 59 px pad, no attitude) the red and blue corners "
                          "0.27 and 0.35 px off tilt the pose")
def test_real_photo_grounds_rotation(real_photo_ground_results):
    errs = [_core.rotation_angle_deg(np.asarray(res.pose.R_pad_cam), np.asarray(truth["R_pad_cam"]))
            for _, truth, res in real_photo_ground_results]
    assert max(errs) < 2.0


def test_outline_must_fit_the_box_and_points_the_pad():
    """The two gates against wrong poses (a shadow's edge or a lone mislabelled quadrant on the hard suite
    gave corner errors of 20-50 px before them): the outline's bounding box against the given box, and
    the pose's reprojection RMS."""
    cam = CAM.scaled(0.5)
    pad = _core.pad_preset("paper")
    R_pad_cam, pos = render.pose_from_attitude(4.0, 0.2, -0.1, 0.6, 0.05, -0.04)
    img, truth = render.render_frame(cam, pad, R_pad_cam, pos, supersample=2, seed=21, noise_sigma=1.5)
    x, y, w, h = truth["bbox"]
    # Twice the pad's size around it: the pad is still inside the searched region, its outline fits the
    # box with IoU ~0.25.
    wide = _core.Box(x - 0.5 * w, y - 0.5 * h, 2 * w, 2 * h)
    obs = _core.detect_corners_sharp(img, wide, cam, pad)
    assert not obs.found and "box" in obs.reason
    opt = _core.SharpOptions()
    opt.min_box_iou = 0.0
    opt.roi_scale = 1.0
    obs = _core.detect_corners_sharp(img, wide, cam, pad, opt)
    assert obs.found, obs.reason
    assert point_error(obs, truth) < 0.6
    pose = _core.estimate_pose_sharp(obs, cam, pad)
    assert pose.ok and 0 < pose.reprojection_rms_px < 0.5
    tight = _core.estimate_pose_sharp(obs, cam, pad, None, _core.PoseOptions(), 0.25 * pose.reprojection_rms_px)
    assert not tight.ok and "reprojection" in tight.reason
    with pytest.raises(ValueError):
        _core.estimate_pose_sharp(obs, cam, pad, None, _core.PoseOptions(), 0.0)
