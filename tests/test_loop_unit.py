"""The flight loop frame by frame: a simulated autopilot link (padpose.link.SimLink), a fake clock, and a
pipeline whose poses the C++ core solves from the exact image of the pad (no rendering, no sockets, no
sleeps). What each frame sends (or why not) is checked against the truth."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import padpose
from padpose import _core, config as config_mod
from padpose.link import SimLink
from padpose.loop import FlightLoop
from padpose.pipeline import BoxStep, FrameResult
from padpose.sim.render import pose_from_attitude, project_points
from padpose.sources import Frame

FPS = 20.0
BOOT = 5.0            # the autopilot's clock runs 5 s ahead of the loop's
PAD_NED = np.array([0.0, 0.0, 0.0])  # the pad's centre is local NED's origin; the pad's +y points north


def truth(t: float):
    """The vehicle at time t: descending at 1 m/s from 10 m, drifting, rocking; in the pad frame."""
    h = 10.0 - 1.0 * t
    x, y = 0.8 - 0.1 * t, -0.5 + 0.05 * t
    roll, pitch, yaw = math.radians(3) * math.sin(2 * t), math.radians(2) * math.cos(1.5 * t), 0.3 + 0.02 * t
    R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
    return {"R": R, "C": C, "rpy": (roll, pitch, yaw), "t_cam_pad": -np.asarray(R).T @ C}


@dataclass
class _Obs:
    corners: list
    found: bool = True


class ExactPipeline:
    """The pipeline's place in the loop, with poses the core's estimate_pose solves from the truth's exact
    projections (noise ``noise_px``); ``jump_at``: frames whose pose is 2 m off."""

    def __init__(self, camera, pad, noise_px=0.05, jump_at=(), seed=0):
        self.camera, self.pad = camera, pad
        self.noise_px = noise_px
        self.jump_at = set(jump_at)
        self.rng = np.random.default_rng(seed)
        self.detector = None
        self.tracker = None
        self.t = 0.0
        self.index = 0

    def reset(self):
        pass

    def process(self, image, attitude=None, box=None, prior=None, range_m=None):
        tr = truth(self.t)
        C = np.asarray(tr["C"], float)
        if self.index in self.jump_at:
            C = C + np.array([2.0, 0.0, 0.0])
        model = np.asarray(self.pad.points())
        px = project_points(self.camera, tr["R"], C, model) + self.rng.normal(0, self.noise_px, (len(model), 2))
        popt = _core.PoseOptions()
        pose = _core.estimate_pose(px, model, self.camera, attitude, popt)
        x0, y0 = px[:4].min(0)
        x1, y1 = px[:4].max(0)
        box = _core.Box(x0, y0, x1 - x0, y1 - y0)
        return FrameResult(pose.ok, pose.reason, [x0, y0, x1 - x0, y1 - y0], _Obs(px[:4].tolist()), pose,
                           step=BoxStep("detector", box, 1.0))


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def make(autopilot="ardupilot", mode="LAND", noise_px=0.05, jump_at=(), **cfg_extra):
    cam = padpose.camera_preset("rpi_v2_640x480")
    pad = padpose.pad_preset("paper")
    cfg = config_mod.validate({"mavlink.autopilot": autopilot, "print_every": 0, **cfg_extra})
    link = SimLink(boot_offset_s=BOOT, mode=mode)
    clock = Clock()
    pipe = ExactPipeline(cam, pad, noise_px, jump_at)
    loop = FlightLoop(cfg, [], cam, pad, link=link, pipeline=pipe, clock=clock)
    return loop, link, clock, pipe


def feed(link, t0, t1, rate=100.0, nan_between=None):
    """The autopilot's attitude (and PX4's local position) from t0 to t1 at ``rate``."""
    for k in range(int(round((t1 - t0) * rate)) + 1):
        t = t0 + k / rate
        tr = truth(t)
        roll, pitch, yaw = tr["rpy"]
        if nan_between and nan_between[0] <= t <= nan_between[1]:
            roll = float("nan")
        link.feed_attitude(t, roll, pitch, yaw)
        # vehicle position in local NED (N = pad +y, E = pad +x, D = -z), the camera at the vehicle's centre
        C = tr["C"]
        link.feed_local_position(t, (PAD_NED[0] + C[1], PAD_NED[1] + C[0], PAD_NED[2] - C[2]))


def fly(loop, link, clock, pipe, n, latency=0.03, mode_at=None):
    recs = []
    for i in range(n):
        t = i / FPS
        feed(link, t - 1.0 / FPS + 0.01, t + latency)  # the samples up to the processing time
        if mode_at:
            for tm, m in mode_at:
                if abs(tm - t) < 0.5 / FPS:
                    link.set_mode(tm, m)
        clock.t = t + latency
        pipe.t, pipe.index = t, i
        recs.append(loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json())
    return recs


def body_truth(t):
    """The pad's centre relative to the camera in body FRD (what ArduPilot's LANDING_TARGET carries)."""
    return np.asarray(padpose.PoseOptions().R_body_cam) @ truth(t)["t_cam_pad"]


def test_every_frame_after_confirmation_sends_the_truth():
    loop, link, clock, pipe = make()
    recs = fly(loop, link, clock, pipe, 60)
    assert recs[0]["gates"] == ["confirming new track (1/2)"] and recs[1]["sent"]
    sent = [r for r in recs if r["sent"]]
    assert len(sent) == len(link.sent) >= 58
    for r, f in zip(sent, link.sent):
        assert f["frame"] == 12 and f["position_valid"] == 1 and f["type"] == 2
        assert f["time_usec"] == int(round((r["t_ref"] + BOOT) * 1e6))  # the instant described, on the autopilot's clock
        assert r["t_capture"] <= r["t_ref"] <= r["t_send"]
        want = body_truth(r["t_ref"])
        err = np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - want)
        assert err < 0.01 * np.linalg.norm(want), (r["index"], err)
        assert f["distance"] == pytest.approx(np.linalg.norm(want), rel=0.01)


def test_px4_gets_the_absolute_target_in_local_ned():
    loop, link, clock, pipe = make("px4")
    recs = fly(loop, link, clock, pipe, 40)
    assert sum(1 for r in recs if r["sent"]) >= 38
    for f in link.sent:
        assert f["frame"] == 1  # MAV_FRAME_LOCAL_NED
        assert np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - PAD_NED) < 0.05


def test_a_frame_that_reaches_the_loop_too_late_is_not_estimated():
    loop, link, clock, pipe = make()
    calls = []
    process = pipe.process
    pipe.process = lambda *a, **k: calls.append(1) or process(*a, **k)
    recs = fly(loop, link, clock, pipe, 10, latency=0.6)  # max_age_s 0.5
    assert not link.sent and not calls
    assert all(r["gates"] == ["too old: 0.60 s since capture > 0.5 s before it was estimated (the loop is behind "
                              "the camera)"] for r in recs)


def test_a_frame_whose_estimate_takes_it_past_the_age_limit_sends_nothing():
    loop, link, clock, pipe = make()
    process = pipe.process

    def slow(*a, **k):  # the estimate takes 0.55 s of the loop's clock
        clock.t += 0.55
        return process(*a, **k)

    pipe.process = slow
    recs = fly(loop, link, clock, pipe, 10, latency=0.0)
    assert not link.sent
    assert all(r["pose"] for r in recs)
    assert all(r["gates"][0].startswith("too old: 0.55 s since capture > 0.5 s (the loop") for r in recs[1:]), \
        [r["gates"] for r in recs]


def test_missing_or_bad_attitude_sends_nothing():
    loop, link, clock, pipe = make()
    recs = []
    for i in range(20):  # no attitude at all for the first 10 frames, then NaN roll for 5
        t = i / FPS
        if i >= 10:
            feed(link, t - 1.0 / FPS + 0.01, t + 0.03, nan_between=(10 / FPS, 14.99 / FPS))
        clock.t, pipe.t, pipe.index = t + 0.03, t, i
        recs.append(loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json())
    assert all(r["gates"] == ["no attitude at capture time"] for r in recs[:10])
    # the log says the link had heard no sample at all (not one it held back)
    assert all(r["attitude_wait"] == {"newest_s": None, "heard_s": None} for r in recs[:10]), recs[0]
    # a NaN sample is refused on arrival, so the frames that needed it have no attitude at their capture time
    assert all(not r["sent"] for r in recs[10:15])
    assert any(r["sent"] for r in recs[15:])


def test_a_stale_attitude_stream_is_logged_with_how_late_it_was():
    loop, link, clock, pipe = make()
    recs = fly(loop, link, clock, pipe, 10)  # samples up to 9 / FPS + 0.03 s
    tc = 9 / FPS + 0.4                        # the next frame: the stream stopped 0.37 s before its capture
    clock.t, pipe.t, pipe.index = tc + 0.03, tc, 10
    rec = loop.process(Frame(np.zeros((480, 640, 3), np.uint8), tc, 10, "")).to_json()
    assert recs[-1]["sent"] and "attitude_wait" not in recs[-1]
    assert rec["gates"] == ["no attitude at capture time"] and not rec["sent"]
    assert rec["attitude_wait"]["newest_s"] == rec["attitude_wait"]["heard_s"] == pytest.approx(-0.37, abs=1e-3)


def test_nothing_is_sent_on_a_link_back_up_until_its_clock_is_confirmed():
    """A link that came back after a loss (``clock_confirmed`` False until a TIMESYNC round trip on it):
    the frames are estimated and logged, nothing is sent; sends resume once it is confirmed."""
    loop, link, clock, pipe = make()
    link.clock_confirmed = True
    recs = fly(loop, link, clock, pipe, 5)
    n_sent = len(link.sent)
    link.clock_confirmed = False
    held = []
    for i in range(5, 10):
        held += fly_one(loop, link, clock, pipe, i)
    assert n_sent >= 3 and len(link.sent) == n_sent and recs[-1]["sent"]
    assert all(r["gates"] == ["link back up: waiting for a TIMESYNC round trip to confirm the autopilot's clock"]
               and not r["sent"] and r["pose"] for r in held), [r["gates"] for r in held]
    link.clock_confirmed = True
    after = fly_one(loop, link, clock, pipe, 10)
    assert after[0]["sent"] and len(link.sent) == n_sent + 1


def fly_one(loop, link, clock, pipe, i, latency=0.03):
    t = i / FPS
    feed(link, t - 1.0 / FPS + 0.01, t + latency)
    clock.t, pipe.t, pipe.index = t + latency, t, i
    return [loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json()]


def test_a_jump_is_refused_and_the_track_goes_on():
    loop, link, clock, pipe = make(jump_at=(20,))
    recs = fly(loop, link, clock, pipe, 30)
    assert recs[20]["gates"] and recs[20]["gates"][0].startswith("position jump") and not recs[20]["sent"]
    assert all(r["sent"] for r in recs[21:])


def test_activation_by_flight_mode():
    loop, link, clock, pipe = make(mode="LOITER", **{"activation.mode": "autopilot_mode"})
    recs = fly(loop, link, clock, pipe, 40, mode_at=[(0.5, "LAND"), (1.5, "LOITER")])
    for r in recs:
        t = r["t_capture"]
        if t < 0.5 or t >= 1.5:
            assert r["active"] is False and not r["sent"], (t, r["gates"])
        elif t >= 0.5 + 2 / FPS:
            assert r["sent"], (t, r["gates"])  # after the new track's confirmation


def test_link_down_sends_nothing_and_says_so():
    loop, link, clock, pipe = make()
    fly(loop, link, clock, pipe, 5)
    link.connected = False
    recs = fly(loop, link, clock, pipe, 5)
    assert all(r["gates"] == ["link down: LANDING_TARGET not sent"] for r in recs[1:])


def test_touchdown_point_and_target_relative():
    loop, link, clock, pipe = make("px4", **{"mavlink.target_relative": True})
    loop.pad.touchdown_m = [0.4, -0.3]
    recs = fly(loop, link, clock, pipe, 30)
    assert len(link.sent_relative) == sum(1 for r in recs if r.get("sent_target_relative")) >= 28
    for r, f in zip([r for r in recs if r.get("sent_target_relative")], link.sent_relative):
        tr = truth(r["t_capture"])
        R_cam_pad = np.asarray(tr["R"]).T
        want = tr["t_cam_pad"] + R_cam_pad @ np.array([0.4, -0.3, 0.0])
        assert np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - want) < 0.05
        assert f["timestamp"] == int(round(r["t_capture"] * 1e6))
    # LANDING_TARGET's absolute target is the touchdown point: 0.4 m east (pad +x) and 0.3 m south of the centre
    for f in link.sent:
        assert np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - np.array([-0.3, 0.4, 0.0])) < 0.05


def test_a_closed_table_does_not_stop_the_loop():
    """`padpose run | head`: the per-frame table's reader goes away; the loop goes on sending."""
    class Closed:
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    loop, link, clock, pipe = make(print_every=1)
    loop.out = Closed()
    recs = []
    for i in range(10):
        t = i / FPS
        feed(link, t - 1.0 / FPS + 0.01, t + 0.03)
        clock.t, pipe.t, pipe.index = t + 0.03, t, i
        rec = loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json()
        loop._print(rec)
        recs.append(rec)
    assert sum(1 for r in recs if r["sent"]) == 9


def test_several_pads_the_loop_lands_on_the_first_confirmed_and_never_switches():
    """Two pads: the first is not in view, the second is; the loop confirms the second, reports it, and
    then never takes the first even when only the first is found."""
    cam = padpose.camera_preset("rpi_v2_640x480")
    a, b = padpose.pad_preset("paper_quarter"), padpose.pad_preset("paper")
    cfg = config_mod.validate({"mavlink.autopilot": "ardupilot", "print_every": 0})
    link = SimLink(boot_offset_s=BOOT)
    clock = Clock()
    loop = FlightLoop(cfg, [], cam, [a, b], link=link, clock=clock)
    pa, pb = ExactPipeline(cam, a), ExactPipeline(cam, b)
    seen = {"a": False}

    def off(pipe, found_fn):
        real = pipe.process

        def process(image, attitude=None, box=None, prior=None, range_m=None):
            res = real(image, attitude, box, prior, range_m)
            if not found_fn():
                res.found, res.reason = False, "not in view"
            return res
        pipe.process = process
    off(pa, lambda: seen["a"])
    off(pb, lambda: not seen["a"])
    loop.pipelines = [pa, pb]
    recs = []
    for i in range(20):
        t = i / FPS
        seen["a"] = i >= 10  # from frame 10 on, only pad a is found
        feed(link, t - 1.0 / FPS + 0.01, t + 0.03)
        clock.t = t + 0.03
        for p in (pa, pb):
            p.t, p.index = t, i
        recs.append(loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, i, "")).to_json())
    assert recs[1]["landing_on"] == "paper" and all(r["pad"] == "paper" for r in recs)
    assert all(r["sent"] for r in recs[1:10])
    assert not any(r["sent"] for r in recs[10:])  # pad a is found there, and never used


def test_a_frame_the_source_dropped_is_logged_with_its_lateness(tmp_path):
    from padpose.flightlog import FlightLog, read_records

    class Dropping:  # a source that dropped frame 1 (its reader was behind) before delivering frame 2
        on_dropped = None

        def __iter__(self):
            self.on_dropped(1, "f1.png", 0.05, 0.07)
            yield Frame(np.zeros((48, 64, 3), np.uint8), 0.1, 2, "f2.png")

    cam = padpose.camera_preset("rpi_v2_640x480")
    log = FlightLog(tmp_path / "log", meta={"test": True})
    clock = Clock()
    clock.t = 0.12
    loop = FlightLoop(config_mod.validate({"print_every": 0}), Dropping(), cam, padpose.pad_preset("paper"),
                      link=SimLink(boot_offset_s=BOOT), log=log, pipeline=ExactPipeline(cam, padpose.pad_preset("paper")),
                      clock=clock)
    stats = loop.run()
    log.close()
    recs = read_records(tmp_path / "log")
    assert stats.dropped == 1 and stats.frames == 2 and [r["index"] for r in recs] == [1, 2]
    assert recs[0]["gates"] == ["dropped: 0.07 s late (the loop was behind the camera; newer frames were waiting)"]
    assert recs[0]["t_capture"] == 0.05 and not recs[0]["sent"]


HOME = (47.3977, 8.5456)  # lat, lon of local NED's origin (the pad)


def _lat_lon(n, e):
    return HOME[0] + n / 111320.0, HOME[1] + e / (111320.0 * math.cos(math.radians(HOME[0])))


def test_activation_near_the_landing_point():
    """activation.mode gps: the landing point lies 0.6 m beyond where the vehicle is at 1.025 s (between two
    frames) on its track, and the radius is 0.6 m. Before that nothing is sent and each frame's log gives the
    distance to the landing point, the truth's (haversine against the flat-earth fix); after it, targets."""
    def ned(t):
        C = truth(t)["C"]
        return np.array([C[1], C[0]])  # N = pad +y, E = pad +x

    t_on = 1.025
    v = (ned(t_on) - ned(0.0)) / np.linalg.norm(ned(t_on) - ned(0.0))
    point = ned(t_on) + 0.6 * v
    loop, link, clock, pipe = make(**{"activation.mode": "gps", "activation.land_at": list(_lat_lon(*point)),
                                      "activation.within_m": 0.6})
    for k in range(0, 301):
        t = -1.0 + k / 100.0
        link.feed_global_position(t, *_lat_lon(*ned(t)))
    recs = fly(loop, link, clock, pipe, 40)
    before = [r for r in recs if r["t_capture"] < t_on]
    after = [r for r in recs if r["t_capture"] > t_on]
    assert len(before) == 21 and len(after) == 19
    for r in before:
        assert r["active"] is False and not r["sent"], r
        g = r["gates"][0]
        assert g.startswith("inactive (") and g.endswith("m from the landing point, starts within 0.6 m)"), g
        d = float(g.split("(")[1].split(" m")[0])
        assert d == pytest.approx(float(np.linalg.norm(point - ned(r["t_capture"]))), abs=0.01)
    assert loop.stats.inactive == len(before)
    assert after[0]["activated"].endswith("within 0.6 m") and not after[0]["sent"]  # a new track: confirmed next
    assert all(r["active"] for r in after) and all(r["sent"] for r in after[1:])
    assert len(link.sent) == loop.stats.sent == 18


@pytest.mark.parametrize("autopilot,vehicle,custom,name", [
    (3, 2, 9, "LAND"), (3, 2, 6, "RTL"), (3, 13, 5, "LOITER"), (3, 2, 99, "MODE(99)"),
    (12, 2, (4 << 16) | (6 << 24), "LAND"), (12, 2, (4 << 16) | (5 << 24), "RTL"),
    (12, 2, (4 << 16) | (3 << 24), "LOITER"), (12, 2, 3 << 16, "POSCTL")])
def test_heartbeat_flight_mode_names(autopilot, vehicle, custom, name):
    """The HEARTBEAT's numbers as each autopilot documents them: ArduCopter's custom_mode, PX4's main mode
    (bits 16-23) and AUTO sub-mode (bits 24-31); no name without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED."""
    from padpose.mavlink import flight_mode_name

    assert flight_mode_name(autopilot, vehicle, 1 | 128, custom) == name
    assert flight_mode_name(autopilot, vehicle, 128, custom) == ""


def test_the_target_at_the_send_time_follows_the_vehicle_s_odometry():
    """Frames reaching the loop 0.3 s after capture (a loaded computer), vision noise 0.5 px: the target is
    carried to the send time by the vehicle's displacement from LOCAL_POSITION_NED (a still pad), not by the
    track's velocity, which is the vision's noise differenced. Against the truth at the instant described:
    within 1 % of the distance; with ``filter.pad_moves`` (the track's own prediction) several times that."""
    def errors(**extra):
        loop, link, clock, pipe = make(noise_px=0.5, **extra)
        pipe.rng = np.random.default_rng(7)
        recs = fly(loop, link, clock, pipe, 60, latency=0.3)
        sent = [r for r in recs if r["sent"]]
        assert len(sent) == len(link.sent) >= 50
        out = []
        for r, f in zip(sent, link.sent):
            assert r["t_ref"] - r["t_capture"] == pytest.approx(0.3, abs=0.011)
            want = body_truth(r["t_ref"])
            out.append(100 * np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - want) / np.linalg.norm(want))
        return np.array(out[5:])  # past the track's first frames

    odo = errors()
    own = errors(**{"filter.pad_moves": True})
    print(f"odometry: median {np.median(odo):.2f} % max {np.max(odo):.2f} %; track: median {np.median(own):.2f} % max {np.max(own):.2f} %")
    assert np.median(odo) < 0.5 and np.max(odo) < 1.0, (np.median(odo), np.max(odo))
    assert np.median(own) > 2 * np.median(odo), (np.median(own), np.median(odo))


def test_a_local_position_reset_between_capture_and_send_is_not_taken_for_flight():
    """LOCAL_POSITION_NED jumping 50 m (an estimator reset) between a frame's capture and its send: the target
    is the track's own prediction, still within 1 % of the truth, never one moved by the jump."""
    loop, link, clock, pipe = make()
    fly(loop, link, clock, pipe, 20, latency=0.1)
    t = 20 / FPS
    feed(link, t - 1.0 / FPS + 0.01, t + 0.1)
    for k in range(1, 11):  # the reset: the local position 50 m north from just after the capture on
        C = truth(t + 0.01 * k)["C"]
        link.feed_local_position(t + 0.01 * k, (C[1] + 50.0, C[0], -C[2]))
    clock.t = t + 0.1
    pipe.t, pipe.index = t, 20
    rec = loop.process(Frame(np.zeros((480, 640, 3), np.uint8), t, 20, "")).to_json()
    assert rec["sent"], rec["gates"]
    f = link.sent[-1]
    want = body_truth(rec["t_ref"])
    assert np.linalg.norm(np.array([f["x"], f["y"], f["z"]]) - want) < 0.01 * np.linalg.norm(want)
