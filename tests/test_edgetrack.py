"""The edge tracker (``_core.track_edges``, ``padpose.pipeline.track_frame``): the pad's pose from its edges
near a predicted pose, also when the pad overfills the view (issue 13: tracked down to <= 1 m of camera height).

Frames are ``padpose.sim.plane`` renders (what the closed loop against ArduPilot sees) through the Pi camera's
physically ordered sensor chain with issue 14's randomised ranges (PSF, motion blur up to 4 px, noise,
demosaic, sRGB, 4:2:0, JPEG 70-95). Each frame: any yaw, roll and pitch within 15 deg, the autopilot's attitude
with 0.5 deg of noise, the rangefinder's distance along the body's down axis with 2 % of noise, and a prior
moved off the truth as one frame of a landing at 20 fps moves it (2 cm and 2 deg, 1-sigma per axis).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from padpose import _core
from padpose.gates import GateOptions, pad_size_px, pose_gates
from padpose.pipeline import FrameResult, estimate_frame, track_frame
from padpose.sim.plane import PlaneCamera, PlaneScene
from padpose.sim.render import DEFAULT_MOUNT, Ground, pose_from_attitude, project_points
from padpose.sim.sensor import sample_model

CAM = _core.camera_preset("rpi_v2_640x480")
PAD = _core.pad_preset("paper")


@pytest.fixture(scope="module")
def scenes():
    return [PlaneCamera(CAM, PlaneScene(PAD, Ground("procedural", seed=s), seed=s)) for s in (11, 12)]


def true_range(R_pad_cam, C):
    """What a rangefinder along the body's down axis (default mount) reads: the distance to the ground plane."""
    down = np.asarray(R_pad_cam) @ (DEFAULT_MOUNT.T @ np.array([0.0, 0.0, 1.0]))
    return float(-C[2] / down[2])


def landing_frames(scenes, n, heights, seed, *, lateral=(0.05, 0.05), tilt_deg=15.0, prior_m=0.02, prior_deg=2.0):
    """n frames over the height range: the image, its truth, and what the tracker gets (prior, attitude, range)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        h = float(heights[0] + (heights[1] - heights[0]) * (k + rng.uniform()) / n)
        yaw = rng.uniform(-math.pi, math.pi)
        roll, pitch = np.radians(rng.uniform(-tilt_deg, tilt_deg, 2))
        x, y = rng.uniform(-1, 1, 2) * (lateral[0] + lateral[1] * h)
        R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
        img, truth = scenes[k % len(scenes)].capture(R, C, seed=int(rng.integers(1 << 31)), sensor=sample_model(rng))
        dC = rng.normal(0, prior_m, 3)
        da = np.radians(rng.normal(0, prior_deg, 3))
        Rp, Cp = pose_from_attitude(h + dC[2], x + dC[0], y + dC[1], yaw + da[2], pitch + da[1], roll + da[0])
        att = _core.Attitude(roll + math.radians(rng.normal(0, 0.5)), pitch + math.radians(rng.normal(0, 0.5)), 0.0)
        r = true_range(R, C) * (1 + 0.02 * rng.normal())
        out.append(dict(img=img, h=h, R=R, C=C, t=np.asarray(truth["t_cam_pad"]), truth=truth,
                        prior=(Rp.T, -Rp.T @ Cp), att=att, range=(r, 0.02 * r)))
    return out


def errors(res, f):
    """Lateral error (pad centre in the camera frame, x and y) and height error, as fractions of the height."""
    t = np.asarray(res.pose.t_cam_pad)
    return float(np.hypot(*(t[:2] - f["t"][:2])) / f["h"]), float(abs(t[2] - f["t"][2]) / f["t"][2])


def outer_side_in_view(f):
    """Whether any part of the pad's outer sides is in the image (the truth, densely sampled)."""
    W, H = PAD.width_m / 2, PAD.height_m / 2
    s = np.linspace(-1, 1, 801)
    pts = np.concatenate([np.c_[s * W, np.full_like(s, H)], np.c_[s * W, np.full_like(s, -H)],
                          np.c_[np.full_like(s, W), s * H], np.c_[np.full_like(s, -W), s * H]])
    px = project_points(CAM, f["R"], f["C"], np.c_[pts, np.zeros(len(pts))])
    ok = np.isfinite(px).all(axis=1)
    px = px[ok]
    return bool(((px[:, 0] >= 0) & (px[:, 0] <= CAM.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= CAM.height - 1)).any())


def test_low_altitude_pad_overfilling_the_view(scenes):
    """0.5-1.6 m, where the corner stage has no outline: found >= 95 % at 0.6-1.6 m, lateral <= 2 % and height
    <= 3 % of the height in median, and the covariance is honest (errors within 3 sigma)."""
    frames = landing_frames(scenes, 48, (0.5, 1.6), seed=1)
    found, lat, hz, zmax, whole = [], [], [], [], 0
    for f in frames:
        res = track_frame(f["img"], CAM, PAD, f["prior"], f["att"], f["range"])
        whole += bool(f["truth"]["visible"])
        if f["h"] >= 0.6:
            found.append(res.found)
        if res.found:
            e = errors(res, f)
            lat.append(e[0])
            hz.append(e[1])
            sd = np.sqrt(np.diag(np.asarray(res.pose.t_cov)))
            zmax.append(float(np.max(np.abs(np.asarray(res.pose.t_cam_pad) - f["t"]) / sd)))
            assert res.pose.attitude_used and res.observation.range_used
    assert whole <= len(frames) // 10  # the corner stage, which needs the whole pad, could not measure these frames
    rate = float(np.mean(found))
    assert rate >= 0.95, f"found {rate:.1%} at 0.6-1.6 m"
    assert np.median(lat) <= 0.02, f"lateral median {np.median(lat):.2%}"
    assert np.median(hz) <= 0.03, f"height median {np.median(hz):.2%}"
    assert max(lat) <= 0.06 and max(hz) <= 0.08, f"worst lateral {max(lat):.2%}, height {max(hz):.2%}"
    assert np.mean(np.asarray(zmax) <= 3.0) >= 0.9, f"errors within 3 sigma on all axes: {np.mean(np.asarray(zmax) <= 3):.0%}"


def test_whole_pad_in_view_agrees_with_the_corner_stage(scenes):
    """2-4 m, where the corner stage measures the whole pad: the tracker meets the same bounds, and its pose
    agrees with estimate_frame's on the same frame."""
    frames = [f for f in landing_frames(scenes, 28, (2.0, 4.0), seed=2, lateral=(0.0, 0.1)) if f["truth"]["visible"]]
    assert len(frames) >= 10  # the rest tilt part of the pad out of view
    lat, hz, lat_c, hz_c, diff = [], [], [], [], []
    n_found = 0
    for f in frames:
        res = track_frame(f["img"], CAM, PAD, f["prior"], f["att"], f["range"])
        ref = estimate_frame(f["img"], f["truth"]["bbox"], CAM, PAD, f["att"])
        assert ref.found, ref.reason
        lat_c.append(errors(ref, f)[0])
        hz_c.append(errors(ref, f)[1])
        n_found += res.found
        if res.found:
            lat.append(errors(res, f)[0])
            hz.append(errors(res, f)[1])
            diff.append(float(np.linalg.norm(np.asarray(res.pose.t_cam_pad) - np.asarray(ref.pose.t_cam_pad)) / f["h"]))
            assert min(res.observation.edge_points) >= 6  # all six edges seen
    assert n_found == len(frames)
    assert np.median(lat) <= 0.02 and np.median(hz) <= 0.03, (np.median(lat), np.median(hz))
    # As close to the truth as the corner stage, within half a percent of the height in median.
    assert np.median(lat) <= np.median(lat_c) + 0.005 and np.median(hz) <= np.median(hz_c) + 0.005
    assert np.median(diff) <= 0.01, f"median difference from estimate_frame {np.median(diff):.2%} of the height"


def test_without_range_no_outer_side_is_refused(scenes):
    """Near the centre at 0.5-0.65 m only the inner lines are in view: they do not fix the distance. With the range
    the frame is tracked; without it, refused for that reason."""
    frames = [f for f in landing_frames(scenes, 12, (0.5, 0.65), seed=3, lateral=(0.02, 0.0), tilt_deg=4.0)
              if not outer_side_in_view(f)]
    assert len(frames) >= 8
    for f in frames:
        with_range = track_frame(f["img"], CAM, PAD, f["prior"], f["att"], f["range"])
        assert with_range.found, with_range.reason
        assert max(errors(with_range, f)) <= 0.06
        without = track_frame(f["img"], CAM, PAD, f["prior"], f["att"])
        assert not without.found
        assert "no outer side" in without.reason and "no range" in without.reason


def test_held_down_to_the_ground_with_a_coarse_range(scenes):
    """0.2-0.5 m (the last metre of a landing; the camera rests 0.09 m up on SITL's copter), only the inner lines
    in view and the flight loop's range sigma (6 cm, padpose.loop.range_reading: 12-30 % of the distance): the
    distance is the range's, but the pad centre across the line of sight is fixed by the lines. Found >= 90 %,
    lateral median <= 1 % of the height, and the reported distance sigma is the range's, not the lines'."""
    from padpose.loop import range_reading

    frames = [f for f in landing_frames(scenes, 16, (0.2, 0.5), seed=5, lateral=(0.02, 0.0), tilt_deg=4.0)
              if not outer_side_in_view(f)]
    assert len(frames) >= 12
    found, lat = 0, []
    for f in frames:
        d, sd = range_reading(f["range"][0])
        assert sd >= 0.06
        res = track_frame(f["img"], CAM, PAD, f["prior"], f["att"], (d, sd))
        if not res.found:
            continue
        found += 1
        lat.append(errors(res, f)[0])
        u = np.asarray(res.pose.t_cam_pad) / np.linalg.norm(res.pose.t_cam_pad)
        s_along = float(np.sqrt(u @ np.asarray(res.pose.t_cov) @ u))
        assert 0.5 * sd <= s_along <= 1.5 * sd, (s_along, sd)
    assert found >= 0.9 * len(frames), f"found {found} of {len(frames)}"
    assert np.median(lat) <= 0.01, f"lateral median {np.median(lat):.2%} of the height"


def test_outer_sides_fix_the_distance_without_range(scenes):
    """At 1.2-1.6 m parts of the outer sides are in view: the edges alone fix the height (no range given)."""
    frames = landing_frames(scenes, 12, (1.2, 1.6), seed=4)
    hz = []
    for f in frames:
        res = track_frame(f["img"], CAM, PAD, f["prior"], f["att"])
        if res.found:
            assert not res.observation.range_used
            assert max(res.observation.edge_points[:4]) >= 6
            hz.append(errors(res, f)[1])
    assert len(hz) >= 0.9 * len(frames)
    assert np.median(hz) <= 0.03, f"height median {np.median(hz):.2%}"


def test_grey_frames(scenes):
    """A grey camera: the quadrants are told apart by their luma alone."""
    frames = landing_frames(scenes, 10, (0.6, 3.0), seed=8)
    lat, hz = [], []
    for f in frames:
        grey = np.ascontiguousarray(_core.to_gray(f["img"]))
        assert grey.ndim == 2
        res = track_frame(grey, CAM, PAD, f["prior"], f["att"], f["range"])
        assert res.found, res.reason
        lat.append(errors(res, f)[0])
        hz.append(errors(res, f)[1])
    assert np.median(lat) <= 0.02 and np.median(hz) <= 0.03, (np.median(lat), np.median(hz))


def test_refuses_pad_free_frames_and_far_priors(scenes):
    """It must not lock on ground texture: bare ground where the prior puts the pad, and priors turned by a
    quadrant or half a turn, or moved by half the pad or 30 % of the height, are refused on every frame. A prior
    that is found from farther off (here: 1.5x the height) is found at the truth."""
    bare = PlaneCamera(CAM, PlaneScene(PAD, Ground("procedural", seed=13), seed=13, draw_pad=False))
    frames = landing_frames(scenes, 14, (0.5, 4.0), seed=5)
    for k, f in enumerate(frames):
        h, R, C = f["h"], f["R"], f["C"]
        img_bare, _ = bare.capture(R, C, seed=k)
        res = track_frame(img_bare, CAM, PAD, (R.T, -R.T @ C), f["att"], f["range"])
        assert not res.found, f"pad-free frame at {h:.2f} m found"
        def turned(a):  # the pad turned about its centre under the camera (its centre stays where it is seen)
            Rz = np.asarray(_core.rotation_zyx(a, 0.0, 0.0))
            return Rz.T @ R, Rz.T @ C

        far = {
            "turned 90 deg": turned(math.pi / 2),
            "turned 180 deg": turned(math.pi),
            "moved half the pad": (R, C + [0.71 * math.cos(k), 0.71 * math.sin(k), 0]),
            "moved 30 % of the height": (R, C + [0.3 * h * math.cos(k), 0.3 * h * math.sin(k), 0]),
        }
        for name, (Rp, Cp) in far.items():
            Rp = np.asarray(Rp)
            res = track_frame(f["img"], CAM, PAD, (Rp.T, -Rp.T @ Cp), f["att"], f["range"])
            assert not res.found, f"prior {name} at {h:.2f} m found"
        Cp = C * [1, 1, 1.5]
        res = track_frame(f["img"], CAM, PAD, (R.T, -R.T @ Cp), f["att"], f["range"])
        if res.found:
            assert max(errors(res, f)) <= 0.03


def test_the_result_feeds_the_gates_and_the_tracker(scenes):
    """track_frame's FrameResult is what estimate_frame's is to the flight loop: corners for pad_size_px and the
    tracker (outside the image too), a reprojection RMS, a pose the gates pass, the CLI's JSON."""
    from padpose.tracker import Tracker

    f = landing_frames(scenes, 1, (0.9, 0.9), seed=6)[0]
    res = track_frame(f["img"], CAM, PAD, f["prior"], f["att"], f["range"])
    assert isinstance(res, FrameResult) and res.found
    corners = np.asarray(res.observation.corners)
    truth = project_points(CAM, f["R"], f["C"], np.asarray(PAD.corners()))
    ok = np.isfinite(truth).all(axis=1)
    assert np.all(np.hypot(*(corners[ok] - truth[ok]).T) <= 0.05 * pad_size_px(res))
    assert pad_size_px(res) >= 300  # the pad is larger than the view at 0.9 m
    assert pose_gates(res, GateOptions()) == []
    assert res.ms["track"] > 0 and len(res.bbox) == 4
    x, y, w, h = res.bbox
    assert 0 <= x and 0 <= y and x + w <= CAM.width - 1 and y + h <= CAM.height - 1
    tracker = Tracker(detector=None)
    assert tracker.update(res)
    js = res.to_json("f.png")
    assert js["found"] and len(js["corners_px"]) == 4 and js["n_points"] == res.pose.n_points
    # The next frame tracks from this one's pose (a FrameResult or its PoseEstimate as the prior).
    again = track_frame(f["img"], CAM, PAD, res, f["att"], f["range"])
    assert again.found and np.allclose(again.pose.t_cam_pad, res.pose.t_cam_pad, atol=1e-3)
    assert track_frame(f["img"], CAM, PAD, res.pose, f["att"], f["range"][0]).found


def test_bad_input_raises_value_error(scenes):
    f = landing_frames(scenes, 1, (1.0, 1.0), seed=7)[0]
    img, prior, att = f["img"], f["prior"], f["att"]
    bad_priors = [None, "pose", (np.eye(3),), (np.eye(3) * 2, [0, 0, 1]), (np.eye(3), [0, np.nan, 1]),
                  FrameResult(False, "no pad")]
    for p in bad_priors:
        with pytest.raises(ValueError):
            track_frame(img, CAM, PAD, p, att, f["range"])
    for r in (-1.0, 0.0, float("nan"), (1.0, 0.0), (1.0, 2.0, 3.0), "far"):
        with pytest.raises(ValueError):
            track_frame(img, CAM, PAD, prior, att, r)
    for im in (img.astype(np.float32), img[:240], img[..., :2].copy(), np.zeros((0, 0, 3), np.uint8)):
        with pytest.raises(ValueError):
            track_frame(im, CAM, PAD, prior, att, f["range"])
    plain = _core.pad_preset("paper")
    plain.quadrants = []
    with pytest.raises(ValueError):
        track_frame(img, CAM, plain, prior, att, f["range"])
    opt = _core.EdgeTrackOptions()
    opt.rounds = 100
    with pytest.raises(ValueError):
        track_frame(img, CAM, PAD, prior, att, f["range"], options=opt)
