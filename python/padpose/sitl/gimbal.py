"""A simulated MAVLink gimbal (gimbal protocol v2 device) on one of SITL's serial ports.

ArduPilot is the gimbal *manager* (its mount library, ``MNT1_TYPE 6``: a MAVLink gimbal v2 device such as a
Gremsy): it finds a gimbal by its HEARTBEAT (``MAV_TYPE_GIMBAL`` from ``MAV_COMP_ID_GIMBAL``), asks for
GIMBAL_DEVICE_INFORMATION, streams GIMBAL_DEVICE_SET_ATTITUDE to it from the commands it gets
(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, a region of interest) and reports the device's attitude to the other
links as GIMBAL_DEVICE_ATTITUDE_STATUS. :class:`SimGimbal` is that device: a three-axis stabilised gimbal
whose roll and pitch hold the horizon and whose yaw is relative to the vehicle (the
``YAW_IN_VEHICLE_FRAME`` convention), moving toward the angles asked for with a first-order lag
(``tau_s``) and a slew-rate limit, within joint limits. Its **true** angles are kept with their local time
(:meth:`SimGimbal.truth_at`) for the camera that renders the frames; what it reports carries a small
measurement noise (``report_noise_deg``), as a gimbal's own IMU and encoders do.

The binary's ``--gimbal`` option (a Solo gimbal) is not used: with this build, ArduPilot never sends that
gimbal its GIMBAL_CONTROL, so its joints stay at zero while the autopilot reports the commanded angles.
"""
from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from ..gimbal import FLAG_YAW_IN_VEHICLE_FRAME, FLAG_YAW_LOCK, R_GIMBAL_CAM, camera_mount, euler_to_quat
from ..link import History
from ..mavlink import quat_to_euler
from .threads import close_quietly, start_thread, stop_thread

MAV_TYPE_GIMBAL = 26
MAV_COMP_ID_GIMBAL = 154
MSG_GIMBAL_DEVICE_INFORMATION = 283
MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 285
FLAG_ROLL_LOCK, FLAG_PITCH_LOCK = 4, 8


@dataclass
class GimbalLimits:
    roll_deg: tuple = (-30.0, 30.0)
    pitch_deg: tuple = (-120.0, 30.0)
    yaw_deg: tuple = (-170.0, 170.0)   # relative to the vehicle's nose
    rate_dps: float = 90.0             # slew-rate limit of each axis
    tau_s: float = 0.15                # first-order lag toward the angle asked for


class SimGimbal:
    """The gimbal device (see the module docstring). ``start()`` connects to SITL's serial port ``port``
    (TCP) and runs until ``stop()``. ``vehicle_yaw`` gives the vehicle's true yaw (rad) now, for targets
    asked in the earth frame (``YAW_LOCK``)."""

    def __init__(self, port: int, vehicle_yaw=lambda: 0.0, limits: GimbalLimits | None = None,
                 start_deg: tuple = (0.0, -90.0, 0.0), report_noise_deg: float = 0.05, seed: int = 0,
                 system: int = 1):
        self.port = int(port)
        self.vehicle_yaw = vehicle_yaw
        self.lim = limits or GimbalLimits()
        self.angles = np.radians(np.asarray(start_deg, float))     # true roll, pitch (earth), yaw (relative)
        self.target = self.angles.copy()
        self.target_yaw_earth = False
        self.noise = math.radians(report_noise_deg)
        self.rng = np.random.default_rng(seed)
        self.system = system
        self.status_period_s = 0.02      # until the manager asks for another interval
        self.truth = History(20000, angle_cols=(0, 1, 2))  # local time: roll, pitch, yaw relative to the nose
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.conn = None
        self.counts = {"set_attitude": 0, "status_sent": 0, "info_sent": 0}
        self.error: str | None = None
        self._t0 = time.monotonic()

    # ------------------------------------------------------------------ link
    def start(self, timeout_s: float = 30.0) -> "SimGimbal":
        from pymavlink import mavutil  # noqa: PLC0415

        end = time.monotonic() + timeout_s
        while self.conn is None:
            try:
                import socket  # noqa: PLC0415

                socket.create_connection(("127.0.0.1", self.port), timeout=1.0).close()
                self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=self.system,
                                                       source_component=MAV_COMP_ID_GIMBAL, autoreconnect=False,
                                                       retries=0)
            except OSError as exc:
                if time.monotonic() > end:
                    raise RuntimeError(f"simulated gimbal: no SITL serial port on TCP {self.port} ({exc})") from exc
                time.sleep(0.2)
        self.mav = mavutil.mavlink
        self._thread = start_thread(self._run, "padpose-sim-gimbal")
        return self

    def stop(self) -> None:
        stop_thread(self._stop, self._thread)
        close_quietly(self.conn)

    # ------------------------------------------------------------------ truth
    def truth_at(self, t: float):
        """The true (roll, pitch, yaw relative to the vehicle) in radians at local time t, interpolated; the
        latest when t is past it by at most 0.2 s; None otherwise."""
        return self.truth.at(t, max_hold_s=0.2)

    # ------------------------------------------------------------------ the device
    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1e3)

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "GIMBAL_DEVICE_SET_ATTITUDE":
            q = list(msg.q)
            if all(math.isfinite(v) for v in q) and abs(sum(v * v for v in q) - 1.0) < 0.05:
                r, p, y = quat_to_euler(*q)
                with self._lock:
                    self.target = np.array([r, p, y])
                    self.target_yaw_earth = bool(msg.flags & FLAG_YAW_LOCK) and not (msg.flags & FLAG_YAW_IN_VEHICLE_FRAME)
                self.counts["set_attitude"] += 1
        elif mtype == "COMMAND_LONG":
            cmd = int(msg.command)
            if cmd == self.mav.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == MSG_GIMBAL_DEVICE_INFORMATION:
                self._send_info()
                self._ack(cmd, msg)
            elif cmd == self.mav.MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) == MSG_GIMBAL_DEVICE_ATTITUDE_STATUS:
                if msg.param2 > 0:
                    self.status_period_s = max(0.005, msg.param2 * 1e-6)
                self._ack(cmd, msg)

    def _ack(self, cmd, msg) -> None:
        self.conn.mav.command_ack_send(cmd, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _send_info(self) -> None:
        lim = self.lim
        name = b"padpose-sim"
        self.conn.mav.gimbal_device_information_send(
            self._boot_ms(), b"padpose", name, b"", 1, 1, 0,
            0b111111111111 & 0xFFFF,  # cap flags: axes, locks, infinite yaw off
            0, math.radians(lim.roll_deg[0]), math.radians(lim.roll_deg[1]), math.radians(lim.pitch_deg[0]),
            math.radians(lim.pitch_deg[1]), math.radians(lim.yaw_deg[0]), math.radians(lim.yaw_deg[1]))
        self.counts["info_sent"] += 1

    def _step(self, dt: float) -> None:
        lim = self.lim
        with self._lock:
            tgt = self.target.copy()
            if self.target_yaw_earth:
                tgt[2] = tgt[2] - self.vehicle_yaw()
            tgt[2] = (tgt[2] + math.pi) % (2 * math.pi) - math.pi
            lo = np.radians([lim.roll_deg[0], lim.pitch_deg[0], lim.yaw_deg[0]])
            hi = np.radians([lim.roll_deg[1], lim.pitch_deg[1], lim.yaw_deg[1]])
            tgt = np.clip(tgt, lo, hi)
            err = tgt - self.angles
            step = err * (1.0 - math.exp(-dt / lim.tau_s))
            cap = math.radians(lim.rate_dps) * dt
            self.angles = self.angles + np.clip(step, -cap, cap)
            self.truth.add(time.time(), self.angles)

    def _send_status(self) -> None:
        with self._lock:
            r, p, y = (float(a) + float(self.rng.normal(0.0, self.noise)) for a in self.angles)
        q = euler_to_quat(r, p, y)
        nan = float("nan")
        self.conn.mav.gimbal_device_attitude_status_send(
            self.system, 1, self._boot_ms(), FLAG_ROLL_LOCK | FLAG_PITCH_LOCK | FLAG_YAW_IN_VEHICLE_FRAME,
            q, nan, nan, nan, 0, nan, nan, 0)
        self.counts["status_sent"] += 1

    def _run(self) -> None:
        last = time.monotonic()
        next_hb = next_status = last
        try:
            while not self._stop.is_set():
                while True:
                    msg = self.conn.recv_match(blocking=False)
                    if msg is None:
                        break
                    if msg.get_type() != "BAD_DATA":
                        self._handle(msg)
                now = time.monotonic()
                self._step(now - last)
                last = now
                if now >= next_hb:
                    self.conn.mav.heartbeat_send(MAV_TYPE_GIMBAL, self.mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 self.mav.MAV_STATE_ACTIVE)
                    next_hb = now + 1.0
                if now >= next_status:
                    self._send_status()
                    next_status = now + self.status_period_s
                self._stop.wait(0.005)
        except Exception as exc:  # noqa: BLE001 - SITL went away: the landing reports it
            self.error = f"{type(exc).__name__}: {exc}"


def true_mount(vehicle_rpy, gimbal_rpy) -> np.ndarray:
    """R_body_cam of the camera on this gimbal: vehicle (roll, pitch, yaw) and the gimbal's true (roll, pitch,
    yaw relative to the vehicle), radians."""
    from ..targets import rotation_zyx

    vr, vp, vy = vehicle_rpy
    return camera_mount(rotation_zyx(vy, vp, vr), euler_to_quat(*gimbal_rpy))


__all__ = ["SimGimbal", "GimbalLimits", "true_mount", "R_GIMBAL_CAM"]
