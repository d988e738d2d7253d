"""The simulator's truth is exact: a high-contrast pad's radiance lands where the truth says.

A plain white pad on a black ground is rendered through the camera's distortion; along the normal
of the true (distorted) projected edge at many points of each side, the 50 % crossing of the
rendered linear-light radiance must lie on the true edge to within 0.05 px. (The camera's frame of it
is not symmetric about the edge: the tone curve comes after the optics; tests/test_sensor.py.)
"""
import math

import numpy as np
import pytest

import padpose
from padpose import _core
from padpose.sim.composite import composite_radiance, pad_target, render_composite
from padpose.sim.render import (Ground, max_radius2, pad_truth, pose_from_attitude, project_points, render_frame,
                                render_radiance)
from padpose.sim.sensor import SensorModel, srgb_to_linear
from padpose.sim.trajectory import DescentOptions, descent, read_truth, write_descent

BLACK = Ground("photo", photo=np.zeros((4, 4, 3), np.uint8))
LEVEL_IN, LEVEL_OUT = float(srgb_to_linear(235.0)), 0.0  # linear light


def _bilinear(img, u, v):
    h, w = img.shape
    x0 = np.clip(np.floor(u).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(v).astype(int), 0, h - 2)
    fx, fy = u - x0, v - y0
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x0 + 1]) + fy * ((1 - fx) * img[y0 + 1, x0]
                                                                           + fx * img[y0 + 1, x0 + 1]))


def edge_offsets(grey, camera, pad, R, C, n=40):
    """Signed distance (px, + outward) of the 50 % crossing from the true edge, per side: list of arrays."""
    W, H = pad.width_m / 2, pad.height_m / 2
    sides = [((-W, H), (W, H), (0, 1)), ((W, H), (W, -H), (1, 0)), ((W, -H), (-W, -H), (0, -1)),
             ((-W, -H), (-W, H), (-1, 0))]
    out = []
    s = np.linspace(0.1, 0.9, n)
    for a, b, nrm in sides:
        p = np.c_[a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), np.zeros(n)]
        q = p + 1e-4 * np.c_[np.full(n, nrm[0]), np.full(n, nrm[1]), np.zeros(n)]
        e = project_points(camera, R, C, p)
        f = project_points(camera, R, C, q)
        d = f - e
        d /= np.linalg.norm(d, axis=1, keepdims=True)  # outward image normal at the true edge point
        t = np.arange(-3.0, 3.0001, 0.02)
        prof = np.stack([_bilinear(grey, e[:, 0] + k * d[:, 0], e[:, 1] + k * d[:, 1]) for k in t], 1)
        half = 0.5 * (LEVEL_IN + LEVEL_OUT)
        offs = []
        for row in prof:
            below = np.nonzero((row[:-1] >= half) & (row[1:] < half))[0]
            assert below.size, "no crossing along the normal"
            i = below[np.argmin(np.abs(t[below]))]
            offs.append(t[i] + (row[i] - half) / (row[i] - row[i + 1]) * (t[i + 1] - t[i]))
        out.append(np.array(offs))
    return out


@pytest.fixture(scope="module")
def plain_pad():
    return _core.PadModel(1.42, 1.12, [], "plain")


def test_render_frame_edges_land_on_the_truth(plain_pad):
    # A quarter-size camera keeps the full supersampled render cheap; the distortion is the paper's.
    cam = _core.camera_preset("rpi_v2_640x480").scaled(0.25)
    R, C = pose_from_attitude(2.6, 0.3, -0.2, math.radians(27), math.radians(6), math.radians(-4))
    rad, truth = render_radiance(cam, plain_pad, R, C, ground=BLACK, supersample=8, colour_jitter=0.0)
    assert truth["visible"] and rad.dtype == np.float32
    for offs in edge_offsets(rad[..., 1].astype(float), cam, plain_pad, R, C):
        assert abs(offs.mean()) < 0.05, offs.mean()
        assert np.sqrt(np.mean(offs ** 2)) < 0.1
    # The same scene through a camera with a linear response, no CFA, no noise and full colour: the frame's
    # edges are the radiance's.
    linear = SensorModel(blur_sigma_px=0.0, full_well_e=math.inf, read_noise_e=0.0, bayer="none", tone="linear",
                         chroma="444")
    img, _ = render_frame(cam, plain_pad, R, C, ground=BLACK, supersample=8, colour_jitter=0.0, sensor=linear)
    for offs in edge_offsets(img[..., 1].astype(float) / 255.0, cam, plain_pad, R, C):
        assert abs(offs.mean()) < 0.05, offs.mean()


def test_render_frame_takes_a_sensor_or_the_effect_keywords(plain_pad):
    cam = _core.camera_preset("rpi_v2_640x480").scaled(0.25)
    R, C = pose_from_attitude(2.6, 0.3, -0.2, 0.4)
    a, _ = render_frame(cam, plain_pad, R, C, supersample=1, seed=4, blur_sigma=0.5, noise_sigma=2.0)
    b, _ = render_frame(cam, plain_pad, R, C, supersample=1, seed=4, blur_sigma=0.5, noise_sigma=2.0)
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.flags["C_CONTIGUOUS"]
    with pytest.raises(ValueError):
        render_frame(cam, plain_pad, R, C, supersample=1, blur_sigma=0.5, sensor=SensorModel())


def test_composite_edges_land_on_the_truth_near_the_corner_of_the_image(plain_pad):
    # The pad off to the side where the distortion is strong (quarter-size camera: cheap 8x8 supersampling).
    cam = _core.camera_preset("rpi_v2_640x480").scaled(0.25)
    R, C = pose_from_attitude(5.0, 2.0, 1.2, math.radians(-50), math.radians(5), math.radians(3))
    truth = pad_truth(cam, plain_pad, R, C)
    assert truth["visible"]
    rad = composite_radiance(cam, R, C, pad_target(plain_pad), ground=BLACK, supersample=8)
    for offs in edge_offsets(rad[..., 1].astype(float), cam, plain_pad, R, C):
        assert abs(offs.mean()) < 0.05, offs.mean()
        assert np.sqrt(np.mean(offs ** 2)) < 0.1


def test_truth_corners_are_the_projection_of_the_model(plain_pad):
    cam = _core.camera_preset("rpi_v2_640x480")
    R, C = pose_from_attitude(10.0, 0.0, 0.0, 0.0)
    truth = pad_truth(cam, plain_pad, R, C)
    # Straight above the centre, image top toward the pad's top: TL is up-left of the principal point.
    tl, tr, br, bl = np.asarray(truth["corners_px"])
    assert tl[0] < cam.cx < tr[0] and tl[1] < cam.cy < bl[1]
    assert br[0] > cam.cx and br[1] > cam.cy
    # Width in pixels ~ f * W / h (distortion is small near the centre).
    assert abs((tr[0] - tl[0]) - cam.fx * 1.42 / 10.0) < 0.5


def test_a_pad_past_the_distortion_fold_has_no_pixels_and_no_truth_box(plain_pad):
    # The paper's calibration peaks at r = 0.87; a pad centred at r = 1.2 (12 m off at 10 m, far
    # outside the 52 deg wide view) would fold back to r ~ 0.1, near the image centre, and the
    # training and test renders once labelled such frames with a box where no pad was drawn.
    cam = _core.camera_preset("rpi_v2_640x480")
    s_max = max_radius2(tuple(cam.dist))
    assert 0.86 < math.sqrt(s_max) < 0.88
    k1, k2, _, _, k3 = cam.dist
    rd = lambda r: r * (1 + k1 * r ** 2 + k2 * r ** 4 + k3 * r ** 6)  # noqa: E731
    assert rd(1.2) < 0.15  # the fold: far outside the view lands near the centre
    R, C = pose_from_attitude(10.0, 0.0, 0.0, 0.0)
    px = project_points(cam, R, C, np.array([[12.0, 0, 0], [0, 12.0, 0], [5.0, 0, 0], [0, 0, 0]]))
    assert np.isnan(px[:2]).all()
    assert np.isfinite(px[2:]).all() and abs(px[3, 0] - cam.cx) < 1e-9
    for x, y in ((-11.76, 7.08), (12.0, 0.0), (0.0, -12.0)):
        R, C = pose_from_attitude(10.0, x, y, 0.3)
        truth = pad_truth(cam, plain_pad, R, C)
        assert not truth["visible"] and truth["bbox"] is None
        img, truth = render_frame(cam.scaled(0.25), plain_pad, R, C, ground=BLACK, supersample=1)
        assert not truth["visible"] and img.max() == 0  # and nothing was drawn
    # A pad seen whole near the image corner keeps its truth.
    R, C = pose_from_attitude(5.0, 2.0, 1.2, math.radians(-50), math.radians(5), math.radians(3))
    assert pad_truth(cam, plain_pad, R, C)["visible"]
    # No fold without distortion.
    assert max_radius2((0.0, 0.0, 0.0, 0.0, 0.0)) == math.inf


def test_descent_goes_from_30_m_to_touchdown_and_its_truth_file_matches(tmp_path):
    opts = DescentOptions(seconds=30.0, fps=2.0, seed=2, start_height_m=30.0)
    states = descent(opts)
    assert len(states) == 61
    assert states[0].position_m[2] == pytest.approx(30.0)
    assert states[-1].position_m[2] == pytest.approx(opts.end_height_m)
    assert all(a.position_m[2] > b.position_m[2] for a, b in zip(states, states[1:]))
    # Attitude oscillates (not all zero) and stays within a plausible envelope.
    tilt = [max(abs(s.roll), abs(s.pitch)) for s in states]
    assert max(tilt) > math.radians(0.5) and max(tilt) <= math.radians(20) + 1e-9
    # Wind drift: the lateral track is not a straight line to the pad.
    xy = np.array([s.position_m[:2] for s in states])
    assert np.ptp(xy[:, 0]) > 0.5 or np.ptp(xy[:, 1]) > 0.5
    frames = DescentOptions(seconds=0.5, fps=4.0, seed=2)
    path, truth_path, n = write_descent(tmp_path, frames, video=False, supersample=2)
    recs = read_truth(truth_path)
    assert n == 3 and len(recs) == 3
    assert recs[0]["position_m"][2] == pytest.approx(30.0)
    cam = _core.camera_preset("rpi_v2_640x480")
    first = padpose.imread(str(tmp_path / "frames" / "frame_00000.png"))
    assert first.shape == (cam.height, cam.width, 3)
    R = np.asarray(recs[0]["R_pad_cam"])
    px = project_points(cam, R, recs[0]["position_m"], np.zeros((1, 3)))[0]
    # The pad's centre is where the four quadrant colours meet: red/blue/white/black around it.
    u, v = int(round(px[0])), int(round(px[1]))
    patch = first[v - 6:v + 7, u - 6:u + 7].astype(float)
    assert patch.std() > 30  # the centre is on the pad, not on plain ground


def test_the_fake_autopilot_s_vehicle_flies_on_past_the_flight_s_last_frame(tmp_path):
    """A target the loop predicts from the last frame to its send time (up to gates.max_age_s later) is judged
    against where the vehicle has flown on to, not where the recording stopped; past COAST_S it is held."""
    import json

    from padpose.sim import autopilot

    path = tmp_path / "frames.jsonl"
    path.write_text("".join(json.dumps({"t": 0.1 * i, "true": [0.5 * 0.1 * i, 0.0, 30.0 - 3.0 * 0.1 * i],
                                        "true_rpy_deg": [0.0, 0.0, 10.0]}) + "\n" for i in range(40)))
    flight = autopilot.Flight(path)
    end = flight.end
    _, pos, vel = flight.at(end + 0.3)
    assert pos == pytest.approx([0.5 * (end + 0.3), 0.0, 30.0 - 3.0 * (end + 0.3)]) and vel == pytest.approx([0.5, 0, -3])
    _, pos, vel = flight.at(end + 5.0)
    assert pos == pytest.approx([0.5 * (end + autopilot.COAST_S), 0.0, 30.0 - 3.0 * (end + autopilot.COAST_S)])
    assert vel == pytest.approx([0, 0, 0])
    _, pos, _ = flight.at(-0.2)
    assert pos == pytest.approx([-0.1, 0.0, 30.6])
    # a LANDING_TARGET describing end + 0.3 s with the vehicle's position then: no error
    truth = flight.target_body(end + 0.3)
    m = {"time_usec": int(round((end + 0.3) * 1e6)), "x": truth[0], "y": truth[1], "z": truth[2]}
    assert autopilot.compare([m], flight, 0.0, 0.0)["err_max_pct"] < 1e-3


def test_the_fake_autopilot_s_vehicle_turns_smoothly_and_sends_its_body_rates(tmp_path):
    """ATTITUDE carries the body rates of the attitude it plays (the flight loop bridges a stall with them):
    the attitude passes through every frame's, and its body rates are those of its own change over time."""
    import json

    from padpose.link import euler_rates
    from padpose.sim import autopilot

    path = tmp_path / "frames.jsonl"
    ts = 0.1 * np.arange(40)
    rpy_deg = np.stack([10 * np.sin(2 * ts), 15 * np.sin(3 * ts), 20 * np.sin(1.5 * ts)], axis=1)
    path.write_text("".join(json.dumps({"t": float(t), "true": [0.0, 0.0, 20.0], "true_rpy_deg": list(r)}) + "\n"
                            for t, r in zip(ts, rpy_deg)))
    flight = autopilot.Flight(path)
    for k in (3, 17, 30):
        assert np.degrees(flight.at(ts[k])[0]) == pytest.approx(rpy_deg[k], abs=1e-9)
    for t in (0.55, 1.23, 2.71):
        rpy = flight.at(t)[0]
        num = (flight.at(t + 1e-5)[0] - flight.at(t - 1e-5)[0]) / 2e-5
        assert euler_rates(rpy[0], rpy[1], *flight.body_rates(t)) == pytest.approx(num, abs=1e-5)
        # and between the frames the attitude follows the smooth motion the frames sample (within 0.1 deg)
        truth = np.array([10 * np.sin(2 * t), 15 * np.sin(3 * t), 20 * np.sin(1.5 * t)])
        assert np.max(np.abs(np.degrees(rpy) - truth)) < 0.1
    assert flight.body_rates(flight.end + 2.0) == (0.0, 0.0, 0.0)  # held past the flight: not turning
