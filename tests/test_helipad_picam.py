"""The H helipad's template pad on the real Pi frames of ../shared/data/helipad-picam (skips where the data is
absent): found on the frames with the sheet fully in view, and the pad plane's roll and pitch against the IMU's
after fitting one mount rotation and one clock offset (``tools/eval_helipad_picam.py`` prints the same)."""
from __future__ import annotations

import numpy as np
import pytest



@pytest.fixture(scope="module")
def picam_result(data_dir, tmp_path_factory):
    if not (data_dir / "helipad-picam").is_dir():
        pytest.skip(f"{data_dir}/helipad-picam is absent")
    from padpose.eval import picam

    pad, info = picam.make_pad(data_dir, tmp_path_factory.mktemp("picam"))
    res = picam.evaluate(data_dir, pad, camera=info["camera"])
    print(res.summary())
    return res, info


def test_template_pad_on_real_frames_against_the_imu(picam_result):
    res, info = picam_result
    f = res.fit
    # Reached (tools/eval_helipad_picam.py, the shared 2-core VM): found on 107 of the 117 frames judged in view
    # (91.5 %; the target 90 %), tilt median 1.42 deg (p90 3.05 deg) over 162 frames (the target
    # 1.5 deg), with the focal length fitted on the frames in full view and then a radial lens on every frame found.
    assert res.in_view == 117
    assert res.found_in_view >= 0.9 * res.in_view
    assert res.found_in_view >= 106
    assert f.used >= 158
    assert np.median(f.angle_deg) <= 1.5 and np.percentile(f.angle_deg, 90) <= 3.4
    # On the 107 found frames with the sheet fully in view the tilt median is 1.21 deg (p90 2.30 deg); the 55 found
    # with it cut by the image's edge (frames 0-8 and 36-89) are further off.
    assert len(res.tilt_in_view_deg) == res.found_in_view
    assert np.median(res.tilt_in_view_deg) <= 1.35 and np.percentile(res.tilt_in_view_deg, 90) <= 2.6
    assert abs(f.clock_offset_s) <= 0.5
    # The plane-target calibration's focal length: the Pi camera v2's 62.2 deg field of view gives 530 px at 640 px.
    assert 0.84 <= info["focal_scale"] <= 0.91
    assert info["lens"] == "radial" and info["frames"] >= 150


def test_fit_recovers_a_known_mount_and_clock_offset(tmp_path):
    """Synthetic: an IMU record at 84 Hz swinging 20 deg, frames at 8 Hz whose pad-up vectors come through a known
    mount with the frames' clock 0.12 s behind the IMU's and 0.3 deg of noise: both are recovered."""
    from padpose.eval.attitude import capture_time, fit_mount_and_clock, imu_at, read_imu, rot_zyx

    t = np.arange(0, 20, 1 / 84)
    imu = np.c_[t, 0.3 * np.sin(0.4 * t), 0.35 * np.sin(1.3 * t), 0.3 * np.cos(0.9 * t + 0.5)]
    path = tmp_path / "eulang.txt"
    np.savetxt(path, imu, delimiter=",")
    imu = read_imu(path)
    R_cb = rot_zyx(1.4, 0.05, -0.08)  # the mount: body -> camera vectors
    rng = np.random.default_rng(3)
    times, ups = [], []
    for tf in np.arange(1, 19, 0.125):
        ypr = imu_at(imu, tf + 0.12)
        up = R_cb @ (rot_zyx(*ypr).T @ np.array([0.0, 0.0, -1.0]))
        up = up + rng.normal(0, np.radians(0.3), 3)
        times.append(tf)
        ups.append(up / np.linalg.norm(up))
    fit = fit_mount_and_clock(times, ups, imu)
    assert abs(fit.clock_offset_s - 0.12) <= 0.01
    # The up vectors fix the mount's two tilt angles; its turn about the camera's view of up is what they see too
    # as the attitude swings: the whole rotation within half a degree.
    err = np.degrees(np.arccos(np.clip((np.trace(fit.R_cam_body.T @ R_cb) - 1) / 2, -1, 1)))
    assert err <= 0.5
    assert np.median(np.abs(fit.d_roll_deg)) <= 0.5 and np.median(np.abs(fit.d_pitch_deg)) <= 0.5
    assert capture_time("x/image0001_1594965131.785864.jpg") == 1594965131.785864
    with pytest.raises(ValueError, match="no capture time"):
        capture_time("frame.jpg")


def test_refine_camera_recovers_a_known_focal_length_and_lens():
    """Synthetic: 80 sheets seen at up to 29 deg of tilt, anywhere up to the image's edges (cut by them too), through
    a camera of fx 520 px and a radial lens (k1 0.08, k2 -0.05); their homographies taken through a wrong camera
    (fx 597 px, no lens: the least-squares homography of each sheet's pixels in view, what an alignment through it
    gives to first order). The rigidity of those homographies alone gives the focal length and the lens back."""
    from padpose import _core
    from padpose.eval import picam

    rng = np.random.default_rng(5)
    w, h = picam.SHEET_M
    true = _core.Camera(520.0, 520.0, 320.0, 240.0, [0.08, -0.05, 0, 0, 0], 640, 480)
    cam0 = _core.Camera(597.0, 597.0, 320.0, 240.0, [0.0] * 5, 640, 480)
    g = np.linspace(-1, 1, 21)
    gx, gy = np.meshgrid(g, g)
    X = np.c_[gx.ravel() * w / 2, gy.ravel() * h / 2]
    Hs, cut = [], 0
    for _ in range(80):
        a = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)]
        th = np.linalg.norm(a)
        k = a / th
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
        z = rng.uniform(0.5, 0.8)
        t = np.r_[rng.uniform([-0.45, -0.35], [0.45, 0.35]) * z, z]
        Xc = (R @ np.c_[X, 0 * X[:, 0]].T).T + t
        px = np.array([true.distort([p[0] / p[2], p[1] / p[2]]) for p in Xc])
        ok = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] <= 639) & (px[:, 1] <= 479)
        if ok.sum() < 30:
            continue
        cut += int(not ok.all())
        xu = np.array([cam0.undistort(list(p)) for p in px[ok]])
        Hs.append(picam._homographies(X[ok][None], xu[None], np.ones((1, int(ok.sum()))))[0])
    assert len(Hs) >= 70 and cut >= 20
    corners = [list(cam0.distort(list(p))) for p in [[-0.2, -0.1], [0.2, -0.1], [0.2, 0.1], [-0.2, 0.1]]]
    _, before, after, correction, fitted = picam.refine_camera(cam0, Hs, corners)
    assert abs(fitted.fx - 520.0) <= 2.0 and abs(fitted.fy - 520.0) <= 2.0
    k1, k2, p1, p2, k3 = fitted.dist
    assert abs(k1 - 0.08) <= 0.01 and abs(k2 + 0.05) <= 0.02 and p1 == p2 == k3 == 0.0
    assert np.max(np.abs(correction)) <= 1e-3  # the template was right: nothing to correct
    assert before >= 0.01 and after <= 1e-3
    # The focal length held: only the lens moves.
    _, _, _, _, held = picam.refine_camera(cam0, Hs, corners, fit_focal=False)
    assert held.fx == cam0.fx
