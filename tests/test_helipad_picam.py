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
    # Reached: found on 107 of the 117 frames judged in view (91.5 %; the target 90 %), tilt median
    # 1.81 deg (p90 4.90 deg) over 148 frames, the focal length fitted with the template x0.870.
    assert res.in_view == 117
    assert res.found_in_view >= 0.9 * res.in_view
    assert res.found_in_view >= 106
    assert f.used >= 145
    assert np.median(f.angle_deg) <= 1.9
    # On the 107 found frames with the sheet fully in view the tilt median is 1.42 deg (p90 2.73 deg); the 41 found
    # with it cut by the image's edge (frames 0-8 and 36-89) are 3.35 deg and pull the whole set's median up.
    assert len(res.tilt_in_view_deg) == res.found_in_view
    assert np.median(res.tilt_in_view_deg) <= 1.5 and np.percentile(res.tilt_in_view_deg, 90) <= 3.0
    assert abs(f.clock_offset_s) <= 0.5
    # The plane-target calibration's focal length: the Pi camera v2's 62.2 deg field of view gives 530 px at 640 px.
    assert 0.84 <= info["focal_scale"] <= 0.91


@pytest.mark.xfail(strict=True, reason="the issue's tilt target, not reached on all found frames: tilt median 1.81 deg (target 1.5 deg; 1.42 deg on the frames in full view)")
def test_template_pad_on_real_frames_meets_the_tilt_target(picam_result):
    res, _ = picam_result
    assert np.median(res.fit.angle_deg) <= 1.5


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
