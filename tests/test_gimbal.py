"""A camera on a MAVLink gimbal: the camera's rotation from the gimbal's reported attitude, the flight loop's
targets with it, pointing the gimbal, and the link's GIMBAL_DEVICE_ATTITUDE_STATUS from a real pymavlink
peer. The closed-loop landing with ArduPilot managing a simulated gimbal is in tests/test_sitl.py."""
from __future__ import annotations

import importlib.util
import math
import os
import socket
import time

import numpy as np
import pytest

import padpose
from padpose import _core, config as config_mod, gimbal as G
from padpose.link import SimLink
from padpose.loop import FlightLoop
from padpose.pipeline import BoxStep, FrameResult
from padpose.sim.render import DEFAULT_MOUNT, pose_from_attitude, project_points
from padpose.sitl.gimbal import true_mount
from padpose.sources import Frame
from padpose.targets import rotation_zyx

FPS = 20.0


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))))


def test_straight_down_is_the_fixed_default_mount():
    M = G.camera_mount(np.eye(3), G.euler_to_quat(0.0, -math.pi / 2, 0.0))
    assert np.allclose(M, DEFAULT_MOUNT, atol=1e-12)
    assert np.allclose(M, np.asarray(padpose.PoseOptions().R_body_cam), atol=1e-12)


def test_a_stabilised_gimbal_holds_the_horizon_whatever_the_vehicle_does():
    for roll, pitch, yaw in [(0.2, -0.1, 1.0), (-0.3, 0.25, -2.5), (0.0, 0.0, 0.0)]:
        R_nb = rotation_zyx(yaw, pitch, roll)
        M = G.camera_mount(R_nb, G.euler_to_quat(0.0, -math.pi / 2, 0.4))  # straight down, yawed 0.4 rad
        assert np.allclose(R_nb @ M @ [0, 0, 1], [0, 0, 1], atol=1e-12)   # the optical axis: down
        top = R_nb @ M @ [0, -1, 0]                                        # the image's top: heading + 0.4
        assert math.atan2(top[1], top[0]) == pytest.approx((yaw + 0.4 + math.pi) % (2 * math.pi) - math.pi, abs=1e-9)
        # The same camera written with the yaw as a heading (YAW_IN_EARTH_FRAME).
        M_v = G.camera_mount(R_nb, G.euler_to_quat(0.05, -1.0, 0.4))
        M_e = G.camera_mount(R_nb, G.euler_to_quat(0.05, -1.0, yaw + 0.4), yaw_in_earth=True)
        assert np.allclose(M_v, M_e, atol=1e-12)
        # and the simulator's truth is the same rotation
        assert np.allclose(true_mount((roll, pitch, yaw), (0.05, -1.0, 0.4)), M_v, atol=1e-12)


def test_aim_points_the_optical_axis_at_the_target():
    for ned in [(5.0, 3.0, 10.0), (-8.0, 2.0, 6.0), (0.5, -7.0, 12.0), (-3.0, -3.0, 4.0)]:
        vy = 0.7
        pitch, yaw = G.aim(ned, vy)
        R_nb = rotation_zyx(vy, 0.05, -0.03)
        M = G.camera_mount(R_nb, G.euler_to_quat(0.0, math.radians(pitch), math.radians(yaw)))
        assert _angle(R_nb @ M @ [0, 0, 1], ned) < 1e-6
    # Near straight down the yaw is kept (swinging it would spin the image for nothing).
    pitch, yaw = G.aim((0.1, 0.1, 10.0), 0.0, last_yaw_deg=33.0)
    assert pitch < -75 and yaw == 33.0
    assert G.aim((0.0, 0.0, 5.0), 1.0, last_yaw_deg=-12.0) == (-90.0, -12.0)


def test_gimbal_samples_interpolate_through_straight_down_and_either_quaternion_sign():
    """Euler angles are singular at pitch -90 deg, where a landing camera mostly looks; the link keeps
    quaternions. A gimbal slewing its yaw at straight down, reporting q and -q alternately: the camera's
    rotation between samples is the true one to 0.01 deg."""
    link = SimLink()

    def g(t):
        return (0.0, -math.pi / 2 + 0.02 * math.sin(3 * t), 0.8 * t)
    for k in range(100):
        t = k / 50.0
        q = np.array(G.euler_to_quat(*g(t)))
        link.feed_gimbal(t, -q if k % 2 else q)
    R_nb = rotation_zyx(0.3, 0.02, -0.01)
    worst = 0.0
    for k in range(99):
        t = (k + 0.5) / 50.0
        q, earth = link.gimbal_at(t)
        assert not earth and abs(np.linalg.norm(q) - 1) < 1e-9
        worst = max(worst, G.angle_between(G.camera_mount(R_nb, q), G.camera_mount(R_nb, G.euler_to_quat(*g(t)))))
    assert worst < 0.01, worst
    assert link.gimbal_at(-1.0) is None and link.gimbal_at(2.5) is None  # outside the samples


# ----------------------------------------------------------------------------- the flight loop with a gimbal
def vehicle(t: float):
    """The vehicle 6 m south-west of the pad and descending, rocking; the gimbal pitched toward the pad and
    slewing. Pad frame: +y north, +x east (pad yaw 0)."""
    h = 10.0 - 0.5 * t
    x, y = -4.0 + 0.2 * t, -4.5 + 0.2 * t
    rpy = (math.radians(3) * math.sin(2 * t), math.radians(2) * math.cos(1.5 * t), 0.3 + 0.02 * t)
    gim = (0.0, -math.radians(55) - 0.05 * math.sin(t), 0.35 - 0.05 * t)  # roll, pitch (horizon), yaw (nose)
    mount = true_mount(rpy, gim)
    R, C = pose_from_attitude(h, x, y, rpy[2], rpy[1], rpy[0], mount)
    R_nb = rotation_zyx(rpy[2], rpy[1], rpy[0])
    pad_from_vehicle_ned = np.array([-y, -x, h])
    return {"R": R, "C": C, "rpy": rpy, "gimbal": gim, "mount": mount, "R_nb": R_nb,
            "body": R_nb.T @ pad_from_vehicle_ned, "ned": pad_from_vehicle_ned}


class _Obs:
    def __init__(self, corners):
        self.corners, self.found = corners, True


class GimbalPipeline:
    """Poses the core solves from the truth's projections (0.05 px noise), with the loop's own PoseOptions
    (the loop sets its R_body_cam to the gimbal camera's rotation each frame)."""

    def __init__(self, camera, pad):
        self.camera, self.pad = camera, pad
        self.rng = np.random.default_rng(0)
        self.detector = self.tracker = None
        self.t = 0.0
        self.popt = None

    def reset(self):
        pass

    def process(self, image, attitude=None, box=None, prior=None, range_m=None):
        tr = vehicle(self.t)
        model = np.asarray(self.pad.points())
        px = project_points(self.camera, tr["R"], tr["C"], model) + self.rng.normal(0, 0.05, (len(model), 2))
        pose = _core.estimate_pose(px, model, self.camera, attitude, self.popt)
        x0, y0 = px[:4].min(0)
        x1, y1 = px[:4].max(0)
        return FrameResult(pose.ok, pose.reason, [x0, y0, x1 - x0, y1 - y0], _Obs(px[:4].tolist()), pose,
                           step=BoxStep("detector", _core.Box(x0, y0, x1 - x0, y1 - y0), 1.0))


def _gimbal_loop(**cfg_extra):
    cam = padpose.camera_preset("rpi_v2_640x480")
    pad = padpose.pad_preset("paper")
    cfg = config_mod.validate({"print_every": 0, "gimbal.enabled": True, **cfg_extra})
    link = SimLink(boot_offset_s=5.0)
    clock = type("C", (), {"t": 0.0, "__call__": lambda self: self.t})()
    pipe = GimbalPipeline(cam, pad)
    loop = FlightLoop(cfg, [], cam, pad, link=link, pipeline=pipe, clock=clock)
    pipe.popt = loop.pose_options
    return loop, link, clock, pipe


def _fly(loop, link, clock, pipe, n, gimbal_gap=None, rate=100.0):
    recs = []
    for i in range(n):
        t = i / FPS
        for k in range(int(round(rate / FPS)) + 4):
            ts = t - 1.0 / FPS + k / rate
            tr = vehicle(ts)
            link.feed_attitude(ts, *tr["rpy"])
            if not (gimbal_gap and gimbal_gap[0] <= ts <= gimbal_gap[1]):
                link.feed_gimbal(ts, G.euler_to_quat(*tr["gimbal"]))
        clock.t = t + 0.03
        pipe.t = t
        recs.append(loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json())
    return recs


def test_gimbal_camera_targets_are_the_truth_and_a_frame_without_gimbal_attitude_sends_nothing():
    loop, link, clock, pipe = _gimbal_loop()
    recs = _fly(loop, link, clock, pipe, 60, gimbal_gap=(1.0, 1.5))
    sent = [r for r in recs if r["sent"]]
    assert len(sent) >= 45
    for r in sent:
        f = r["sent"]
        want = vehicle(r["t_ref"])["body"]
        err = np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - want)
        assert err < 0.01 * np.linalg.norm(want), (r["index"], err, want)
        # The camera's rotation the loop used, from samples around the capture time (the last one held for
        # up to gimbal.max_hold_s at the gap's start: the gimbal's motion over that time).
        used = G.camera_mount(vehicle(r["t_capture"])["R_nb"], r["gimbal_q"])
        held = 1.0 <= r["t_capture"] <= 1.1
        assert G.angle_between(used, vehicle(r["t_capture"])["mount"]) < (0.5 if held else 0.01)
    gap = [r for r in recs if 1.0 + 0.1 + 1e-9 < r["t_capture"] < 1.5]   # past the 0.1 s hold
    assert gap and all(r["gates"] == ["no gimbal attitude at capture time"] and not r["sent"] for r in gap)
    # The same frames with the fixed mount (the gimbal ignored): the targets are metres off.
    loop2, link2, clock2, pipe2 = _gimbal_loop(**{"gimbal.enabled": False})
    recs2 = _fly(loop2, link2, clock2, pipe2, 20)
    off = [np.linalg.norm(np.array([r["sent"][k] for k in "xyz"]) - vehicle(r["t_ref"])["body"])
           for r in recs2 if r["sent"]]
    assert not off or min(off) > 1.0


def test_padpose_points_the_gimbal_at_the_landing_point_then_at_the_tracked_pad():
    lat0, lon0 = 47.0, 8.0
    loop, link, clock, pipe = _gimbal_loop(**{"gimbal.point": "track", "gimbal.point_hz": 5.0,
                                              "activation.mode": "gps_or_mode", "activation.land_at": [lat0, lon0]})
    # Before any frame: the vehicle's GPS position 6 m north and 8 m east of the landing point, 10 m up.
    for k in range(200):
        link.feed_global_position(k / 100.0 - 1.0, lat0 + 6.0 / 111319.5,
                                  lon0 + 8.0 / (111319.5 * math.cos(math.radians(lat0))), 500.0, 10.0)
    recs = _fly(loop, link, clock, pipe, 1)
    assert len(link.gimbal_commands) == 1
    pitch, yaw = link.gimbal_commands[0]
    yaw_v = vehicle(0.0)["rpy"][2]
    assert pitch == pytest.approx(-math.degrees(math.atan2(10.0, 10.0)), abs=0.1)
    assert yaw == pytest.approx((math.degrees(math.atan2(-8.0, -6.0) - yaw_v) + 180) % 360 - 180, abs=0.1)
    # Once the track is confirmed, at the pad itself, at most gimbal.point_hz times a second.
    recs += _fly(loop, link, clock, pipe, 40)
    assert 8 <= len(link.gimbal_commands) <= 11
    t_last = clock.t
    pitch, yaw = link.gimbal_commands[-1]
    tr = vehicle(t_last)
    M = G.camera_mount(tr["R_nb"], G.euler_to_quat(0.0, math.radians(pitch), math.radians(yaw)))
    assert _angle(tr["R_nb"] @ M @ [0, 0, 1], tr["ned"]) < 1.0
    assert loop.stats.gimbal_commands == len(link.gimbal_commands)


# ----------------------------------------------------------------------------- the real link
needs_pymavlink = pytest.mark.skipif(importlib.util.find_spec("pymavlink") is None,
                                     reason="pymavlink is not installed (pip install pymavlink)")


@pytest.mark.realtime
@needs_pymavlink
def test_mavlink_link_asks_for_and_keeps_the_gimbal_attitude_and_sends_pitchyaw():
    """A pymavlink peer plays the autopilot: padpose asks it for GIMBAL_DEVICE_ATTITUDE_STATUS, keeps the
    relayed ones (component 1), ignores another component's and broken quaternions, and its pointing
    arrives as MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from padpose.mavlink import MavLink

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = MavLink(f"udpout:127.0.0.1:{port}", "ardupilot", link_timeout_s=2.0, gimbal=True)
    try:
        asked, cmds = set(), []
        q_true = G.euler_to_quat(0.0, math.radians(-60), math.radians(20))
        # Each step waits for what it needs, not for the clock: streaming until the link is up and has asked
        # for both streams, then 5 rounds of broken samples among good ones, then the pointing command until
        # it arrives, then good samples for a second more (the rate is counted over the last second).
        deadline = time.time() + 30.0
        bad_sent = 0
        t_done = None
        t_good = []  # when each good sample was sent (the link's rate is measured against what this loop sent)
        while time.time() < deadline:
            m = peer.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type() == "COMMAND_LONG":
                if m.command == 511:
                    asked.add(int(m.param1))
                elif m.command == 1000:
                    cmds.append((m.param1, m.param2, m.param3))
            peer.mav.heartbeat_send(2, 3, 0, 4, 4)  # a copter, ArduPilot
            boot_ms = int((time.time() % 1000) * 1e3)
            peer.mav.attitude_send(boot_ms, 0.01, 0.02, 0.3, 0, 0, 0)
            peer.mav.gimbal_device_attitude_status_send(0, 0, boot_ms, 44, q_true, float("nan"), float("nan"),
                                                        float("nan"), 0)
            t_good.append(time.monotonic())
            up = link.connected and {285, 30} <= asked
            if up and bad_sent < 5:
                # broken ones: a zero-norm and a NaN quaternion, and another component's with other angles
                peer.mav.gimbal_device_attitude_status_send(0, 0, boot_ms, 44, [0, 0, 0, 0], 0, 0, 0, 0)
                peer.mav.gimbal_device_attitude_status_send(0, 0, boot_ms, 44, [float("nan"), 0, 0, 1], 0, 0, 0, 0)
                peer.mav.srcComponent = 154   # the gimbal's own message, not the autopilot's relay: not used
                peer.mav.gimbal_device_attitude_status_send(0, 0, boot_ms, 44, [1, 0, 0, 0], 0, 0, 0, 0)
                peer.mav.srcComponent = 1
                bad_sent += 1
            elif up and not cmds:
                assert link.send_gimbal_pitchyaw(-45.0, 12.5)
            elif up and t_done is None and link.counts["bad_gimbal"] >= 2 * bad_sent:
                t_done = time.time() + 1.1
            if t_done is not None and time.time() >= t_done:
                break
        assert t_done is not None and time.time() >= t_done, ("not every step came", asked, cmds, bad_sent, link.counts)
        assert bad_sent == 5
        assert 285 in asked and 30 in asked          # the gimbal's attitude and the vehicle's were asked for
        assert cmds and cmds[0][:2] == (-45.0, 12.5) and math.isnan(cmds[0][2])
        # the gimbal attitude the link keeps, at its newest sample (a loaded machine may have stalled this loop
        # for longer than the hold since): the good one, never a broken one
        t_last, _ = link.gimbal.latest()
        got = link.gimbal_at(t_last)
        assert got is not None and not got[1]
        assert G.angle_between(G.quat_to_matrix(got[0]), G.quat_to_matrix(q_true)) < 1e-3
        assert link.counts["bad_gimbal"] == 2 * bad_sent
        # the rate the link measures over its window is the rate this loop sent at (a loaded machine slows it):
        # within 3 Hz or 25 %
        from padpose.streams import WINDOW_S

        now = time.monotonic()
        rate = link.streams.summary()["rates_hz"]["GIMBAL_DEVICE_ATTITUDE_STATUS"]
        sent_hz = sum(1 for t in t_good if t > now - WINDOW_S) / WINDOW_S
        assert sent_hz > 0 and abs(rate - sent_hz) <= max(3.0, 0.25 * sent_hz), (rate, sent_hz)
    finally:
        link.close()
        peer.close()


def test_a_frame_taken_while_the_gimbal_slews_sends_nothing(monkeypatch):
    """A gimbal turning at 60 deg/s between 1.0 and 1.3 s: those frames are gated (the camera's rotation at
    capture is then only as good as the timing), the others sent."""
    import sys

    slow = vehicle

    def slewing(t):
        tr = slow(t)
        extra = math.radians(60.0) * min(max(t - 1.0, 0.0), 0.3)
        gim = (tr["gimbal"][0], tr["gimbal"][1], tr["gimbal"][2] + extra)
        mount = true_mount(tr["rpy"], gim)
        h, x, y = 10.0 - 0.5 * t, -4.0 + 0.2 * t, -4.5 + 0.2 * t
        R, C = pose_from_attitude(h, x, y, tr["rpy"][2], tr["rpy"][1], tr["rpy"][0], mount)
        return {**tr, "gimbal": gim, "mount": mount, "R": R, "C": C}
    monkeypatch.setattr(sys.modules[__name__], "vehicle", slewing)
    loop, link, clock, pipe = _gimbal_loop()
    recs = _fly(loop, link, clock, pipe, 40)
    during = [r for r in recs if 1.05 <= r["t_capture"] <= 1.25]
    assert during and all(r["gates"][0].startswith("gimbal slewing (") and not r["sent"] for r in during)
    # 60 deg/s asked, less the 2.9 deg/s the gimbal's yaw turns the other way meanwhile
    assert all(56 <= float(r["gates"][0].split("(")[1].split()[0]) <= 58 for r in during)
    assert all(r["sent"] for r in recs if r["t_capture"] < 0.95 and r["index"] > 1)
    assert all(r["sent"] for r in recs if r["t_capture"] > 1.4)
