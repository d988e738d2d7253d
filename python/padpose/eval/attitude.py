"""Vision's attitude against an IMU's on real frames: the pad plane's roll and pitch from each found pose
against the IMU's at the frame's capture time, after fitting one constant camera-mount rotation and one constant
clock offset (the IMU's clock minus the frames').

The vectors: vision gives the pad's up axis in the camera frame, ``R_cam_pad[:, 2]``; the IMU gives up in the
body frame, ``R_ned_body(t)^T (0, 0, -1)`` (ZYX yaw, pitch, roll). For a level pad they are one vector, turned
by the mount ``R_cam_body``: for each clock offset on a grid the mount is the rotation that best turns the IMU's
vectors onto vision's (Kabsch, on the frames within 3 MADs after a first fit), and the offset kept is the one
with the smallest median angle. Then each frame's body roll and pitch in the pad's level frame (vision, through
the fitted mount) are compared with the IMU's.

The data set ``helipad-picam`` (README of ../shared/data): frames named ``imageNNNN_<unix seconds>.jpg``,
``eulang.txt`` rows ``unix_time, yaw, pitch, roll`` (radians, ZYX), about 84 Hz.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

_NAME_TIME = re.compile(r"_(\d+(?:\.\d+)?)\.(?:jpg|jpeg|png)$", re.IGNORECASE)


def capture_time(name: str) -> float:
    """The capture time (Unix s) in a frame's file name ``..._<seconds>.jpg``; ValueError if none."""
    m = _NAME_TIME.search(os.path.basename(name))
    if not m:
        raise ValueError(f"{name}: no capture time in the name (expected ..._<unix seconds>.jpg)")
    return float(m.group(1))


def read_imu(path) -> np.ndarray:
    """``eulang.txt``: N x 4 (t, yaw, pitch, roll), sorted by time."""
    a = np.loadtxt(path, delimiter=",", ndmin=2)
    if a.shape[1] != 4 or len(a) < 2:
        raise ValueError(f"{path}: expected rows 'unix_time, yaw, pitch, roll'")
    return a[np.argsort(a[:, 0])]


def rot_zyx(yaw, pitch, roll) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def imu_at(imu: np.ndarray, t: float) -> tuple[float, float, float] | None:
    """(yaw, pitch, roll) interpolated at t (yaw across its wrap), None outside the record or across a gap > 0.1 s."""
    k = int(np.searchsorted(imu[:, 0], t))
    if k <= 0 or k >= len(imu):
        return None
    t0, t1 = imu[k - 1, 0], imu[k, 0]
    if t1 - t0 > 0.1:
        return None
    a = (t - t0) / (t1 - t0)
    d = imu[k, 1:] - imu[k - 1, 1:]
    d[0] = (d[0] + math.pi) % (2 * math.pi) - math.pi
    y, p, r = imu[k - 1, 1:] + a * d
    return float(y), float(p), float(r)


def _up_body(imu, t):
    ypr = imu_at(imu, t)
    if ypr is None:
        return None
    return rot_zyx(*ypr).T @ np.array([0.0, 0.0, -1.0])


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum |R a_i - b_i|^2."""
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _angles(R, a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a @ R.T, b), -1, 1)))


@dataclass
class AttitudeFit:
    clock_offset_s: float                  # IMU time = frame time + this
    R_cam_body: np.ndarray                 # the mount: body-frame vectors to camera-frame vectors
    mount_deg: float                       # its rotation angle, degrees
    used: int                              # frames in the fit
    angle_deg: np.ndarray = field(repr=False)   # per frame: angle between vision's and the IMU's up, degrees
    d_roll_deg: np.ndarray = field(repr=False)  # per frame: vision's body roll minus the IMU's, degrees
    d_pitch_deg: np.ndarray = field(repr=False)
    used_index: np.ndarray = field(default=None, repr=False)  # the index (into times) of each frame above


def fit_mount_and_clock(times, up_cam, imu, offsets=np.arange(-0.5, 0.5001, 0.005)) -> AttitudeFit:
    """Fits the mount and the clock offset (see the module's docstring). ``times``: frame capture times (s);
    ``up_cam``: N x 3, the pad's up axis in the camera frame for each found frame."""
    times = np.asarray(times, float)
    up_cam = np.asarray(up_cam, float)
    best = None
    for dt in offsets:
        ub = [_up_body(imu, t + dt) for t in times]
        ok = np.array([u is not None for u in ub])
        if ok.sum() < 6:
            continue
        a = np.array([u for u in ub if u is not None])
        b = up_cam[ok]
        R = _kabsch(a, b)
        ang = _angles(R, a, b)
        med = np.median(ang)
        keep = ang <= med + 3 * 1.4826 * np.median(np.abs(ang - med)) + 1e-9
        R = _kabsch(a[keep], b[keep])
        score = float(np.median(_angles(R, a, b)))
        if best is None or score < best[0]:
            best = (score, float(dt), R, ok)
    if best is None:
        raise ValueError("too few frames within the IMU's record to fit a mount and a clock offset")
    _, dt, R, ok = best
    # Per-frame roll and pitch of the body in the pad's level frame (vision) against the IMU's.
    d_roll, d_pitch, ang = [], [], []
    P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # pad (x, y, z) -> pad NED (N = y, E = x, D = -z)
    for t, n in zip(times[ok], up_cam[ok]):
        y, p, r = imu_at(imu, t + dt)
        # Vision's body attitude up to a heading: the rotation taking the body's up to vision's up in the body frame.
        up_b_vision = R.T @ n
        # roll and pitch of a body whose up (in body axes) is u: u = R_ned_body^T (0,0,-1) = -(-sin p, cos p sin r, cos p cos r)
        u = -up_b_vision
        pv = math.asin(float(np.clip(-u[0], -1, 1)))
        rv = math.atan2(float(u[1]), float(u[2]))
        d_roll.append(math.degrees((rv - r + math.pi) % (2 * math.pi) - math.pi))
        d_pitch.append(math.degrees(pv - p))
        ang.append(float(np.degrees(np.arccos(np.clip(float(n @ (R @ _up_body(imu, t + dt))), -1, 1)))))
    del P
    mount = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    return AttitudeFit(dt, R, mount, int(ok.sum()), np.array(ang), np.array(d_roll), np.array(d_pitch),
                       np.nonzero(ok)[0])


__all__ = ["capture_time", "read_imu", "imu_at", "rot_zyx", "fit_mount_and_clock", "AttitudeFit"]
