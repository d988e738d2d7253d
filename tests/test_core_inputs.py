"""Bad input gives a clear ValueError (C++ std::invalid_argument), never a crash; "no pad" is found=False."""
import numpy as np
import pytest

import padpose as pp
from padcases import assert_pad_files_refused
from padpose.pipeline import estimate_frame


@pytest.fixture
def pad():
    return pp.pad_preset("paper")


def grey_frame():
    return np.full((480, 640, 3), 120, np.uint8)


@pytest.mark.parametrize("img, msg", [
    (np.zeros((480, 640, 3), np.float32), "uint8"),
    (np.zeros((480, 640, 4), np.uint8), "channels"),
    (np.zeros((0, 640, 3), np.uint8), "empty"),
    (np.zeros((480, 640, 3, 1), np.uint8), "dimensions"),
    (np.zeros((480, 1280, 3), np.uint8)[:, ::2], "C-contiguous"),
    ("not an image", "numpy array"),
])
def test_bad_images_raise_value_error(img, msg, camera, pad):
    with pytest.raises(ValueError, match=msg):
        pp.detect_corners(img, pp.Box(10, 10, 50, 50), camera, pad, pp.CornerOptions())


def test_box_outside_image_raises(camera, pad):
    with pytest.raises(ValueError, match="outside"):
        pp.detect_corners(grey_frame(), pp.Box(700, 10, 50, 50), camera, pad, pp.CornerOptions())
    with pytest.raises(ValueError, match="positive"):
        pp.detect_corners(grey_frame(), pp.Box(10, 10, -5, 50), camera, pad, pp.CornerOptions())


def test_corner_stage_attitude_and_pose_options_are_checked(camera, pad):
    box = pp.Box(200, 150, 120, 100)
    assert not pp.detect_corners(grey_frame(), box, camera, pad, attitude=pp.Attitude(0.05, -0.02, 0.0)).found
    with pytest.raises(ValueError, match="corners: attitude must be finite"):
        pp.detect_corners(grey_frame(), box, camera, pad, attitude=pp.Attitude(0.0, 2.0, 0.0))
    with pytest.raises(ValueError, match="corners: attitude must be finite"):
        pp.detect_corners(grey_frame(), box, camera, pad, attitude=pp.Attitude(float("nan"), 0.0, 0.0))
    bad = pp.PoseOptions()
    bad.R_body_cam = np.diag([2.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="corners: R_body_cam must be a rotation"):
        pp.detect_corners(grey_frame(), box, camera, pad, attitude=pp.Attitude(0.0, 0.0), pose_options=bad)
    with pytest.raises(TypeError, match="attitude must be an Attitude"):
        pp.detect_corners(grey_frame(), box, camera, pad, attitude=(0.0, 0.1, 0.0))
    opt = pp.CornerOptions()
    opt.attitude_yaw_steps = 91
    with pytest.raises(ValueError, match="attitude_yaw_steps"):
        pp.detect_corners(grey_frame(), box, camera, pad, opt)


def test_no_pad_is_not_found_with_reason(camera, pad):
    res = estimate_frame(grey_frame(), [200, 150, 120, 100], camera, pad)
    assert res.found is False
    assert res.reason
    assert res.to_json("x")["found"] is False


def test_non_finite_intrinsics_raise(pad):
    cam = pp.camera_preset("rpi_v2_640x480")
    cam.fx = float("nan")
    with pytest.raises(ValueError, match="finite"):
        pp.detect_corners(grey_frame(), pp.Box(10, 10, 50, 50), cam, pad, pp.CornerOptions())
    with pytest.raises(ValueError, match="positive"):
        pp.Camera(-1, 500, 320, 240, [0, 0, 0, 0, 0], 640, 480)


def test_pose_needs_four_finite_points(camera, pad):
    model = np.asarray(pad.points())
    with pytest.raises(ValueError, match="at least 4"):
        pp.estimate_pose(np.zeros((3, 2)), model[:3], camera)
    bad = np.full((9, 2), np.nan)
    with pytest.raises(ValueError, match="finite"):
        pp.estimate_pose(bad, model, camera)
    with pytest.raises(ValueError, match="N x 2"):
        pp.estimate_pose(np.zeros((9, 3)), model, camera)


def test_pose_noise_sigmas_are_checked(camera, pad):
    """noise_sigma_px (the points' absolute 1-sigmas, for the covariance): one positive finite value a point."""
    model = np.asarray(pad.points())
    px = model[:, :2] * 50 + 300
    for bad, msg in (([0.3] * 8, "one value per point"), ([0.3] * 8 + [-1.0], "positive"),
                     ([0.3] * 8 + [float("nan")], "positive"), ([0.3] * 8 + [1e4], "at most 1000")):
        with pytest.raises(ValueError, match=msg):
            pp.estimate_pose(px, model, camera, noise_sigma_px=bad)
    pe = pp.estimate_pose(px, model, camera, point_sigma_px=[0.1] * 9, noise_sigma_px=[0.3] * 9)
    assert np.all(np.isfinite(pe.t_cov)) and np.all(np.isfinite(pe.R_cov))


def test_pose_noise_covariance_is_checked(camera, pad):
    """noise_cov_px (the points' joint covariance, px^2): 2N x 2N, finite, symmetric, positive semi-definite, every
    point with some variance, and not together with noise_sigma_px."""
    model = np.asarray(pad.points())
    px = model[:, :2] * 50 + 300
    good = np.eye(18) * 0.09
    asym, indef, zero, nan = good.copy(), good.copy(), good.copy(), good.copy()
    asym[0, 1] = 0.05
    indef[0, 1] = indef[1, 0] = 0.5
    zero[0, 0] = zero[1, 1] = 0.0
    nan[3, 3] = float("nan")
    for bad, msg in ((np.eye(16), "2N x 2N"), (np.ones((18, 17)), "2N x 2N"), ("x", "2N x 2N"), (asym, "symmetric"),
                     (indef, "positive semi-definite"), (zero, "variances must be positive"), (nan, "finite")):
        with pytest.raises(ValueError, match=msg):
            pp.estimate_pose(px, model, camera, noise_cov_px=bad)
    with pytest.raises(ValueError, match="not both"):
        pp.estimate_pose(px, model, camera, noise_sigma_px=[0.3] * 9, noise_cov_px=good)
    pe = pp.estimate_pose(px, model, camera, point_sigma_px=[0.1] * 9, noise_cov_px=good)
    ref = pp.estimate_pose(px, model, camera, point_sigma_px=[0.1] * 9, noise_sigma_px=[0.3] * 9)
    assert np.allclose(pe.t_cov, ref.t_cov, rtol=1e-9) and np.allclose(pe.R_cov, ref.R_cov, rtol=1e-9)


def test_pad_file_errors(tmp_path):
    f = tmp_path / "pad.yaml"
    assert_pad_files_refused(f, {
        "width_m: 1.0\n": "height_m",
        "width_m: -1\nheight_m: 1\n": "positive",
        "width_m: 1\nheight_m: 1\nquadrants: [red, blue]\n": "four",
    })
    f.write_text("width_m: 0.8\nheight_m: 0.6\nquadrants: [red, blue, white, black]\n")
    p = pp.load_pad(str(f))
    assert (p.width_m, p.height_m) == (0.8, 0.6)


def test_camera_file_errors_and_roundtrip(tmp_path):
    f = tmp_path / "cam.yaml"
    f.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(ValueError, match="camera_matrix"):
        pp.load_camera(str(f))
    f.write_text("this is: [not, opencv")
    with pytest.raises(ValueError):
        pp.load_camera(str(f))
    cam = pp.camera_preset("rpi_v2_640x480")
    pp.save_camera(cam, str(tmp_path / "ok.yaml"))
    back = pp.load_camera(str(tmp_path / "ok.yaml"))
    assert back.fx == 499 and back.fy == 501 and back.dist[0] == pytest.approx(0.17)


def test_real_camera_file_loads(data_dir):
    cam = pp.load_camera(str(data_dir / "helipad-picam" / "camera.yaml"))
    assert cam.width > 0 and cam.fx > 100


def test_corrupt_image_file_is_value_error(tmp_path):
    f = tmp_path / "bad.jpg"
    f.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    with pytest.raises(ValueError, match="corrupt"):
        pp.imread(str(f))


def test_unpickled_and_loaded_uint8_images_are_accepted(camera, pad, tmp_path):
    """An image that went through pickle or np.save/np.load has an equal but distinct uint8 dtype object;
    the core must take it (this was once rejected as "must be uint8, got uint8")."""
    import pickle

    from padpose.sim.render import pad_truth, pose_from_attitude, render_frame

    R, C = pose_from_attitude(6.0, 0.3, -0.2, 0.4)
    img, truth = render_frame(camera, pad, R, C, supersample=2, seed=3)
    np.save(tmp_path / "f.npy", img)
    for other in (pickle.loads(pickle.dumps(img)), np.load(tmp_path / "f.npy"), img.astype(np.dtype("u1"))):
        res = estimate_frame(other, truth["bbox"], camera, pad)
        assert res.found, res.reason
        err = np.linalg.norm(np.asarray(res.observation.corners) - np.asarray(pad_truth(camera, pad, R, C)["corners_px"]), axis=1)
        assert err.mean() < 0.3


# ----------------------------------------------------------------------------- hostile values (issue 15)
@pytest.mark.parametrize("side", [1e6, 1e20, 1e300, 1e308])
def test_a_huge_finite_box_is_value_error(camera, pad, side):
    img = grey_frame()
    with pytest.raises(ValueError, match="times the 640x480 image"):
        pp.detect_corners(img, pp.Box(0, 0, side, side), camera, pad)
    with pytest.raises(ValueError, match="times the 640x480 image"):
        pp.detect_corners_sharp(img, pp.Box(0, 0, side, side), camera, pad)
    with pytest.raises(ValueError, match="times the 640x480 image"):
        estimate_frame(img, [0, 0, side, side], camera, pad)


@pytest.mark.parametrize("field, value, msg", [
    ("dist", [1e300, 0, 0, 0, 0], "k1, k2 and k3"),
    ("fx", 1e-300, "fx and fy"),
    ("cx", 1e300, "principal point"),
    ("cx", 1e308, "principal point"),
    ("cx", -499.0, "principal point"),
    ("dist", [0, 1e20, 0, 0, 0], "k1, k2 and k3"),
    ("cx", 5e6, "principal point"),
    ("dist", [-3.0, 0, 0, 0, 0], "radial distortion"),
])
def test_unreal_intrinsics_are_value_error_for_every_method(camera, pad, field, value, msg):
    cam = pp.camera_preset("rpi_v2_640x480")
    setattr(cam, field, value)
    if field == "fx":
        cam.fy = value
    with pytest.raises(ValueError, match=msg):
        cam.validate()
    img = grey_frame()
    with pytest.raises(ValueError, match=msg):
        pp.detect_corners(img, pp.Box(200, 150, 120, 100), cam, pad)
    with pytest.raises(ValueError, match=msg):
        pp.detect_corners_sharp(img, pp.Box(200, 150, 120, 100), cam, pad)
    with pytest.raises(ValueError, match=msg):
        pp.estimate_pose(np.asarray(pad.points())[:, :2] * 50 + 300, np.asarray(pad.points()), cam)


def test_an_image_of_another_size_than_the_camera_is_refused(camera, pad):
    big = np.full((8000, 8000, 3), 120, np.uint8)
    with pytest.raises(ValueError, match="8000x8000 but the camera is calibrated for 640x480"):
        pp.detect_corners(big, pp.Box(0, 0, 8000, 8000), camera, pad)
    with pytest.raises(ValueError, match="8000x8000"):
        estimate_frame(big, [100, 100, 2000, 2000], camera, pad)


def test_options_that_size_time_or_memory_are_bounded(camera, pad):
    img = grey_frame()
    box = pp.Box(200, 150, 120, 100)
    o = pp.CornerOptions()
    o.refine_iterations = 100000
    with pytest.raises(ValueError, match="refine_iterations must be within 1 and 20"):
        pp.detect_corners(img, box, camera, pad, o)
    for name, bad in (("edge_noise_gain", float("nan")), ("edge_bias_px", -0.1), ("inner_bias_frac", 11.0),
                      ("line_error_shared", 1.5), ("line_error_shared", -0.1), ("edge_bias_len_px", -1.0)):
        o = pp.CornerOptions()
        setattr(o, name, bad)
        with pytest.raises(ValueError, match="line_error_shared within 0 and 1, edge_bias_len_px within 0 and 10000"):
            pp.detect_corners(img, box, camera, pad, o)
    s = pp.SharpOptions()
    s.edge_radius_px = 1e6
    with pytest.raises(ValueError, match="edge_radius_px"):
        pp.detect_corners_sharp(img, box, camera, pad, s)
    with pytest.raises(ValueError, match="at most 256 threads"):
        pp._core.set_num_threads(10**6)
    with pytest.raises(ValueError, match="3 to 100 inner corners"):
        pp._core.board_points(pp._core.BoardOptions(100000, 100000))
    with pytest.raises(ValueError, match="at most 16384"):
        pp._core.letterbox(img, 100000, 100000)
    with pytest.raises(ValueError, match="at most 16384"):
        pp._core.resize(img, 20000, 10)
    po = pp.PoseOptions()
    po.max_iterations = 10**5
    with pytest.raises(ValueError, match="max_iterations"):
        pp.estimate_pose(np.asarray(pad.points())[:, :2] * 50 + 300, np.asarray(pad.points()), camera, options=po)
    pp._core.set_num_threads(pp._core.get_num_threads())  # (a bound, not a change: valid counts still work)


def test_a_camera_file_opencv_cannot_parse_is_one_line(tmp_path):
    f = tmp_path / "cam.yaml"
    for text in ("%YAML:1.0\n---\nimage_width: [1, 2\n", "this is: [not, opencv", "%YAML:1.0\n---\nimage_width: 1e300\n"):
        f.write_text(text)
        with pytest.raises(ValueError) as e:
            pp.load_camera(str(f))
        assert "\n" not in str(e.value) and str(f) in str(e.value)


@pytest.mark.parametrize("text, match", [
    (b"%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows:\x00\x00\x00 3\n   cols: 3\n   dt: d\n   data: [1]\n", "not text"),
    (b"%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 99999999\n   cols: 3\n   dt: d\n   data: [1]\n", "a matrix of rows"),
])
def test_camera_file_that_would_make_the_parser_allocate_gigabytes(tmp_path, text, match):
    """Found by the fuzz target (make sanitize): a NUL inside 'rows:' made OpenCV's parser ask for 48 GB. The
    loader refuses such a file before the parser reads it."""
    f = tmp_path / "cam.yaml"
    f.write_bytes(text)
    with pytest.raises(ValueError, match=match):
        pp.load_camera(str(f))
