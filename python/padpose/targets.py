"""Target assembly: from a frame's pose to what the autopilot is told.

* :func:`touchdown_in_camera`: the point to land on (the pad's centre, or its ``touchdown_m``) in the camera frame.
* :func:`measurement`: that point as the filter's measurement, with its covariance: level NED axes relative to
  the camera (ArduPilot) or the absolute local NED position (PX4, from the vehicle's position at capture).
* :func:`send_time_target`: the filter's prediction at the instant the message describes, in the autopilot's
  convention (body FRD for ArduPilot, which removes the attitude itself; absolute local NED for PX4).
* :func:`landing_target_fields`, :func:`target_relative_fields`: the MAVLink messages' fields.

Nothing here touches a socket: :mod:`padpose.mavlink` sends, :mod:`padpose.loop` decides.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# MAVLink enums these messages use (common.xml; development.xml for TARGET_OBS_FRAME).
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2
TARGET_OBS_FRAME_LOCAL_NED, TARGET_OBS_FRAME_BODY_FRD, TARGET_OBS_FRAME_LOCAL_OFFSET_NED, TARGET_OBS_FRAME_OTHER = 0, 1, 2, 3
POS_STD_FLOOR_M = 0.001  # a reported position sigma is never below 1 mm


def rotation_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll): body FRD vectors to local NED (the core's ``rotation_zyx``)."""
    from . import _core

    return np.asarray(_core.rotation_zyx(yaw, pitch, roll))


def touchdown_in_camera(pose, pad) -> np.ndarray:
    """Where to land in the camera frame: the pad's centre moved by its ``touchdown_m`` (pad frame)."""
    tx, ty = pad.touchdown_m
    t = np.asarray(pose.t_cam_pad, float).reshape(3)
    if tx or ty:
        t = t + np.asarray(pose.R_cam_pad, float) @ np.array([tx, ty, 0.0])
    return t


@dataclass
class Measurement:
    """One frame's target for the filter."""

    z: np.ndarray                 # position, filter frame (level NED axes), m
    cov: np.ndarray               # its covariance, m^2
    R_nb: np.ndarray | None       # body to NED at capture (None: no trusted attitude)
    vehicle_ned: np.ndarray | None = None  # PX4: the vehicle's local position at capture


def measurement(pose, pad, mount, attitude, autopilot: str, cam_offset, vehicle_ned=None,
                attitude_sigma_rad: float = 0.0) -> Measurement | str:
    """The frame's target in the filter's frame, or the reason there is none. ``attitude``: the trusted
    attitude at capture (radians) or None; ``vehicle_ned``: PX4's local position at capture;
    ``attitude_sigma_rad``: the roll and pitch's 1-sigma. The covariance is the pose's, rotated, plus what an
    error of that size in the roll and pitch the target is rotated with does to it (a tilt error of d moves
    a target h metres below by about h d sideways: 0.26 m at 30 m for 0.5 deg)."""
    t_body = np.asarray(mount) @ touchdown_in_camera(pose, pad)
    M = np.asarray(mount, float).copy()
    R_nb = None
    if attitude is not None:
        R_nb = rotation_zyx(attitude.yaw, attitude.pitch, attitude.roll)
        M = R_nb @ M
    cov = M @ np.asarray(pose.t_cov, float).reshape(3, 3) @ M.T
    if R_nb is not None and attitude_sigma_rad > 0:
        r = R_nb @ (t_body + (np.asarray(cam_offset, float) if autopilot == "px4" else 0.0))
        for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):  # tilts about north and east
            j = np.cross(axis, r)
            cov = cov + attitude_sigma_rad ** 2 * np.outer(j, j)
    if autopilot == "px4":
        if vehicle_ned is None or R_nb is None:
            return "no vehicle local position or attitude at capture time (px4 needs both)"
        z = np.asarray(vehicle_ned, float) + R_nb @ (t_body + np.asarray(cam_offset, float))
        return Measurement(z, cov, R_nb, np.asarray(vehicle_ned, float))
    z = R_nb @ t_body if R_nb is not None else t_body
    return Measurement(z, cov, R_nb)


def send_time_target(p_pred, autopilot: str, R_send, vehicle_ned_send, cam_offset):
    """The filter's prediction at the message's instant in the autopilot's convention: (pad relative to the
    camera in body FRD, the absolute local NED target for PX4 or None)."""
    if autopilot == "px4":
        body_out = R_send.T @ (p_pred - vehicle_ned_send) - np.asarray(cam_offset, float)
        return body_out, p_pred
    return (R_send.T @ p_pred if R_send is not None else p_pred), None


def landing_target_fields(autopilot: str, t_body: np.ndarray, t_local: float,
                          time_usec_ap: int | None, pad_size_m: float,
                          target_local_ned: np.ndarray | None = None) -> dict:
    """LANDING_TARGET keyword arguments for pymavlink's ``landing_target_send``.

    t_body: pad centre relative to the camera in body FRD (mount-rotated, not attitude-rotated), m.
    t_local: the local Unix time the values describe; time_usec_ap: the same on the autopilot's clock.
    target_local_ned: absolute target position in local NED (PX4), m.
    """
    t_body = np.asarray(t_body, dtype=float).reshape(3)
    dist = float(np.linalg.norm(t_body))
    angle_x = math.atan2(t_body[1], t_body[2])       # image-right / body-right offset
    angle_y = math.atan2(-t_body[0], t_body[2])      # image-down / body-back offset (ArduPilot's convention)
    size = 2 * math.atan2(0.5 * pad_size_m, dist) if dist > 0 else 0.0
    common = dict(target_num=0, angle_x=angle_x, angle_y=angle_y, distance=dist, size_x=size, size_y=size,
                  q=(1.0, 0.0, 0.0, 0.0), type=LANDING_TARGET_TYPE_VISION_FIDUCIAL, position_valid=1)
    if autopilot == "ardupilot":
        tu = time_usec_ap if time_usec_ap is not None else int(t_local * 1e6)
        return dict(time_usec=int(tu), frame=MAV_FRAME_BODY_FRD, x=float(t_body[0]), y=float(t_body[1]),
                    z=float(t_body[2]), **common)
    if target_local_ned is None:
        raise ValueError("px4 LANDING_TARGET needs the vehicle's local position")
    p = np.asarray(target_local_ned, dtype=float).reshape(3)
    return dict(time_usec=int(t_local * 1e6), frame=MAV_FRAME_LOCAL_NED, x=float(p[0]), y=float(p[1]),
                z=float(p[2]), **common)


def quaternion_of(R) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z; w >= 0) of a rotation matrix."""
    R = np.asarray(R, float)
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = math.copysign(x, R[2, 1] - R[1, 2])
    y = math.copysign(y, R[0, 2] - R[2, 0])
    z = math.copysign(z, R[1, 0] - R[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def target_relative_fields(t_capture_local: float, t_cam_pad, t_cov, R_cam_pad, R_ned_cam, yaw_std_rad: float,
                           target_id: int = 0) -> dict:
    """TARGET_RELATIVE for one measurement, in the camera's frame (TARGET_OBS_FRAME_OTHER):

    x, y, z: the pad's centre in the camera frame at capture (m); pos_std: the pose's 1-sigma per axis
    (sqrt of the diagonal of its covariance, at least ``POS_STD_FLOOR_M``: tools/covariance_check.py measures
    that this sigma is not under-reported); q_target: the pad frame to the camera frame; q_sensor: the
    camera frame to the vehicle-carried NED frame at capture (the autopilot's attitude then and the mount),
    so PX4 rotates the measurement with the attitude the image was taken at, not the one at reception;
    timestamp: the capture time on this computer's Unix clock, microseconds (PX4 maps it with its
    TIMESYNC estimate)."""
    t = np.asarray(t_cam_pad, float).reshape(3)
    sd = np.sqrt(np.clip(np.diag(np.asarray(t_cov, float).reshape(3, 3)), 0, None))
    sd = np.maximum(sd, POS_STD_FLOOR_M)
    return dict(timestamp=int(round(t_capture_local * 1e6)), id=int(target_id), frame=TARGET_OBS_FRAME_OTHER,
                x=float(t[0]), y=float(t[1]), z=float(t[2]), pos_std=[float(v) for v in sd],
                yaw_std=float(max(yaw_std_rad, 1e-3)), q_target=list(quaternion_of(R_cam_pad)),
                q_sensor=list(quaternion_of(R_ned_cam)), type=2)  # LANDING_TARGET_TYPE_VISION_FIDUCIAL


__all__ = ["touchdown_in_camera", "Measurement", "measurement", "send_time_target", "landing_target_fields",
           "target_relative_fields", "quaternion_of", "rotation_zyx"]
