"""A camera on a gimbal: the camera's rotation at each frame's capture time, and where to point it.

A MAVLink gimbal (gimbal protocol v2) reports its attitude as GIMBAL_DEVICE_ATTITUDE_STATUS: a quaternion
whose roll and pitch are against the horizon and whose yaw is relative to the vehicle's nose when the flags
say ``YAW_IN_VEHICLE_FRAME`` (what ArduPilot's mount library relays), or a heading when they say
``YAW_IN_EARTH_FRAME``. The link keeps those samples as quaternions (interpolated at a frame's capture time
on the autopilot's clock, normalised: Euler angles are singular at the straight-down pitch of -90 deg a
landing camera mostly sits at), and :func:`camera_mount` turns one, with the vehicle's attitude at the same
instant, into R_body_cam: the mount the pose stage and the target's rotation use for that frame.

The camera looks along the gimbal's x axis (``R_GIMBAL_CAM``): at pitch -90 deg and yaw 0 it looks straight
down with the image's top toward the vehicle's nose, as padpose's fixed default mount does.

:func:`aim` gives the pitch and yaw that point the camera at a point below the vehicle (north, east, down
metres), for MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW; near straight down the yaw is kept (a gimbal that swung
its yaw there would spin the image and lose the track for nothing).
"""
from __future__ import annotations

import math

import numpy as np

FLAG_YAW_IN_VEHICLE_FRAME = 32
FLAG_YAW_IN_EARTH_FRAME = 64
FLAG_YAW_LOCK = 16

# Gimbal frame (x forward, y right, z down when level and facing the nose) -> camera (x right, y down, z along
# the optical axis): the camera's axes, written in the gimbal frame, are its columns.
R_GIMBAL_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); normalised first. ValueError for a zero or non-finite one."""
    q = np.asarray(q, float).reshape(4)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-6:
        raise ValueError(f"not a rotation quaternion: {q.tolist()}")
    w, x, y, z = q / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quat_ok(q, tol: float = 0.05) -> bool:
    """A finite quaternion of unit norm (within ``tol``): anything else is not a gimbal's attitude."""
    try:
        v = [float(x) for x in q]
    except (TypeError, ValueError):
        return False
    if len(v) != 4 or not all(math.isfinite(x) for x in v):
        return False
    return abs(math.sqrt(sum(x * x for x in v)) - 1.0) < tol


def camera_mount(R_nb, q, yaw_in_earth: bool = False) -> np.ndarray:
    """R_body_cam for a gimbal attitude ``q`` (w, x, y, z) and the vehicle's R_nb (body FRD -> NED) at the same
    instant (see the module docstring for the frames)."""
    R_nb = np.asarray(R_nb, float)
    R = quat_to_matrix(q)
    if not yaw_in_earth:
        yaw = math.atan2(R_nb[1, 0], R_nb[0, 0])  # the vehicle's heading
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    return R_nb.T @ R @ R_GIMBAL_CAM


def angle_between(Ra, Rb) -> float:
    """The angle of the rotation between two rotation matrices, degrees."""
    c = (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def aim(ned, vehicle_yaw: float, last_yaw_deg: float = 0.0, hold_yaw_below_deg: float = -75.0,
        pitch_limits_deg=(-90.0, 0.0)) -> tuple[float, float]:
    """(pitch, yaw relative to the nose), degrees, that point the camera along ``ned`` (north, east, down m
    from the camera). Steeper than ``hold_yaw_below_deg``, the yaw stays at ``last_yaw_deg``."""
    n, e, d = (float(v) for v in ned)
    horiz = math.hypot(n, e)
    pitch = -math.degrees(math.atan2(d, horiz)) if (d or horiz) else -90.0
    pitch = min(max(pitch, pitch_limits_deg[0]), pitch_limits_deg[1])
    if pitch <= hold_yaw_below_deg or horiz < 1e-6:
        return pitch, last_yaw_deg
    yaw = math.degrees(math.atan2(e, n) - vehicle_yaw)
    return pitch, (yaw + 180.0) % 360.0 - 180.0


__all__ = ["R_GIMBAL_CAM", "quat_to_matrix", "euler_to_quat", "quat_ok", "camera_mount", "angle_between", "aim",
           "FLAG_YAW_IN_VEHICLE_FRAME", "FLAG_YAW_IN_EARTH_FRAME", "FLAG_YAW_LOCK"]
