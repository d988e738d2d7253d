"""Corner-stage cases the accuracy suites do not reach: a box much larger than the pad (a tracker's box
grown for fast motion) and a pad running off the image edge."""
import numpy as np
import pytest

import padpose as pp
from padpose.sim.render import Ground, pad_truth, pose_from_attitude, render_frame


@pytest.fixture(scope="module")
def pad():
    return pp.pad_preset("paper")


# (height, x, y, yaw, pitch, roll, box growth, seed). The first case is one where the outline search at
# the shrink factor the box asks for finds only quadrants: the corner stage must retry finer.
LOOSE = [(2.805136589277515, 0.061094068655139, -0.1274306386824026, 2.2398534456793633, -0.03366512141950934,
          -0.0011784968430366052, 1.6929443349302418, 29),
         (2.4, 0.05, -0.03, 0.5, 0.03, -0.02, 1.55, 8), (3.5, 0.05, -0.03, 0.5, 0.03, -0.02, 1.8, 8),
         (6.0, 0.05, -0.03, 0.5, 0.03, -0.02, 2.0, 8)]


@pytest.mark.parametrize("height, x, y, yaw, pitch, roll, grow, seed", LOOSE)
def test_loose_box_still_gives_the_true_outline(camera, pad, height, x, y, yaw, pitch, roll, grow, seed):
    R, C = pose_from_attitude(height, x, y, yaw, pitch, roll)
    img, truth = render_frame(camera, pad, R, C, ground=Ground("procedural", seed=seed), supersample=2, seed=seed,
                              noise_sigma=1.0)
    x, y, w, h = truth["bbox"]
    cx, cy = x + w / 2, y + h / 2
    W, H = w * grow, h * grow
    box = pp.Box(max(0.0, cx - W / 2), max(0.0, cy - H / 2), min(W, camera.width - max(0.0, cx - W / 2)),
                 min(H, camera.height - max(0.0, cy - H / 2)))
    obs = pp.detect_corners(img, box, camera, pad, pp.CornerOptions())
    assert obs.found, obs.reason
    err = np.linalg.norm(np.asarray(obs.corners) - np.asarray(truth["corners_px"]), axis=1)
    assert err.max() < 0.5, err


def test_pad_off_the_image_edge_is_not_found(camera, pad):
    # The pad's right third lies beyond the image: no corner there can be measured.
    R, C = pose_from_attitude(4.0, -2.4, 0.0, 0.0)
    img, truth = render_frame(camera, pad, R, C, ground=Ground("procedural", seed=9), supersample=2, seed=9)
    tc = np.asarray(pad_truth(camera, pad, R, C)["corners_px"])
    assert tc[:, 0].max() > camera.width + 20  # the setup: corners beyond the right edge
    x0, y0 = tc.min(axis=0)
    box = pp.Box(max(0.0, x0), max(0.0, y0), camera.width - max(0.0, x0) - 1, min(camera.height - 1, tc[:, 1].max()) - max(0.0, y0))
    obs = pp.detect_corners(img, box, camera, pad, pp.CornerOptions())
    if obs.found:  # whatever it reports must then be on the image and near the truth, never extrapolated
        c = np.asarray(obs.corners)
        assert (c[:, 0] <= camera.width - 0.5).all()
        err = np.linalg.norm(c - tc, axis=1)
        assert err.max() < 1.0, (err, obs.reason)
    else:
        assert obs.reason


def test_point_sigmas_follow_the_line_fits(camera, pad):
    """PadObservation.point_sigma_px (the two lines' error model) and point_fit_sigma_px (their fits' spread
    alone): one per point, from the two lines that meet there. A corner sits at the end of its sides
    (extrapolated), the centre in the middle of both inner lines; on JPEG frames the red and blue corners
    (colour edges on the ground: 0.17 px off on these frames where the white and black ones are 0.05 px off)
    get the larger sigmas. The error model only adds to a fit's spread. The pose of an observation weighs the
    points by point_fit_sigma_px."""
    rng = np.random.default_rng(2)
    sig, fit, err = [], [], []
    for k in range(12):
        R, C = pose_from_attitude(rng.uniform(14, 20), rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi),
                                  *np.deg2rad(rng.uniform(-10, 10, 2)))
        img, truth = render_frame(camera, pad, R, C, ground=Ground("procedural", seed=50 + k), supersample=3, seed=k,
                                  blur_sigma=0.5, noise_sigma=1.5, jpeg_quality=85)
        x, y, w, h = truth["bbox"]
        obs = pp.detect_corners(img, pp.Box(x - 0.05 * w, y - 0.05 * h, 1.1 * w, 1.1 * h), camera, pad)
        assert obs.found and len(obs.points) == 9, obs.reason
        s_, f_ = np.asarray(obs.point_sigma_px), np.asarray(obs.point_fit_sigma_px)
        assert s_.shape == f_.shape == (9,) and np.all(f_ > 0) and np.all(np.isfinite(s_))
        assert obs.sigma_calibrated and np.all(f_ <= s_)
        sig.append(s_)
        fit.append(f_)
        err.append(np.linalg.norm(np.asarray(obs.points) - np.asarray(truth["points_px"]), axis=1))
        model = np.asarray(pad.points())[np.asarray(obs.point_ids)]
        pe, by_fit = (pp.estimate_pose(obs, camera, pad),
                      pp.estimate_pose(np.asarray(obs.points), model, camera, None, pp.PoseOptions(), list(f_)))
        assert pe.ok and np.array_equal(np.asarray(pe.position_m), np.asarray(by_fit.position_m))
    sig, fit, err = np.mean(sig, 0), np.mean(fit, 0), np.mean(err, 0)
    print("point sigma px", np.round(sig, 3), "fit spread px", np.round(fit, 3), "error px", np.round(err, 3))
    for s_ in (sig, fit):
        assert s_[4] < s_[:4].min()  # the centre, against every corner
        assert s_[:2].mean() > 1.2 * s_[2:4].mean()  # red/blue corners against white/black ones
    assert err[:2].mean() > 1.2 * err[2:4].mean()  # ... as their errors are


def test_point_covariance_shares_the_lines(camera, pad):
    """PadObservation.point_cov_px: the nine points' joint covariance (18 x 18, px^2) from the lines they are built
    on. Symmetric and positive semi-definite; each point's 2 x 2 block has point_sigma_px's variance (within the
    lens's local Jacobian, 6 %); points that share a line are correlated (a corner and the midpoint of its side,
    the centre and a midpoint on the same inner line) by CornerOptions.line_error_shared of what the lines give,
    and points that share none are not (a corner and the opposite side's midpoint, two opposite corners). The pose
    of the observation is the sandwich under that matrix (estimate_pose's noise_cov_px)."""
    rng = np.random.default_rng(2)
    o0, o1 = pp.CornerOptions(), pp.CornerOptions()
    o0.line_error_shared, o1.line_error_shared = 0.0, 1.0
    for k in range(4):
        R, C = pose_from_attitude(rng.uniform(14, 20), rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi),
                                  *np.deg2rad(rng.uniform(-10, 10, 2)))
        img, truth = render_frame(camera, pad, R, C, ground=Ground("procedural", seed=50 + k), supersample=3, seed=k,
                                  blur_sigma=0.5, noise_sigma=1.5, jpeg_quality=85)
        x, y, w, h = truth["bbox"]
        box = pp.Box(x - 0.05 * w, y - 0.05 * h, 1.1 * w, 1.1 * h)
        obs = pp.detect_corners(img, box, camera, pad)
        assert obs.found and list(obs.point_ids) == list(range(9)), obs.reason
        cov, s_ = np.asarray(obs.point_cov_px), np.asarray(obs.point_sigma_px)
        assert cov.shape == (18, 18) and np.array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > -1e-12 * np.abs(cov).max()
        ratio = np.diag(cov).reshape(9, 2).mean(1) / s_ ** 2
        assert np.all(np.abs(ratio - 1) < 0.06), ratio

        def block(c, i, j):
            return np.linalg.norm(c[2 * i:2 * i + 2, 2 * j:2 * j + 2])

        full = np.asarray(pp.detect_corners(img, box, camera, pad, o1).point_cov_px)
        none = np.asarray(pp.detect_corners(img, box, camera, pad, o0).point_cov_px)
        for i, j in ((0, 5), (0, 1), (4, 5), (4, 6)):  # TL-top midpoint, TL-TR (the top side), centre-midpoints
            assert block(full, i, j) > 0.05 * block(full, i, i)
            assert block(cov, i, j) == pytest.approx(pp.CornerOptions().line_error_shared * block(full, i, j), rel=1e-9)
            assert block(none, i, j) == 0
        for i, j in ((0, 7), (0, 2), (1, 3)):  # TL-bottom midpoint, opposite corners: no line in common
            assert block(full, i, j) == 0
        model = np.asarray(pad.points())[np.asarray(obs.point_ids)]
        pe = pp.estimate_pose(obs, camera, pad)
        by_cov = pp.estimate_pose(np.asarray(obs.points), model, camera, None, pp.PoseOptions(), list(obs.point_fit_sigma_px),
                                  noise_cov_px=cov)
        assert pe.ok and np.allclose(np.asarray(pe.t_cov), np.asarray(by_cov.t_cov), rtol=1e-9, atol=0)


def test_edges_on_luma_survive_jpeg_colour_subsampling(camera, pad):
    """JPEG (and the camera's YUV) carry colour at half resolution: upsampled, a colour edge ramps over
    about 4 px, and a plateau read 2-2.5 px from it moves the edge with its phase on the colour grid (up
    to 0.18 px in 1-D). The outer corners of the red and blue quadrants (TL, TR: colour edges against the
    ground) show it on JPEG-90 frames. The default reads the colour differences' plateaus 4.5 px out
    (at most an eighth of the box) and weighs them by half against luma. Measured: 0.093 px, against 0.102
    reading them 2.5 px out and 0.112 at full weight (the colour's own curve, which the edge locator now
    takes back, was most of what the 4.5 px reach used to win)."""
    rng = np.random.default_rng(1)
    opts = {}
    for name, w, reach in (("default", None, None), ("narrow", None, 2.5), ("plain", 1.0, None)):
        opts[name] = pp.CornerOptions()
        if w is not None:
            opts[name].edge_chroma_weight = w
        if reach is not None:
            opts[name].edge_chroma_reach_px = reach
    assert pp.CornerOptions().edge_chroma_weight == 0.5 and pp.CornerOptions().edge_chroma_reach_px == 4.5
    errs = {k: [] for k in opts}
    for k in range(12):
        R, C = pose_from_attitude(rng.uniform(14, 20), rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi),
                                  *np.deg2rad(rng.uniform(-10, 10, 2)))
        img, truth = render_frame(camera, pad, R, C, ground=Ground("procedural", seed=k), supersample=3, seed=k,
                                  blur_sigma=0.5, jpeg_quality=90)
        x, y, w, h = truth["bbox"]
        box = pp.Box(x - 0.05 * w, y - 0.05 * h, 1.1 * w, 1.1 * h)
        for name, opt in opts.items():
            obs = pp.detect_corners(img, box, camera, pad, opt)
            assert obs.found and obs.labelled, obs.reason
            e = np.linalg.norm(np.asarray(obs.corners) - np.asarray(truth["corners_px"]), axis=1)
            errs[name].append(e[:2])  # TL (red), TR (blue)
    m = {k: float(np.mean(v)) for k, v in errs.items()}
    print("TL/TR corner error, JPEG 90: " + ", ".join(f"{k} {v:.3f} px" for k, v in m.items()))
    assert m["default"] < 0.1, m
    assert m["default"] < m["narrow"], m
    assert m["default"] < 0.95 * m["plain"], m
    for field, v in (("edge_chroma_weight", -1.0), ("edge_chroma_reach_px", 1.0), ("edge_chroma_reach_px", float("nan"))):
        bad = pp.CornerOptions()
        setattr(bad, field, v)
        with pytest.raises(ValueError, match=field):
            pp.detect_corners(img, box, camera, pad, bad)


def test_oblique_views_from_a_gimbal_are_found(camera, pad):
    """A gimbal camera looking 50-60 deg off straight down (the gimbal scenario's start) foreshortens the pad by
    cos(tilt), past the 1.6x the apparent aspect may differ from the pad's: the outline's own perspective (its
    homography) must give the aspect back. Plane renders through the Pi camera's sensor chain, 12 m up, the
    pad at the view's centre, any heading; the truth box. Found on every frame where the pad is in view, the
    pose within 0.2 % of the distance at the median and 1.25 % at worst."""
    from padpose.pipeline import estimate_frame
    from padpose.sim.plane import PlaneCamera, PlaneScene

    pc = PlaneCamera(camera, PlaneScene(pad, Ground("procedural", seed=8), seed=8))
    n, errs = 0, []
    for tilt in (50, 55, 60):
        for yaw_deg in range(0, 180, 20):
            off = 12.0 * np.tan(np.radians(tilt))
            R, C = pose_from_attitude(12.0, -off, 0.0, np.radians(yaw_deg), np.radians(tilt), 0.0)
            img, truth = pc.capture(R, C, seed=yaw_deg)
            if not truth["visible"]:
                continue
            n += 1
            r = estimate_frame(img, truth["bbox"], camera, pad)
            assert r.found, f"tilt {tilt}, yaw {yaw_deg}: {r.reason}"
            tt = np.asarray(truth["t_cam_pad"])
            errs.append(float(np.linalg.norm(np.asarray(r.pose.t_cam_pad) - tt) / np.linalg.norm(tt)))
    assert n >= 12
    # Measured: median 0.09 %, worst 1.12 % (tilt 60 deg, yaw 80 deg: a 25 px pad 24 m away, whose tilt no attitude
    # fixes; the mirror view at yaw 100 deg 0.09 %).
    assert float(np.median(errs)) <= 0.002, f"median position error {np.median(errs):.2%} of the distance"
    assert max(errs) <= 0.0125, f"worst position error {max(errs):.2%} of the distance"
